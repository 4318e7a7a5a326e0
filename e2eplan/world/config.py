"""Configuration of gen-worlds."""

from __future__ import annotations

from dataclasses import dataclass

from e2eplan.fields import param


@dataclass
class GenWorldsConfig:
    """Random worlds of vertical columns and upright rings (DESIGN §3)."""

    count: int = param(12, ge=1, le=100000)
    """Number of worlds."""
    seed: int = param(0, ge=0)
    """Master seed; world i uses the seed sequence (seed, i), whatever the worker count."""
    width: float = param(50.0, gt=0.0, le=10000.0)
    """Extent W of the area along x (m)."""
    length: float = param(50.0, gt=0.0, le=10000.0)
    """Extent L of the area along y (m)."""
    ceiling: float = param(6.0, gt=0.0, le=1000.0)
    """Height of the ceiling (m); the ground is z = 0."""
    edge_band: float = param(4.0, ge=0.0)
    """Width (m) of the obstacle-free band along the four edges, for starts and goals."""
    column_density: float = param(0.025, ge=0.0, le=1.0)
    """Columns per square metre of the interior (inside the edge band)."""
    ring_density: float = param(0.006, ge=0.0, le=1.0)
    """Rings per square metre of the interior."""
    column_radius: tuple[float, float] = (0.25, 0.6)
    """Range (min, max) of column radii (m), uniform."""
    column_height: tuple[float, float] = (3.0, 8.0)
    """Range of column heights (m); heights above the ceiling reach it."""
    ring_major_radius: tuple[float, float] = (0.9, 1.5)
    """Range of the rings' major radius R (m)."""
    ring_tube_radius: tuple[float, float] = (0.08, 0.18)
    """Range of the rings' tube radius r (m)."""
    ring_clearance: float = param(0.3, ge=0.0)
    """Least gap (m) between a ring's outer edge and the ground or ceiling."""
    min_gap: float = param(1.2, ge=0.0)
    """Least free gap (m) between any two obstacles' footprints, so that a drone can pass."""
    max_tries: int = param(50, ge=1)
    """Rejection-sampling tries per obstacle before it is dropped."""
    val_fraction: float = param(0.15, ge=0.0, le=1.0)
    """Share of worlds in the validation split."""
    test_fraction: float = param(0.15, ge=0.0, le=1.0)
    """Share of worlds in the test split (never used for training)."""

    def validate(self) -> None:
        for name in ("column_radius", "column_height", "ring_major_radius", "ring_tube_radius"):
            lo, hi = getattr(self, name)
            if not 0.0 < lo <= hi:
                raise ValueError(f"{name} must satisfy 0 < min <= max, got {[lo, hi]}")
        if self.val_fraction + self.test_fraction >= 1.0:
            raise ValueError("val_fraction + test_fraction must be < 1")
        if 2 * self.edge_band >= min(self.width, self.length):
            raise ValueError(f"edge_band {self.edge_band} leaves no interior in a {self.width} x {self.length} area")
        lo_R, _ = self.ring_major_radius
        lo_r, _ = self.ring_tube_radius
        if 2 * (lo_R + lo_r + self.ring_clearance) > self.ceiling:
            raise ValueError("the smallest ring does not fit between ground and ceiling")
