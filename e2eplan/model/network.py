"""``PlannerNet``: encoder + primitive head + corridor head, with the library as a buffer.

Order of calls: ``encode`` → ``logits`` → ``corridor`` (for a given primitive per row), or
``forward`` for all three (the corridor of the given primitive, default the arg-max), or
``top_k`` for the k most likely primitives' corridors at once (inference). Buffers (saved in
model.h5 beside the weights): ``primitives`` (K, Nλ, 3) planning frame, metres, as read from
primitives.h5, and ``primitive_mask`` (K,) bool, the primitives the network may choose.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from e2eplan.model.config import Architecture
from e2eplan.model.encoder import Encoder
from e2eplan.model.heads import CorridorHead, PrimitiveHead


class PlannerNet(nn.Module):
    """The planner network of DESIGN §7 (float32)."""

    def __init__(self, arch: Architecture, primitives: np.ndarray | torch.Tensor, mask: np.ndarray | torch.Tensor | None = None) -> None:
        super().__init__()
        prims = torch.as_tensor(np.asarray(primitives, dtype=np.float32))
        if tuple(prims.shape) != (arch.k, arch.n_points, 3):
            raise ValueError(f"primitives must be ({arch.k}, {arch.n_points}, 3), got {tuple(prims.shape)}")
        m = torch.ones(arch.k, dtype=torch.bool) if mask is None else torch.as_tensor(np.asarray(mask, dtype=bool))
        if tuple(m.shape) != (arch.k,) or not bool(m.any()):
            raise ValueError(f"primitive_mask must be ({arch.k},) with at least one True")
        self.arch = arch
        self.encoder = Encoder(arch)
        self.primitive_head = PrimitiveHead(arch)
        self.corridor_head = CorridorHead(arch)
        self.register_buffer("primitives", prims)
        self.register_buffer("primitive_mask", m)

    def encode(self, depth_m, velocity, acceleration, goal) -> torch.Tensor:
        """depth (B, H, W) m, velocity / acceleration / goal (B, 3) planning frame → latent (B, L)."""
        return self.encoder(depth_m, velocity, acceleration, goal)

    def logits(self, latent: torch.Tensor) -> torch.Tensor:
        """latent (B, L) → logits (B, K), excluded primitives at MASKED_LOGIT."""
        return self.primitive_head(latent, self.primitive_mask)

    def corridor(self, latent: torch.Tensor, primitive: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """latent (B, L), primitive (B,) int → cube centres (B, Nλ, 3), half sides (B, Nλ)."""
        return self.corridor_head(latent, self.primitives[primitive])

    def forward(self, depth_m, velocity, acceleration, goal, primitive: torch.Tensor | None = None, candidates: int = 0):
        """→ logits (B, K), centres (B, Nλ, 3), half (B, Nλ) of ``primitive`` (default the arg-max).

        With ``candidates`` = k > 0 also the corridors the planner would optimise at inference, in
        the same forward (so DDP sees one call): → (logits, centres, half, top (B, k) the k most
        likely allowed primitives (no gradient through the choice), top centres (B, k, Nλ, 3), top
        half (B, k, Nλ))."""
        latent = self.encode(depth_m, velocity, acceleration, goal)
        logits = self.logits(latent)
        if primitive is None:
            primitive = logits.argmax(-1)
        centers, half = self.corridor(latent, primitive)
        if not candidates:
            return logits, centers, half
        k = min(int(candidates), int(self.primitive_mask.sum()))
        top = logits.detach().topk(k, dim=-1).indices
        B = latent.shape[0]
        tc, th = self.corridor(latent.repeat_interleave(k, 0), top.reshape(-1))
        return logits, centers, half, top, tc.view(B, k, -1, 3), th.view(B, k, -1)

    def top_k(self, depth_m, velocity, acceleration, goal, k: int):
        """The k most likely primitives' corridors: → primitive (B, k), centres (B, k, Nλ, 3), half (B, k, Nλ)."""
        latent = self.encode(depth_m, velocity, acceleration, goal)
        logits = self.logits(latent)
        k = min(int(k), int(self.primitive_mask.sum()))
        idx = logits.topk(k, dim=-1).indices  # (B, k)
        B = latent.shape[0]
        centers, half = self.corridor(latent.repeat_interleave(k, 0), idx.reshape(-1))
        return idx, centers.view(B, k, -1, 3), half.view(B, k, -1)
