"""Depth encoder and state MLP, fused into the latent M (DESIGN §7).

Inputs are raw: depth (B, H, W) in metres (z-depth, NaN / inf / ≤ 0 = no return), velocity,
acceleration and goal (B, 3) in the planning frame. Normalisation happens here, from the
:class:`~e2eplan.model.config.InputNorm` buffers, so training, inference and an ONNX export all
see the same numbers: inverse depth near / clip(d, near, far) ∈ [near/far, 1] (no return ≈ 0,
near obstacles ≈ 1), v / v_max, a / a_max, goal / D.
"""

from __future__ import annotations

import torch
from torch import nn

from e2eplan.model.config import Architecture


def inverse_depth(depth_m: torch.Tensor, near: float, far: float) -> torch.Tensor:
    """(B, H, W) metres → (B, H, W) near / clip(d, near, far); NaN, ±inf and d ≤ 0 count as far."""
    bad = ~torch.isfinite(depth_m) | (depth_m <= 0)
    d = torch.where(bad, torch.full_like(depth_m, far), depth_m)
    return near / d.clamp(near, far)


class DepthEncoder(nn.Module):
    """Stride-2 convolutions (ReLU) on inverse depth, then one linear layer: (B, H, W) → (B, latent)."""

    def __init__(self, arch: Architecture) -> None:
        super().__init__()
        net = arch.network
        layers: list[nn.Module] = []
        c_in, h, w = 1, arch.height, arch.width
        for i, c_out in enumerate(net.channels):
            k = 5 if i == 0 else 3
            layers += [nn.Conv2d(c_in, c_out, k, stride=2, padding=k // 2), nn.ReLU()]
            c_in, h, w = c_out, (h + 1) // 2, (w + 1) // 2
        self.conv = nn.Sequential(*layers)
        self.fc = nn.Linear(c_in * h * w, net.latent)
        self.near, self.far = float(arch.norm.near), float(arch.norm.far)

    def forward(self, depth_m: torch.Tensor) -> torch.Tensor:
        x = inverse_depth(depth_m, self.near, self.far)[:, None]
        return torch.relu(self.fc(self.conv(x).flatten(1)))


class StateEncoder(nn.Module):
    """MLP on the scaled (velocity, acceleration, goal): (B, 9) → (B, state_hidden)."""

    def __init__(self, arch: Architecture) -> None:
        super().__init__()
        hidden = arch.network.state_hidden
        self.mlp = nn.Sequential(nn.Linear(9, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU())
        n = arch.norm
        scale = torch.tensor([n.velocity] * 3 + [n.acceleration] * 3 + [n.horizon] * 3, dtype=torch.float32)
        self.register_buffer("scale", scale, persistent=False)

    def forward(self, velocity: torch.Tensor, acceleration: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        x = torch.cat([velocity, acceleration, goal], -1) / self.scale
        return self.mlp(x)


class Encoder(nn.Module):
    """Depth and state features fused by a linear layer (ReLU) into the latent M (B, latent)."""

    def __init__(self, arch: Architecture) -> None:
        super().__init__()
        self.depth = DepthEncoder(arch)
        self.state = StateEncoder(arch)
        self.fuse = nn.Linear(arch.network.latent + arch.network.state_hidden, arch.network.latent)

    def forward(self, depth_m, velocity, acceleration, goal) -> torch.Tensor:
        f = torch.cat([self.depth(depth_m), self.state(velocity, acceleration, goal)], -1)
        return torch.relu(self.fuse(f))
