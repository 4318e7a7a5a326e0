"""The layer's compiled CPU path (kernels.finish_batch, implicit_vjp_batch, energy_batch) equals
the torch computations it replaced: the implicit gradient of implicit_output's autograd graph,
J / energy / dense check by the torch objective, and the torch MINCO energy."""

import numpy as np
import pytest
import torch

from e2eplan.opt.implicit import implicit_output
from e2eplan.opt.layer import CubeTrajectoryLayer, trajectory_energy
from e2eplan.opt.objective_torch import cost_terms, split_x
from e2eplan.traj import minco_torch
from tests.opt.layer_cases import bent_corridor


def _tail_of(centers):
    z = torch.zeros_like(centers[:, -1])
    return torch.stack([centers[:, -1], z, z], 1)


def _solution(layer, head, centers, half):
    tail = _tail_of(centers)
    x0, _, _ = layer._solve(head, tail, centers, half)
    x, gnorm, H = layer._polish_numba(head, tail, centers, half, x0)
    return tail, x, gnorm, H


@pytest.mark.parametrize("seed, half_side, box", [(0, 0.6, False), (5, 0.3, False), (9, 0.35, True)])
def test_compiled_implicit_gradient_equals_the_autograd_one(seed, half_side, box):
    """Same solution and Hessian, two backwards: implicit_output (torch, the objective's
    second-order graph) and the compiled one; tight cubes so that the cube penalties act."""
    layer = CubeTrajectoryLayer()
    head, centers, half = bent_corridor(6, seed=seed, half=half_side)
    if box:
        half = half[..., None].repeat(1, 1, 3) * torch.tensor([1.0, 0.8, 1.3], dtype=torch.float64)
    tail, x, gnorm, H = _solution(layer, head, centers, half)
    cost, energy, viol, sol = layer._finish_numba(head, tail, centers, half, x, H)
    conv = torch.isfinite(cost) & (gnorm <= layer.polish_tol * cost.abs().clamp_min(1.0))
    assert conv.sum() >= 4
    w = torch.randn(x.shape, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    grads = []
    for compiled in (False, True):
        P = tuple(a.clone().requires_grad_(True) for a in (head, tail, centers, half))
        if compiled:
            from e2eplan.opt.layer import numba_implicit_output
            out = numba_implicit_output(x, P, sol, conv)
        else:
            out = implicit_output(layer._f, x, P, H, damping=layer.damping, mask=conv)
        assert torch.equal(out.detach(), x)
        grads.append(torch.autograd.grad((out * w).sum(), P))
    for ref, got in zip(*grads):
        assert ref.shape == got.shape
        assert float(ref.abs().max()) > 0
        assert float((ref - got).abs().max()) <= 1e-9 * float(ref.abs().max())
    # what the layer reports at x: the torch objective's terms and J
    q, tau = split_x(x, 4)
    terms = cost_terms(q, tau, head, tail, centers, half, layer.limits, layer.rho, layer.options)
    torch.testing.assert_close(cost, sum(terms.values()), rtol=1e-12, atol=0.0)
    torch.testing.assert_close(energy, terms["energy"], rtol=1e-12, atol=0.0)


def test_masked_samples_get_zero_gradient_in_the_compiled_backward():
    layer = CubeTrajectoryLayer()
    head, centers, half = bent_corridor(3, seed=2)
    tail, x, gnorm, H = _solution(layer, head, centers, half)
    _, _, _, sol = layer._finish_numba(head, tail, centers, half, x, H)
    from e2eplan.opt.layer import numba_implicit_output

    P = tuple(a.clone().requires_grad_(True) for a in (head, tail, centers, half))
    out = numba_implicit_output(x, P, sol, torch.tensor([True, False, True]))
    g = torch.autograd.grad(out.sum(), P)
    for t in g:
        assert torch.all(t[1] == 0) and torch.isfinite(t).all()
    assert float(g[2][0].abs().max()) > 0 and float(g[2][2].abs().max()) > 0


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_compiled_trajectory_energy_equals_the_torch_minco_energy(dtype):
    head, centers, half = bent_corridor(4, seed=1, dtype=dtype)
    q, T, _ = CubeTrajectoryLayer()(head, None, centers, half)
    g = torch.Generator().manual_seed(0)
    head = head + 0.3 * torch.randn(head.shape, generator=g, dtype=dtype)
    args = [a.clone().requires_grad_(True) for a in (head, _tail_of(centers), q, T)]
    E = trajectory_energy(*args)
    assert E.dtype == dtype and E.grad_fn is not None and "Energy" in type(E.grad_fn).__name__
    w = torch.rand(4, generator=g, dtype=dtype)
    grads = torch.autograd.grad((E * w).sum(), args)
    ref_args = [a.detach().double().requires_grad_(True) for a in args]
    ref = minco_torch.energy(minco_torch.coefficients(*ref_args), ref_args[3])
    ref_grads = torch.autograd.grad((ref * w.double()).sum(), ref_args)
    tol = 1e-11 if dtype == torch.float64 else 1e-5
    torch.testing.assert_close(E.double(), ref.detach(), rtol=tol, atol=0.0)
    for a, b in zip(grads, ref_grads):
        assert a.dtype == dtype
        torch.testing.assert_close(a.double(), b, rtol=tol * 100, atol=tol * 100 * float(b.abs().max()))


def test_trajectory_energy_keeps_the_torch_path_for_mixed_dtypes():
    head, centers, half = bent_corridor(2)
    q, T, _ = CubeTrajectoryLayer()(head, None, centers, half)
    E = trajectory_energy(head.float(), _tail_of(centers), q, T)
    ref = minco_torch.energy(minco_torch.coefficients(head.double(), _tail_of(centers), q, T), T)
    assert E.grad_fn is None or "Energy" not in type(E.grad_fn).__name__
    torch.testing.assert_close(E.double(), ref, rtol=1e-6, atol=0.0)
