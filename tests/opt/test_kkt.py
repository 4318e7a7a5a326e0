"""The hard-constraint (KKT, active cube faces) derivative against the penalty one."""

import dataclasses

import torch

from e2eplan.opt.layer import CubeTrajectoryLayer, default_layer_options
from tests.opt.layer_cases import bent_corridor


def _grads(mode, options, head, centers, half, w):
    c = centers.clone().requires_grad_(True)
    h = half.clone().requires_grad_(True)
    q, T, info = CubeTrajectoryLayer(backward=mode, options=options)(head, None, c, h)
    gc, gh = torch.autograd.grad((q * w).sum() + T.sum(), (c, h))
    return gc, gh, info


def _rel(a, b):
    return (a - b).flatten(1).norm(dim=1) / b.flatten(1).norm(dim=1).clamp_min(1e-12)


def _cos(a, b):
    return torch.nn.functional.cosine_similarity(a.flatten(1), b.flatten(1), dim=1)


def test_kkt_matches_the_penalty_gradient_when_penalties_are_stiff_and_differs_when_soft():
    head, centers, half = bent_corridor(3, seed=1, half=0.3)  # narrow cubes: several active faces
    w = torch.randn(3, 3, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    # the constraint points only (the KKT variant makes them hard faces): no between-points term
    points = dataclasses.replace(default_layer_options(), weight_between=0.0)
    stiff = dataclasses.replace(points, weight_cube=2e5, smoothing_cube=1e-2)
    gp, hp, ip = _grads("implicit", stiff, head, centers, half, w)
    gk, hk, ik = _grads("kkt", stiff, head, centers, half, w)
    assert ip.converged.all() and ik.converged.all()
    assert float(_rel(gp, gk).max()) < 3e-2 and float(_rel(hp, hk).max()) < 3e-2
    soft = points
    gp, hp, _ = _grads("implicit", soft, head, centers, half, w)
    gk, hk, _ = _grads("kkt", soft, head, centers, half, w)
    assert float(_rel(gp, gk).max()) > 2e-2  # a soft penalty lets the constraint give
    assert float(_cos(gp, gk).min()) > 0.9  # but points the same way


def test_kkt_masks_non_converged_samples():
    head, centers, half = bent_corridor(2)
    opts = dataclasses.replace(default_layer_options(), max_iterations=2)
    c = centers.clone().requires_grad_(True)
    q, T, info = CubeTrajectoryLayer(backward="kkt", options=opts, polish_steps=0, retry_iterations=0)(head, None, c, half)
    assert not info.converged.any()
    (g,) = torch.autograd.grad(q.sum() + T.sum(), c)
    assert torch.all(g == 0)
