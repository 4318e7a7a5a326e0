"""Primitive head (logits over K) and corridor head (bounded offsets and half sides), DESIGN §7.

The corridor head refines the chosen primitive's Nλ points z (planning frame, m) into cube
centres c = z + max_offset·tanh(o) (so |c − z| < max_offset per axis) and half sides
h = h_min + (h_max − h_min)·sigmoid(s) ∈ (h_min, h_max).
"""

from __future__ import annotations

import torch
from torch import nn

from e2eplan.model.config import Architecture

MASKED_LOGIT = -1.0e9
"""Logit given to primitives that are excluded from the library (see ``primitive_mask``)."""


class PrimitiveHead(nn.Module):
    """M (B, latent) → logits (B, K); excluded primitives get :data:`MASKED_LOGIT`."""

    def __init__(self, arch: Architecture) -> None:
        super().__init__()
        hidden = arch.network.head_hidden
        self.mlp = nn.Sequential(nn.Linear(arch.network.latent, hidden), nn.ReLU(), nn.Linear(hidden, arch.k))

    def forward(self, latent: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        logits = self.mlp(latent)
        return torch.where(mask, logits, torch.full_like(logits, MASKED_LOGIT))


class CorridorHead(nn.Module):
    """(M (B, latent), primitive points (B, Nλ, 3) m) → centres (B, Nλ, 3), half sides (B, Nλ)."""

    def __init__(self, arch: Architecture) -> None:
        super().__init__()
        net = arch.network
        self.n_points = arch.n_points
        self.horizon = float(arch.norm.horizon)
        self.max_offset, self.h_min, self.h_max = float(net.max_offset), float(net.h_min), float(net.h_max)
        self.mlp = nn.Sequential(
            nn.Linear(net.latent + 3 * arch.n_points, net.head_hidden), nn.ReLU(),
            nn.Linear(net.head_hidden, net.head_hidden), nn.ReLU(),
            nn.Linear(net.head_hidden, 4 * arch.n_points),
        )
        # start at the primitive itself with mid-size cubes: zero offsets, h = (h_min + h_max)/2
        nn.init.zeros_(self.mlp[-1].weight)
        nn.init.zeros_(self.mlp[-1].bias)

    def forward(self, latent: torch.Tensor, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([latent, points.flatten(1) / self.horizon], -1)
        out = self.mlp(x).view(-1, self.n_points, 4)
        centers = points + self.max_offset * torch.tanh(out[..., :3])
        half = self.h_min + (self.h_max - self.h_min) * torch.sigmoid(out[..., 3])
        return centers, half
