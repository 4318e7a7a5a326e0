"""CubeTrajectoryLayer: implicit gradients against gradcheck, re-solved finite differences and the unroll."""

import dataclasses

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from e2eplan.opt import SolverOptions
from e2eplan.opt.errors import PlanInputError
from e2eplan.opt.layer import (
    CubeTrajectoryLayer,
    default_layer_options,
    trajectory_energy,
)
from tests.opt.layer_cases import bent_corridor


def _tail_of(centers):
    z = torch.zeros_like(centers[:, -1])
    return torch.stack([centers[:, -1], z, z], 1)


def test_forward_converges_and_stays_in_cubes():
    head, centers, half = bent_corridor(4)
    q, T, info = CubeTrajectoryLayer()(head, None, centers, half)
    assert q.shape == (4, 3, 3) and T.shape == (4, 4)
    assert info.converged.all()
    assert (info.grad_norm <= 1e-6 * info.cost.abs().clamp_min(1)).all()
    assert (info.max_violation < 0.02).all()  # metres: the layer's softer penalties
    assert torch.isfinite(info.cost).all() and (T > 0).all()


def test_gradcheck_float64():
    """torch.autograd.gradcheck of (q, T) in a shift of three cube centres and one half side.

    The numerical side re-solves the optimum at ±eps; tolerances: eps 1e-5, atol 1e-3, rtol 1e-2.
    """
    head, centers, half = bent_corridor(1, seed=3)
    layer = CubeTrajectoryLayer()
    sel = torch.tensor([4, 9, 14])

    def f(shift, dh):
        c = centers.clone()
        c[:, sel] = c[:, sel] + shift
        h = half.clone()
        h[:, 10] = h[:, 10] + dh
        q, T, info = layer(head, None, c, h)
        assert info.converged.all()
        return q, T

    shift = torch.zeros(1, 3, 3, dtype=torch.float64, requires_grad=True)
    dh = torch.zeros(1, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(f, (shift, dh), eps=1e-5, atol=1e-3, rtol=1e-2, fast_mode=False)


def _directional_error(param: str, B: int = 3, eps: float = 1e-5) -> float:
    head, centers, half = bent_corridor(B, seed=1)
    layer = CubeTrajectoryLayer()
    g = torch.Generator().manual_seed(7)
    wq = torch.randn(B, 3, 3, generator=g, dtype=torch.float64)
    wT = torch.randn(B, 4, generator=g, dtype=torch.float64)
    args = {"head": head, "centers": centers, "half": half}
    direction = torch.randn(args[param].shape, generator=g, dtype=torch.float64)
    if param == "head":
        direction[:, 0] = 0.0  # position perturbations are fine too, but keep the start fixed in its cube

    def loss(**kw):
        q, T, info = layer(kw["head"], None, kw["centers"], kw["half"])
        assert info.converged.all()
        return (q * wq).sum((-1, -2)) + (T * wT).sum(-1)

    x = args[param].clone().requires_grad_(True)
    L = loss(**{**args, param: x})
    (grad,) = torch.autograd.grad(L.sum(), x)
    analytic = (grad * direction).flatten(1).sum(1)
    with torch.no_grad():
        Lp = loss(**{**args, param: args[param] + eps * direction})
        Lm = loss(**{**args, param: args[param] - eps * direction})
    fd = (Lp - Lm) / (2 * eps)
    return float(((analytic - fd).abs() / fd.abs().clamp_min(1e-3)).max())


@pytest.mark.parametrize("param, tol", [("centers", 2e-2), ("half", 2e-2), ("head", 2e-2)])
def test_implicit_matches_finite_differences_of_the_resolved_optimum(param, tol):
    assert _directional_error(param) < tol


def test_implicit_agrees_with_unroll_where_the_unroll_converged():
    head, centers, half = bent_corridor(1, seed=0)
    w = torch.randn(1, 3, 3, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    grads, infos = [], []
    for mode in ("implicit", "unroll"):
        c = centers.clone().requires_grad_(True)
        h = half.clone().requires_grad_(True)
        q, T, info = CubeTrajectoryLayer(backward=mode, unroll_iterations=60)(head, None, c, h)
        (gc, gh) = torch.autograd.grad((q * w).sum() + T.sum(), (c, h))
        grads.append((gc, gh))
        infos.append(info)
    both = infos[0].converged & infos[1].converged
    assert both.any()
    for k in range(2):
        a, b = grads[0][k][both], grads[1][k][both]
        rel = (a - b).flatten(1).norm(dim=1) / a.flatten(1).norm(dim=1).clamp_min(1e-9)
        assert float(rel.max()) < 1e-2


def test_not_converged_gets_zero_gradient_and_a_flag():
    head, centers, half = bent_corridor(2)
    opts = dataclasses.replace(default_layer_options(), max_iterations=2)
    layer = CubeTrajectoryLayer(options=opts, polish_steps=0, retry_iterations=0)
    c = centers.clone().requires_grad_(True)
    q, T, info = layer(head, None, c, half)
    assert not info.converged.any()
    (g,) = torch.autograd.grad(q.sum() + T.sum(), c)
    assert torch.all(g == 0)
    assert torch.isfinite(q).all() and torch.isfinite(T).all()


def test_energy_loss_backpropagates_to_every_input():
    head, centers, half = bent_corridor(2)
    head = head.clone().requires_grad_(True)
    c = centers.clone().requires_grad_(True)
    h = half.clone().requires_grad_(True)
    q, T, info = CubeTrajectoryLayer()(head, None, c, h)
    E = trajectory_energy(head, _tail_of(c), q, T).sum()
    E.backward()
    for t in (head, c, h):
        assert t.grad is not None and torch.isfinite(t.grad).all() and t.grad.abs().sum() > 0


def test_float32_inputs_give_float32_outputs_close_to_float64():
    head, centers, half = bent_corridor(2)
    q64, T64, _ = CubeTrajectoryLayer()(head, None, centers, half)
    q32, T32, info = CubeTrajectoryLayer()(head.float(), None, centers.float(), half.float())
    assert q32.dtype == torch.float32 and T32.dtype == torch.float32
    torch.testing.assert_close(q32.double(), q64, atol=1e-3, rtol=1e-3)


def test_bad_shapes_and_modes_are_refused():
    head, centers, half = bent_corridor(1)
    with pytest.raises(PlanInputError, match="centers"):
        CubeTrajectoryLayer()(head, None, centers[:, :7], half)
    with pytest.raises(PlanInputError, match="backward"):
        CubeTrajectoryLayer(backward="magic")
    for bad in (0.0, -0.2):  # zero or negative half sides: refused, never "converged"
        with pytest.raises(PlanInputError, match="half sides must be > 0"):
            CubeTrajectoryLayer()(head, None, centers, torch.full_like(half, bad))
    with pytest.raises(PlanInputError, match="multiple of lam"):
        CubeTrajectoryLayer(options=SolverOptions(limit_samples=7))


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    speed=st.sampled_from([0.0, 2.0, 50.0]),
    half=st.sampled_from([1e-4, 0.05, 0.6, 3.0]),
    collapse=st.booleans(),
)
def test_no_nan_in_outputs_or_gradients(seed, speed, half, collapse):
    head, centers, halves = bent_corridor(2, seed=seed, half=half, speed=speed)
    if collapse:  # every cube at the same point: a zero-length corridor
        centers = torch.zeros_like(centers)
    c = centers.clone().requires_grad_(True)
    h = halves.clone().requires_grad_(True)
    hd = head.clone().requires_grad_(True)
    q, T, info = CubeTrajectoryLayer()(hd, None, c, h)
    assert torch.isfinite(q).all() and torch.isfinite(T).all()
    loss = trajectory_energy(hd, _tail_of(c), q, T).sum() + T.sum()
    if torch.isfinite(loss):
        loss.backward()
        for t in (hd, c, h):
            assert torch.isfinite(t.grad).all()


def test_torch_solver_converges_like_numba_on_layer_problems():
    """The GPU-capable batched Newton path reaches the numba L-BFGS optimum (regression: its
    Hessian was once taken under no_grad, where torch.func gave NaN rows)."""
    from e2eplan.opt.planner import plan_in_cubes_batch

    head, centers, half = bent_corridor(6, seed=11)
    tail = torch.stack([centers[:, -1], torch.zeros_like(centers[:, -1]), torch.zeros_like(centers[:, -1])], 1)
    args = [a.numpy() for a in (head, tail, centers, half)]
    tight = dataclasses.replace(default_layer_options(), grad_tol=1e-7, max_iterations=2000)  # the layer stops early
    a = plan_in_cubes_batch(*args, options=tight)
    b = plan_in_cubes_batch(*args, options=tight, backend="torch")
    assert a.converged.all() and b.converged.all()
    np.testing.assert_allclose(b.cost, a.cost, rtol=1e-6)


def test_torch_solver_path_never_leaves_the_tensors(monkeypatch):
    """solver="torch" is the GPU path (here on the CPU): no numpy round trip anywhere in the
    forward and backward, and it reaches the numba path's optimum and gradient."""
    head, centers, half = bent_corridor(3, seed=2)
    w = torch.randn(3, 3, 3, generator=torch.Generator().manual_seed(0))

    def run(solver):
        c = centers.clone().requires_grad_(True)
        q, T, info = CubeTrajectoryLayer(solver=solver, retry_iterations=0)(head, None, c, half)
        (g,) = torch.autograd.grad((q * w).sum() + T.sum(), c)
        return q.detach(), info, g

    q_n, info_n, g_n = run("numba")

    def no_numpy(*_a, **_k):
        raise AssertionError("the torch path called Tensor.numpy()")

    monkeypatch.setattr(torch.Tensor, "numpy", no_numpy)
    q_t, info_t, g_t = run("torch")
    monkeypatch.undo()
    both = info_n.converged & info_t.converged
    assert both.sum() >= 2
    torch.testing.assert_close(q_t[both], q_n[both], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(g_t[both], g_n[both], atol=1e-4, rtol=1e-3)
    torch.testing.assert_close(info_t.max_violation[both], info_n.max_violation[both], atol=1e-5, rtol=1e-4)


def test_max_violation_is_the_dense_check_of_the_returned_trajectory():
    from e2eplan.opt import objective
    from e2eplan.traj import minco

    head, centers, half = bent_corridor(3, seed=4, half=0.35)
    layer = CubeTrajectoryLayer(retry_iterations=0)
    q, T, info = layer(head, None, centers, half)
    tail = _tail_of(centers)
    for b in range(3):
        coeffs = minco.coefficients(head[b].numpy(), tail[b].numpy(), q[b].numpy(), T[b].numpy())
        d = objective.dense_violations(coeffs, T[b].numpy(), head[b].numpy(), centers[b].numpy(),
                                       half[b].numpy(), layer.limits, layer.options.check_samples)
        assert float(info.max_violation[b]) == pytest.approx(max(d.values()), abs=1e-9)
