"""Small networks and random cubes shared by the model tests."""

from __future__ import annotations

import numpy as np
import torch

from e2eplan.model.config import Architecture, InputNorm, NetworkConfig

ARCH = Architecture(
    network=NetworkConfig(channels=(4, 8, 8), latent=32, state_hidden=16, head_hidden=32, max_offset=1.5, h_min=0.3, h_max=1.8),
    norm=InputNorm(near=0.1, far=20.0, velocity=4.0, acceleration=8.0, horizon=8.0),
    k=5, n_points=20, height=96, width=160,
)
"""A tiny architecture with the default image size."""


def straight_primitives(k: int = ARCH.k, n_points: int = ARCH.n_points, horizon: float = 8.0) -> np.ndarray:
    """(k, Nλ, 3) fans of straight chains ending at distance ``horizon``, bearings in [−40°, 40°]."""
    bearings = np.radians(np.linspace(-40, 40, k))
    s = horizon * np.arange(1, n_points + 1) / n_points
    return np.stack([np.stack([s * np.cos(b), s * np.sin(b), 0.0 * s], -1) for b in bearings])


def make_net(seed: int = 0, mask=None):
    from e2eplan.model.network import PlannerNet

    torch.manual_seed(seed)
    return PlannerNet(ARCH, straight_primitives(), mask)


def random_inputs(B: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    depth = 0.1 + 19.9 * torch.rand(B, ARCH.height, ARCH.width, generator=g)
    v, a, goal = (torch.randn(B, 3, generator=g) for _ in range(3))
    return depth, v, a, 8.0 * goal
