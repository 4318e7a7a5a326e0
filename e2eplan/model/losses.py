"""Training losses of DESIGN §7, one function per term; every function returns per-sample values (B,).

Frames: cube centres and label points are in the sample's planning frame. The safety loss works
in the *local obstacle frame* of the sample: the planning frame's axes with the origin moved
down to the ground below the robot (p_local = p_plan + (0, 0, z_start)); the sample's obstacles
are given in that frame (see :func:`e2eplan.train.data.local_obstacles`), so the planning-frame
cubes stay axis-aligned and the exact signed distance of :mod:`e2eplan.geometry.sdf_torch`
applies unchanged.

**How the safety loss sees the whole cube.** The loss is relu(r − d) per cube, averaged over
the Nλ cubes, with d a lower bound of the distance from the *whole cube* to the nearest obstacle
(r the drone radius): zero only for cubes that are certainly safe, and its gradient moves the
cube away from the nearest obstacle and shrinks it. d is exact for the ground and the ceiling
(planes parallel to a cube face: z − h, ceiling − z − h) and for columns (cube and column are
both products of a horizontal set and a vertical interval, :func:`cube_column_distance`). For a
ring the cube is split into its eight octants, cubes of half side h/2 centred at c + (h/2)·s,
s ∈ {−1, 1}³, each inside the ball of radius (√3/2)·h around its centre; the exact signed
distance sd is 1-Lipschitz, so d = min_o sd(o) − (√3/2)·h is a valid bound (the centre alone
would need a margin of √3·h, twice as conservative).
"""

from __future__ import annotations

import itertools
import math

import torch
import torch.nn.functional as F

from e2eplan.geometry.sdf_torch import signed_distance_torch_batched

OCTANT_SIGNS = torch.tensor(list(itertools.product((-1.0, 1.0), repeat=3)))
"""(8, 3) signs of the octant centres of a cube, relative to its centre in units of h/2."""
OCTANT_RADIUS = math.sqrt(3.0) / 2.0
"""Circumradius of an octant in units of the cube's half side h."""


def primitive_loss(logits: torch.Tensor, label: torch.Tensor) -> torch.Tensor:
    """Cross-entropy (B,) of logits (B, K) against the primitive label (B,)."""
    return F.cross_entropy(logits, label, reduction="none")


def center_loss(centers: torch.Tensor, label_points: torch.Tensor) -> torch.Tensor:
    """Mean absolute coordinate error (B,) in metres: centres (B, Nλ, 3) vs the expert's points (B, Nλ, 3)."""
    return (centers - label_points).abs().mean((-1, -2))


def octant_centers(centers: torch.Tensor, half: torch.Tensor) -> torch.Tensor:
    """Centres (..., Nλ, 8, 3) of the eight octants of cubes centres (..., Nλ, 3), half sides (..., Nλ)."""
    signs = OCTANT_SIGNS.to(dtype=centers.dtype, device=centers.device)
    return centers[..., None, :] + 0.5 * half[..., None, None] * signs


def _safe_norm(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    return torch.sqrt(torch.clamp(x * x + y * y, min=1e-18))


def cube_column_distance(centers_local: torch.Tensor, half: torch.Tensor, columns: torch.Tensor, col_mask: torch.Tensor) -> torch.Tensor:
    """Signed distance (B, Nλ) from each cube to its nearest column: exact where ≥ 0, a penetration depth below.

    Cube and column are products of a horizontal set (square of half side h; disk of radius ρ)
    and a vertical interval ([z − h, z + h]; [0, height]), so their distance is
    ‖(max(s_xy, 0), max(s_z, 0))‖ with s_xy = sdf_square(column centre − c) − ρ and s_z the gap
    between the intervals; where both overlap the value is max(s_xy, s_z) < 0. Padded columns
    (mask False) count as +inf. centers_local (B, Nλ, 3), half (B, Nλ), columns (B, n, 4).
    """
    if columns.shape[1] == 0:
        return torch.full(half.shape, float("inf"), dtype=half.dtype, device=half.device)
    c = centers_local[:, :, None, :]  # (B, P, 1, 3)
    h = half[:, :, None]
    col = columns[:, None, :, :].to(c.dtype)  # (B, 1, n, 4)
    qx = (col[..., 0] - c[..., 0]).abs() - h
    qy = (col[..., 1] - c[..., 1]).abs() - h
    outside = _safe_norm(qx.clamp(min=0), qy.clamp(min=0)) * ((qx > 0) | (qy > 0))
    s_xy = outside + torch.maximum(qx, qy).clamp(max=0) - col[..., 2]
    s_z = torch.maximum(-(c[..., 2] + h), (c[..., 2] - h) - col[..., 3])
    dist = _safe_norm(s_xy.clamp(min=0), s_z.clamp(min=0)) * ((s_xy > 0) | (s_z > 0)) + torch.maximum(s_xy, s_z).clamp(max=0)
    dist = torch.where(col_mask[:, None, :], dist, torch.full_like(dist, float("inf")))
    return dist.min(-1).values


def cube_clearance_bound(centers_local: torch.Tensor, half: torch.Tensor, obstacles) -> torch.Tensor:
    """Lower bound (B, Nλ) of each cube's distance to the nearest obstacle (negative when it meets one).

    centers_local (B, Nλ, 3) in the local obstacle frame, half (B, Nλ); obstacles = (columns
    (B, n, 4), col_mask (B, n), rings (B, m, 6), ring_mask (B, m), size (B, 3)) in that frame
    (:func:`e2eplan.geometry.sdf_torch.pad_worlds` layout). Exact for the columns
    (:func:`cube_column_distance`) and for the ground and the ceiling (planes parallel to a cube
    face: z − h and ceiling − z − h); for rings the octant bound min_o sd(o) − (√3/2)·h.
    Differentiable in centres and half sides.
    """
    B, P, _ = centers_local.shape
    cols, cm, rings, rm, size = obstacles
    z = centers_local[..., 2]
    bound = torch.minimum(z - half, size[:, 2:3].to(z.dtype) - z - half)
    bound = torch.minimum(bound, cube_column_distance(centers_local, half, cols, cm))
    if rings.shape[1]:
        pts = octant_centers(centers_local, half).reshape(B, P * 8, 3)
        sd = signed_distance_torch_batched(cols[:, :0], cm[:, :0], rings, rm, size, pts, bounds=False).view(B, P, 8)
        bound = torch.minimum(bound, sd.min(-1).values - OCTANT_RADIUS * half)
    return bound


def safety_loss(centers_local: torch.Tensor, half: torch.Tensor, obstacles, drone_radius: float) -> torch.Tensor:
    """Mean over the Nλ cubes (B,) of relu(r − clearance bound): zero only for certified-safe cubes (metres)."""
    return torch.relu(drone_radius - cube_clearance_bound(centers_local, half, obstacles)).mean(-1)


def size_loss(half: torch.Tensor, h_min: float, h_max: float) -> torch.Tensor:
    """Favour large cubes (imitation only): mean (h_max − h)/(h_max − h_min) ∈ [0, 1] over the Nλ cubes (B,)."""
    return ((h_max - half) / (h_max - h_min)).mean(-1)


def trajectory_loss(energy: torch.Tensor, T: torch.Tensor, rho: float, converged: torch.Tensor) -> torch.Tensor:
    """energy (B,) ∫‖jerk‖² dt and durations T (B, N) of the optimised trajectory → energy + ρ·ΣT (B,),
    zero (and no gradient) where the layer did not converge."""
    value = energy + rho * T.sum(-1)
    return torch.where(converged, value, torch.zeros_like(value))
