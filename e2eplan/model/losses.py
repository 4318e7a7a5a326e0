"""Training losses of DESIGN §7, one function per term; every function returns per-sample values (B,).

Frames: cube centres and label points are in the sample's planning frame. The safety loss works
in the *local obstacle frame* of the sample: the planning frame's axes with the origin moved
down to the ground below the robot (p_local = p_plan + (0, 0, z_start)); the sample's obstacles
are given in that frame (see :func:`e2eplan.train.data.local_obstacles`), so the planning-frame
cubes stay axis-aligned and the exact signed distance of :mod:`e2eplan.geometry.sdf_torch`
applies unchanged.

**How the safety loss sees the whole cube.** A cube of half side h is the union of its eight
octants, cubes of half side h/2 centred at c + (h/2)·s, s ∈ {−1, 1}³, each inside the ball of
radius (√3/2)·h around its centre. The signed distance sd is 1-Lipschitz, so the cube is safe
(no obstacle inflated by the drone radius r meets it) whenever every octant centre o satisfies
sd(o) ≥ r + (√3/2)·h. The loss is relu(r + (√3/2)·h − min_o sd(o)) per cube, averaged over the
Nλ cubes: it is zero only for certified-safe cubes, and its gradient moves the centre away from
the nearest obstacle and shrinks the cube. (With the centre alone the margin would be √3·h,
twice as conservative; the eight octants halve it at 8× the distance evaluations.)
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


def cube_clearance_bound(centers_local: torch.Tensor, half: torch.Tensor, obstacles) -> torch.Tensor:
    """Lower bound (B, Nλ) of each cube's distance to the nearest obstacle (negative when it may meet one).

    centers_local (B, Nλ, 3) in the local obstacle frame, half (B, Nλ); obstacles = (columns
    (B, n, 4), col_mask (B, n), rings (B, m, 6), ring_mask (B, m), size (B, 3)) in that frame
    (:func:`e2eplan.geometry.sdf_torch.pad_worlds` layout). Value min over the octant centres o of
    sd(o) − (√3/2)·h; differentiable in centres and half sides.
    """
    B, P, _ = centers_local.shape
    pts = octant_centers(centers_local, half).reshape(B, P * 8, 3)
    cols, cm, rings, rm, size = obstacles
    sd = signed_distance_torch_batched(cols, cm, rings, rm, size, pts).view(B, P, 8)
    return sd.min(-1).values - OCTANT_RADIUS * half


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
