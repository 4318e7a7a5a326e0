"""The corridor objective: numpy reference == numba kernel == torch, gradients against
autograd and finite differences, twice differentiable in x and the parameters."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from e2eplan.opt import (
    Limits,
    SolverOptions,
    kernels,
    objective,
    objective_torch,
    penalties,
    planner,
)
from tests.opt.corridors import feasible_corridor

OPTS = SolverOptions(weight_tie=0.3, cube_margin=0.02)
RHO = 10.0


def perturbed_problem(seed, boxes=False, shrink=0.3):
    """A corridor with small cubes and a perturbed start, so that every penalty is active."""
    rng = np.random.default_rng(seed)
    head, tail, centers, half, _, _ = feasible_corridor(seed, boxes=boxes)
    half = half * shrink
    hb, tb, cb, hfb, lam = planner.prepare_batch(head[None], tail[None], centers[None],
                                                 half[None], 4)
    q0, T0 = planner.warm_start(hb, tb, cb, 4, OPTS)
    x = planner.pack_x(q0, T0, OPTS)[0] + rng.normal(scale=0.4, size=13)
    head = head.copy()
    head[1] = rng.normal(scale=3.0, size=3)  # fast start: speed and thrust limits bite
    head[2] = rng.normal(scale=6.0, size=3)
    return x, head, tail, centers, half


def compiled_objective(x, arrays, prm):
    """J, the energy and ∇ₓJ (n,) of one problem by the layer's compiled call
    (:func:`kernels.finish_batch`, with H = I: its factor is not looked at here).
    ``arrays`` = (head, tail, centers, half) as the kernels take them (``prepare_batch``'s)."""
    x = np.ascontiguousarray(x, dtype=np.float64)[None]
    n = x.shape[1]
    cost, energy, viol, grad = np.empty(1), np.empty(1), np.empty(1), np.empty((1, n))
    kernels.finish_batch(x, 4, *(np.ascontiguousarray(a[None]) for a in arrays), prm, 1e-9, np.eye(n)[None],
                         np.zeros((1, n, n)), cost, energy, grad, viol, np.zeros(1, np.bool_))
    return cost[0], energy[0], grad[0]


def kernel_eval(x, head, tail, centers, half, options=OPTS):
    hb, tb, cb, hfb, lam = planner.prepare_batch(head[None], tail[None], centers[None],
                                                 half[None], 4)
    prm = planner.pack_params(Limits(), options, RHO, lam)
    return compiled_objective(x, (hb[0], tb[0], cb[0], hfb[0]), prm)


def numpy_eval(x, head, tail, centers, half, options=OPTS):
    return objective.total_cost(x[:9].reshape(3, 3), x[9:], head, tail, centers, half,
                                Limits(), RHO, options, 4)


def torch_args(head, tail, centers, half, dtype=torch.float64):
    return [torch.tensor(a[None], dtype=dtype) for a in (head, tail, centers, half)]


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 1000), boxes=st.booleans())
def test_three_paths_agree(seed, boxes):
    x, head, tail, centers, half = perturbed_problem(seed, boxes)
    f_k, e_k, g_k = kernel_eval(x, head, tail, centers, half)
    f_np = numpy_eval(x, head, tail, centers, half)
    X = torch.tensor(x[None], requires_grad=True)
    f_t = objective_torch.cost_x(X, *torch_args(head, tail, centers, half), rho=RHO,
                                 options=OPTS)
    f_t.sum().backward()
    assert f_k == pytest.approx(f_np, rel=1e-10)
    assert f_t.item() == pytest.approx(f_np, rel=1e-10)
    assert np.abs(X.grad[0].numpy() - g_k).max() <= 1e-8 * max(1.0, np.abs(g_k).max())
    X32 = torch.tensor(x[None], dtype=torch.float32)
    f32 = objective_torch.cost_x(X32, *torch_args(head, tail, centers, half, torch.float32),
                                 rho=RHO, options=OPTS)
    assert f32.dtype == torch.float32
    assert f32.item() == pytest.approx(f_np, rel=2e-3)


def test_kernel_gradient_matches_finite_differences():
    x, head, tail, centers, half = perturbed_problem(7)
    _, _, g = kernel_eval(x, head, tail, centers, half)
    h = 1e-6
    fd = np.array([(numpy_eval(x + h * e, head, tail, centers, half)
                    - numpy_eval(x - h * e, head, tail, centers, half)) / (2 * h)
                   for e in np.eye(x.size)])
    assert np.abs(fd - g).max() <= 1e-5 * max(1.0, np.abs(g).max())


def test_smoothed_l1_is_c2_and_matches_kernel():
    mu = 0.1
    xs = np.linspace(-0.2, 0.3, 501)
    f = objective.smoothed_l1(xs, mu)
    ft = objective_torch.smoothed_l1(torch.tensor(xs), mu).numpy()
    fk = np.array([penalties.smoothed_l1_s(float(v), mu)[0] for v in xs])
    assert np.allclose(f, ft) and np.allclose(f, fk)
    assert (f >= 0).all() and (f[xs <= 0] == 0).all()
    d2 = np.diff(f, 2) / (xs[1] - xs[0]) ** 2
    assert np.abs(np.diff(d2)).max() < 0.1 * np.abs(d2).max()  # f'' continuous: no jump


def test_twice_differentiable_in_x_and_parameters():
    x, head, tail, centers, half = perturbed_problem(3)
    H_, T_, C_, HF_ = torch_args(head, tail, centers, half)
    X = torch.tensor(x[None])

    def f(x_, c_, hf_, h_, t_):
        return objective_torch.cost_x(x_, h_, t_, c_, hf_, rho=RHO, options=OPTS).sum()

    H = torch.func.hessian(f)(X, C_, HF_, H_, T_)
    assert torch.isfinite(H).all()
    H2 = H.reshape(13, 13)
    assert torch.allclose(H2, H2.T, rtol=1e-6, atol=1e-6 * H2.abs().max())
    mixed = torch.func.jacrev(torch.func.grad(f, argnums=0), argnums=(1, 2, 3, 4))(
        X, C_, HF_, H_, T_)
    for m in mixed:
        assert torch.isfinite(m).all() and m.abs().max() > 0
    # the Hessian against finite differences of the analytic (kernel) gradient
    h = 1e-5
    fd = np.stack([(kernel_eval(x + h * e, head, tail, centers, half)[2]
                    - kernel_eval(x - h * e, head, tail, centers, half)[2]) / (2 * h)
                   for e in np.eye(13)])
    assert np.abs(fd - H2.numpy()).max() <= 1e-4 * H2.abs().max().item()


def test_cost_terms_sum_to_total_and_batch_independent():
    probs = [perturbed_problem(s) for s in (1, 2)]
    X = torch.tensor(np.stack([p[0] for p in probs]))
    args = [torch.tensor(np.stack(a)) for a in zip(*[p[1:] for p in probs])]
    q, tau = objective_torch.split_x(X, 4)
    terms = objective_torch.cost_terms(q, tau, *args, rho=RHO, options=OPTS)
    total = objective_torch.total_cost(q, tau, *args, rho=RHO, options=OPTS)
    assert torch.allclose(sum(terms.values()), total)
    for b, p in enumerate(probs):
        assert total[b].item() == pytest.approx(numpy_eval(*p), rel=1e-10)
    assert torch.allclose(objective_torch.join_x(q, tau), X)


@pytest.mark.parametrize("boxes", [False, True])
def test_one_batched_body_for_numpy_and_torch(boxes):
    """The objective is written once: its batched bodies take a numpy batch as they take a
    torch one (each term per problem equal to round-off, the torch terms keep the dtype and
    device), and the torch entry points are those bodies, not copies."""
    probs = [perturbed_problem(s, boxes=boxes) for s in (3, 4, 5)]
    xs = np.stack([p[0] for p in probs])
    arrays = [np.stack(a) for a in zip(*[p[1:] for p in probs])]
    q, tau = objective.split_x(xs, 4)
    t_np = objective.cost_terms_batch(q, tau, *arrays, Limits(), RHO, OPTS)
    qt, taut = objective.split_x(torch.tensor(xs), 4)
    t_t = objective.cost_terms_batch(qt, taut, *(torch.tensor(a) for a in arrays), Limits(), RHO,
                                     OPTS)
    assert list(t_np) == list(t_t) == ["energy", "time", "cube", "between", "limits", "tie"]
    for k in t_np:
        assert isinstance(t_np[k], np.ndarray) and t_t[k].dtype == torch.float64
        np.testing.assert_allclose(t_np[k], t_t[k].numpy(), rtol=1e-10, atol=1e-12)
    assert min(t_np["cube"]) > 0 and min(t_np["limits"]) > 0  # active, so the check can fail
    np.testing.assert_allclose(objective.cost_x(xs, *arrays, Limits(), RHO, OPTS),
                               [numpy_eval(*p) for p in probs], rtol=1e-12)
    assert objective_torch.cost_terms is objective.cost_terms_batch
    assert np.array_equal(objective.join_x(q, tau), xs)


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 1000), boxes=st.booleans())
def test_dense_check_numpy_torch_and_numba_agree(seed, boxes):
    """One dense rule, three callers: the numpy reference, the torch check of the layer and
    the kernels' twin, on perturbed (violating) trajectories."""
    from e2eplan.opt import dense
    from e2eplan.traj import minco

    x, head, tail, centers, half = perturbed_problem(seed, boxes)
    T = objective.durations(x[9:], OPTS)
    coeffs = minco.coefficients(head, tail, x[:9].reshape(3, 3), T)
    ref = objective.dense_violations(coeffs, T, head, centers, half, Limits(), 16)
    assert max(ref.values()) > 0.0  # something is violated, so the test can fail
    got = objective_torch.dense_violation(
        torch.tensor(coeffs[None]), torch.tensor(T[None]),
        *torch_args(head, tail, centers, half)[0:1], *torch_args(head, tail, centers, half)[2:],
        Limits(), 16)
    assert got.item() == pytest.approx(max(ref.values()), rel=1e-12, abs=1e-12)
    hb, tb, cb, hfb, lam = planner.prepare_batch(head[None], tail[None], centers[None],
                                                 half[None], 4)
    kernels.ensure_fresh_cache()
    viol = np.empty(1)
    dense.dense_check_batch(4, np.ascontiguousarray(coeffs.reshape(1, -1, 3)), T[None], hb, cb,
                            hfb, planner.pack_params(Limits(), OPTS.__class__(check_samples=16),
                                                     RHO, lam), viol)
    assert viol[0] == pytest.approx(max(ref.values()), rel=1e-12, abs=1e-12)
