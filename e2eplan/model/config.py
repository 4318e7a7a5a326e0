"""Network hyper-parameters (``train.network`` in params.yaml) and the full architecture record.

:class:`NetworkConfig` is what a user sets; :class:`Architecture` adds what the data fixes (K,
Nλ, the image size, the input normalisation). The architecture is stored as JSON in model.h5, so
a model file rebuilds its network without unpickling anything.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from e2eplan.fields import param


@dataclass
class NetworkConfig:
    """Sizes and output bounds of the planner network (DESIGN §7)."""

    channels: tuple[int, ...] = (8, 16, 32, 64)
    """Output channels of the depth CNN's stride-2 convolutions (first 5x5, then 3x3)."""
    latent: int = param(256, ge=8, le=4096)
    """Size of the fused latent M (depth features + state features)."""
    state_hidden: int = param(64, ge=4, le=1024)
    """Width of the state MLP on (velocity, acceleration, goal)."""
    head_hidden: int = param(256, ge=8, le=4096)
    """Hidden width of the primitive and corridor heads."""
    max_offset: float = param(2.0, gt=0.0, le=20.0)
    """Bound (m) of each coordinate of the corridor head's offset from a primitive point: |Δ| < max_offset."""
    h_min: float = param(0.5, gt=0.0, le=10.0)
    """Smallest cube half side (m) the corridor head outputs (below ~0.5 m the layer's soft cube penalties let the trajectory leave the cubes by more than the feasibility tolerance)."""
    h_max: float = param(2.0, gt=0.0, le=20.0)
    """Largest cube half side (m) the corridor head outputs."""

    def validate(self) -> None:
        if not self.h_min < self.h_max:
            raise ValueError(f"h_min ({self.h_min}) must be < h_max ({self.h_max})")
        if not self.channels or any(c < 1 for c in self.channels):
            raise ValueError(f"channels must be positive integers, got {list(self.channels)}")


# Five float fields with their docstrings (render/stage.py's RenderTask has the same shape): fields, not
# shared logic, so `duplicates` pairs them and they stay.
@dataclass(frozen=True)
class InputNorm:
    """How raw inputs are scaled before the network (one source for training and inference)."""

    near: float
    """Camera near plane (m): depth d becomes inverse depth near / clip(d, near, far) in (0, 1]."""
    far: float
    """Camera far plane (m); no return (and NaN, inf, ≤ 0) reads as far."""
    velocity: float
    """Velocity scale (m/s): the speed limit."""
    acceleration: float
    """Acceleration scale (m/s²): the acceleration limit."""
    horizon: float
    """Position scale (m): the planning horizon D (goal and primitive points)."""


@dataclass(frozen=True)
class Architecture:
    """Everything needed to rebuild a :class:`~e2eplan.model.network.PlannerNet`."""

    network: NetworkConfig
    """Layer sizes and output bounds."""
    norm: InputNorm
    """Input normalisation."""
    k: int
    """Number of primitives K (logits)."""
    n_points: int
    """Constraint points Nλ per corridor."""
    height: int
    """Depth image height H (pixels)."""
    width: int
    """Depth image width W (pixels)."""

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["network"]["channels"] = list(self.network.channels)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Architecture":
        net = dict(d["network"])
        net["channels"] = tuple(int(c) for c in net["channels"])
        return cls(network=NetworkConfig(**net), norm=InputNorm(**d["norm"]), k=int(d["k"]),
                   n_points=int(d["n_points"]), height=int(d["height"]), width=int(d["width"]))


__all__ = ["NetworkConfig", "InputNorm", "Architecture"]
