"""The planner's input rules: depth units and the state's shape and finiteness (DESIGN §6, §12)."""

from __future__ import annotations

import numpy as np

MM_PER_M = 1000.0
"""Integer (unsigned) depth images are millimetres, as dataset.h5 stores them (DESIGN §6)."""

MAX_DEPTH_M = 1000.0
"""A float depth image with a finite pixel beyond this is taken for millimetres and refused."""


def check_depth(depth, shape: tuple[int, int]) -> np.ndarray:
    """A depth image → float32 (H, W) metres, by the stated rule: float images are metres (a finite
    pixel above :data:`MAX_DEPTH_M` is refused as millimetres), unsigned integer images are
    millimetres (dataset.h5's storage); any other dtype or shape raises ValueError."""
    d = np.asarray(depth)
    if d.shape != tuple(shape):
        raise ValueError(f"depth must be {tuple(shape)} (H, W), got {d.shape}")
    if d.dtype.kind == "u":
        return (d.astype(np.float32) / np.float32(MM_PER_M)).astype(np.float32)
    if d.dtype.kind != "f":
        raise ValueError(f"depth must be float metres or unsigned-integer millimetres, got dtype {d.dtype}")
    d = d.astype(np.float32, copy=False)
    finite = d[np.isfinite(d)]
    if finite.size and float(finite.max()) > MAX_DEPTH_M:
        raise ValueError(f"depth has a pixel at {float(finite.max()):.0f} m: float images are metres (millimetres come as unsigned integers)")
    return d


def check_state(velocity, acceleration, goal) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(velocity, acceleration, goal) each (3,) float64, or None when any is not finite; a wrong
    shape raises ValueError."""
    out = []
    for name, x in (("velocity", velocity), ("acceleration", acceleration), ("goal", goal)):
        a = np.asarray(x, dtype=np.float64)
        if a.shape != (3,):
            raise ValueError(f"{name} must have shape (3,), got {a.shape}")
        out.append(a)
    return None if not all(np.all(np.isfinite(a)) for a in out) else tuple(out)
