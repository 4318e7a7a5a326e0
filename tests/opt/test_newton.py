"""The compiled Newton polish (e2eplan.opt.newton) against autograd and the torch polish."""

import dataclasses

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from e2eplan.opt import newton
from e2eplan.opt.layer import CubeTrajectoryLayer, default_layer_options
from e2eplan.opt.newton_torch import hessian
from e2eplan.opt.newton_torch import newton as newton_torch
from e2eplan.opt.planner import polish_batch
from tests.opt.layer_cases import bent_corridor


def _problem(B, seed, half=0.6, stiff=False):
    head, centers, halves = bent_corridor(B, seed=seed, half=half)
    opts = default_layer_options()
    if stiff:
        opts = dataclasses.replace(opts, weight_between=0.0, weight_cube=2e5, smoothing_cube=1e-2,
                                   grad_tol=1e-7, max_iterations=2000)  # the KKT test's stiff case
    layer = CubeTrajectoryLayer(options=opts, retry_iterations=0)
    tail = torch.stack([centers[:, -1], torch.zeros_like(centers[:, -1]), torch.zeros_like(centers[:, -1])], 1)
    return layer, (head, tail, centers, halves)


@pytest.mark.parametrize("stiff", [False, True])
def test_fd_hessian_matches_autograd_and_the_polish_reaches_stationarity(stiff):
    layer, args = _problem(3, seed=1 if stiff else 3, half=0.3 if stiff else 0.6, stiff=stiff)
    x0, *_ = layer._solve(*args)
    x, H, cost, energy, gnorm, taken, status = polish_batch(
        x0.numpy(), *(a.numpy() for a in args), layer.limits, rho=layer.rho, options=layer.options,
        pieces=4, steps=30, grad_tol=1e-10, damping=1e-9)
    from e2eplan.opt.newton_torch import gradient

    J, g = gradient(layer._f, torch.as_tensor(x), args)
    H_ad = hessian(layer._f, torch.as_tensor(x), args)
    rel = (torch.as_tensor(H) - H_ad).abs().amax((1, 2)) / H_ad.abs().amax((1, 2))
    assert float(rel.max()) < 1e-5  # central differences of the analytic gradient
    np.testing.assert_allclose(cost, J.numpy(), rtol=1e-10)  # the numba and torch objectives agree
    assert np.all(gnorm <= 1e-6 * np.maximum(1.0, np.abs(cost)))
    np.testing.assert_allclose(g.abs().amax(-1).numpy(), gnorm, rtol=1e-6, atol=1e-7)  # rounding of two codes
    # the torch (autograd-Hessian) polish from the same start ends at the same point
    rt = newton_torch(layer._f, x0, args, steps=30, damping=1e-9, grad_tol=1e-10, keep_best=True)
    np.testing.assert_allclose(x, rt.x.numpy(), atol=1e-6)


def test_polish_flags_non_finite_input_and_never_returns_nan():
    layer, (head, tail, centers, halves) = _problem(3, seed=0)
    x0, *_ = layer._solve(head, tail, centers, halves)
    centers = centers.clone()
    centers[1, 4, 0] = float("nan")
    x, H, cost, energy, gnorm, taken, status = polish_batch(
        x0.numpy(), head.numpy(), tail.numpy(), centers.numpy(), halves.numpy(), layer.limits,
        rho=layer.rho, options=layer.options, pieces=4)
    assert status[1] == 4 and np.isinf(gnorm[1]) and np.array_equal(H[1], np.eye(13))
    assert np.isfinite(x).all() and np.isfinite(H).all()
    assert np.all(status[[0, 2]] == 0)


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 8), st.integers(0, 10_000), st.floats(0.1, 5.0), st.booleans())
def test_shifted_cholesky_factors_a_positive_definite_shift(n, seed, low, negative):
    low = -low if negative else low
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    H = Q @ np.diag(np.linspace(low, 10.0, n)) @ Q.T
    L = np.empty((n, n))
    mu = newton.shifted_cholesky(H, 1e-9, L)
    assert np.isfinite(mu) and mu >= 1e-9 * max(1.0, np.abs(np.diag(H)).max())
    np.testing.assert_allclose(L @ L.T, H + mu * np.eye(n), atol=1e-9 * max(1.0, mu))
    assert np.linalg.eigvalsh(H + mu * np.eye(n)).min() > 0
    b = rng.normal(size=n)
    out = np.empty(n)
    newton.cholesky_solve(L, b, out)
    A = H + mu * np.eye(n)
    np.testing.assert_allclose(A @ out, b, atol=1e-13 * np.linalg.cond(A) * max(1.0, np.abs(b).max()))
