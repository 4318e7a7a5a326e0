"""MINCO (s = 3): coefficients against an independent QP, continuity, boundary states, energy
and its adjoint gradients, the torch path against the numpy reference."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from e2eplan.traj import banded, minco, minco_torch, poly

SETTINGS = settings(max_examples=25, deadline=None)


def random_problem(seed, n_pieces):
    rng = np.random.default_rng(seed)
    head = rng.normal(size=(3, 3))
    tail = rng.normal(size=(3, 3))
    q = rng.normal(scale=2.0, size=(n_pieces - 1, 3))
    T = rng.uniform(0.2, 3.0, size=n_pieces)
    return head, tail, q, T


def qp_coefficients(head, tail, q, T):
    """Independent reference: minimise Σ∫‖jerk‖² over all 6N coefficients subject to the
    boundary states, the waypoints and C² continuity only (dense KKT solve, per axis)."""
    n = len(T)
    nv = 6 * n
    Q = np.zeros((nv, nv))
    for i, Ti in enumerate(T):
        for a in range(3, 6):
            for b in range(3, 6):
                e = a + b - 5
                Q[6 * i + a, 6 * i + b] = poly.FALLING[3, a] * poly.FALLING[3, b] * Ti ** e / e
    rows, rhs = [], []

    def row(i, t, k):
        r = np.zeros(nv)
        r[6 * i:6 * i + 6] = poly.basis(np.array(t), k)
        return r

    for k in range(3):
        rows.append(row(0, 0.0, k))
        rhs.append(head[k])
        rows.append(row(n - 1, T[-1], k))
        rhs.append(tail[k])
    for i in range(n - 1):
        rows.append(row(i, T[i], 0))
        rhs.append(q[i])
        for k in range(3):
            rows.append(row(i, T[i], k) - row(i + 1, 0.0, k))
            rhs.append(np.zeros(3))
    A = np.array(rows)
    B = np.array(rhs)
    m = A.shape[0]
    K = np.block([[2 * Q, A.T], [A, np.zeros((m, m))]])
    sol = np.linalg.solve(K, np.vstack([np.zeros((nv, 3)), B]))
    return sol[:nv].reshape(n, 6, 3)


@SETTINGS
@given(seed=st.integers(0, 10_000), n_pieces=st.integers(1, 7))
def test_coefficients_match_independent_qp(seed, n_pieces):
    head, tail, q, T = random_problem(seed, n_pieces)
    c = minco.coefficients(head, tail, q, T)
    ref = qp_coefficients(head, tail, q, T)
    scale = max(1.0, np.abs(ref).max())
    assert np.abs(c - ref).max() <= 1e-7 * scale


@SETTINGS
@given(seed=st.integers(0, 10_000), n_pieces=st.integers(1, 7))
def test_c4_continuity_and_boundary_states(seed, n_pieces):
    head, tail, q, T = random_problem(seed, n_pieces)
    c = minco.coefficients(head, tail, q, T)
    scale = max(1.0, np.abs(c).max() * max(1.0, T.max()) ** 5)
    for k in range(3):
        assert np.allclose(poly.evaluate_local(c, 0, 0.0, k), head[k], atol=1e-9 * scale)
        assert np.allclose(poly.evaluate_local(c, n_pieces - 1, T[-1], k), tail[k],
                           atol=1e-9 * scale)
    for i in range(n_pieces - 1):
        assert np.allclose(poly.evaluate_local(c, i, T[i], 0), q[i], atol=1e-9 * scale)
        for k in range(5):
            left = poly.evaluate_local(c, i, T[i], k)
            right = poly.evaluate_local(c, i + 1, 0.0, k)
            assert np.allclose(left, right, atol=1e-8 * scale), (i, k)


def test_banded_solves_match_dense():
    rng = np.random.default_rng(0)
    for T in (rng.uniform(0.3, 2.0, 5), np.full(3, 0.05), np.array([4.0, 0.1, 2.0, 7.0])):
        ab = np.empty((6 * len(T), 2 * minco.BAND + 1))
        minco.fill_system(T, ab)
        A = banded.band_to_dense(ab, minco.BAND)
        banded.factor(ab, minco.BAND, minco.BAND)
        rhs = rng.normal(size=(A.shape[0], 3))
        x = rhs.copy()
        banded.solve(ab, minco.BAND, minco.BAND, x)
        y = rhs.copy()
        banded.solve_transposed(ab, minco.BAND, minco.BAND, y)
        assert np.allclose(x, np.linalg.solve(A, rhs), rtol=1e-8, atol=1e-8)
        assert np.allclose(y, np.linalg.solve(A.T, rhs), rtol=1e-8, atol=1e-8)


def test_energy_matches_quadrature():
    head, tail, q, T = random_problem(3, 4)
    c = minco.coefficients(head, tail, q, T)
    s = np.linspace(0.0, 1.0, 4001)
    jerk = poly.sample_pieces(c, T, s, 3)
    integrand = (jerk ** 2).sum(-1)
    quad = (np.trapezoid(integrand, s, axis=1) * T).sum()
    assert minco.energy(c, T) == pytest.approx(quad, rel=1e-6)


@SETTINGS
@given(seed=st.integers(0, 10_000), n_pieces=st.integers(1, 6))
def test_energy_gradient_matches_finite_differences(seed, n_pieces):
    head, tail, q, T = random_problem(seed, n_pieces)

    def E(q_, T_):
        return minco.energy(minco.coefficients(head, tail, q_, T_), T_)

    e, gq, gT = minco.energy_grad(head, tail, q, T)
    assert e == pytest.approx(E(q, T), rel=1e-12)
    h = 1e-6
    fd_T = np.array([(E(q, T + h * ei) - E(q, T - h * ei)) / (2 * h) for ei in np.eye(n_pieces)])
    fd_q = np.zeros_like(q)
    for idx in np.ndindex(q.shape):
        d = np.zeros_like(q)
        d[idx] = h
        fd_q[idx] = (E(q + d, T) - E(q - d, T)) / (2 * h)
    scale = max(1.0, np.abs(gT).max(), np.abs(gq).max() if gq.size else 0.0)
    assert np.abs(gT - fd_T).max() <= 1e-5 * scale
    if gq.size:
        assert np.abs(gq - fd_q).max() <= 1e-5 * scale


def _t(a, dtype=torch.float64):
    return torch.tensor(np.asarray(a), dtype=dtype)


def test_torch_matches_numpy_float64_and_float32():
    problems = [random_problem(s, 4) for s in range(6)]
    head, tail, q, T = (np.stack(a) for a in zip(*problems))
    ref = np.stack([minco.coefficients(*p) for p in problems])
    ref_e = np.array([minco.energy(r, p[3]) for r, p in zip(ref, problems)])
    c64 = minco_torch.coefficients(_t(head), _t(tail), _t(q), _t(T))
    assert np.abs(c64.numpy() - ref).max() <= 1e-10 * np.abs(ref).max()
    assert np.allclose(minco_torch.energy(c64, _t(T)).numpy(), ref_e, rtol=1e-10)
    f32 = torch.float32
    c32 = minco_torch.coefficients(_t(head, f32), _t(tail, f32), _t(q, f32), _t(T, f32))
    assert c32.dtype == f32
    assert np.abs(c32.double().numpy() - ref).max() <= 1e-3 * np.abs(ref).max()
    e32 = minco_torch.energy(c32, _t(T, f32)).double().numpy()
    assert np.allclose(e32, ref_e, rtol=1e-2)


def test_torch_autograd_matches_adjoint_gradient():
    head, tail, q, T = random_problem(11, 5)
    qt = _t(q)[None].requires_grad_(True)
    Tt = _t(T)[None].requires_grad_(True)
    e = minco_torch.energy(minco_torch.coefficients(_t(head)[None], _t(tail)[None], qt, Tt), Tt)
    e.sum().backward()
    _, gq, gT = minco.energy_grad(head, tail, q, T)
    assert np.allclose(qt.grad[0].numpy(), gq, rtol=1e-8, atol=1e-8)
    assert np.allclose(Tt.grad[0].numpy(), gT, rtol=1e-8, atol=1e-8)


def test_evaluate_global_time_locates_pieces():
    head, tail, q, T = random_problem(5, 3)
    c = minco.coefficients(head, tail, q, T)
    t = np.array([0.0, T[0], T[0] + 0.5 * T[1], T.sum(), T.sum() + 1.0])
    p = poly.evaluate(c, T, t)
    assert np.allclose(p[0], head[0])
    assert np.allclose(p[1], q[0])
    assert np.allclose(p[3], tail[0])
    assert np.allclose(p[4], tail[0])  # clipped to the end


def test_shape_errors():
    head, tail, q, T = random_problem(0, 3)
    with pytest.raises(ValueError):
        minco.coefficients(head, tail, q[:1], T)
    with pytest.raises(ValueError):
        minco.coefficients(head[:2], tail, q, T)


def test_torch_system_matrix_cache_survives_torch_func_transforms():
    """The cached constant tensors of A(T) are made outside any torch.func transform: filled
    first inside a hessian, they still serve a later jacrev(grad) (torch 2.13 raised
    "INTERNAL ASSERT FAILED ... escaped?" there), with the same numbers."""
    import torch

    from e2eplan.traj import minco_torch

    minco_torch._selection_cached.cache_clear()
    T = torch.tensor([0.7, 1.3, 0.9, 2.1], dtype=torch.float64)
    g = lambda t: (minco_torch.system_matrix(t[None])[0] ** 2).sum()  # noqa: E731
    H1 = torch.func.hessian(g)(T)
    H2 = torch.func.jacrev(torch.func.grad(g))(T)
    torch.testing.assert_close(H1, H2)
    assert H1.abs().max() > 0
