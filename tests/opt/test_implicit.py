"""The generic implicit-differentiation machinery against closed forms and re-solved optima."""

import pytest
import torch

from e2eplan.opt.implicit import implicit_output
from e2eplan.opt.newton_torch import gradient, hessian, newton, shifted_solve


@pytest.fixture(autouse=True)
def _float64():
    old = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    yield
    torch.set_default_dtype(old)


def _quadratic(x, A, phi):
    return 0.5 * torch.einsum("bi,bij,bj->b", x, A, x) - (phi * x).sum(-1) + 0.1 * (x**4).sum(-1)


def _spd(B, D, seed):
    g = torch.Generator().manual_seed(seed)
    M = torch.randn(B, D, D, generator=g)
    return M @ M.transpose(-1, -2) + D * torch.eye(D)


def test_hessian_matches_closed_form():
    A = _spd(3, 4, 0)
    x = torch.randn(3, 4)
    params = (A, torch.zeros(3, 4))
    J, g = gradient(_quadratic, x, params)
    H = hessian(_quadratic, x, params)
    torch.testing.assert_close(J, _quadratic(x, *params))
    expected = A + torch.diag_embed(1.2 * x**2)
    torch.testing.assert_close(H, expected)
    torch.testing.assert_close(g, torch.einsum("bij,bj->bi", A, x) + 0.4 * x**3)


def test_implicit_gradient_matches_finite_differences_of_the_resolved_optimum():
    B, D = 4, 3
    A = _spd(B, D, 1)
    phi = torch.randn(B, D, requires_grad=True)

    def solve(p):
        r = newton(_quadratic, torch.zeros(B, D), (A, p.detach()), steps=50, damping=1e-12,
                   grad_tol=1e-13, keep_best=True)
        assert float(r.grad_norm.max()) < 1e-10 and (r.status == 0).all()
        return r.x, r.hessian

    x_star, H = solve(phi)
    out = implicit_output(_quadratic, x_star, (A, phi), H, damping=0.0)
    torch.testing.assert_close(out, x_star)  # the value is exactly x*
    w = torch.randn(B, D)
    (grad,) = torch.autograd.grad((out * w).sum(), phi)
    eps = 1e-6
    fd = torch.zeros(B, D)
    for d in range(D):
        e = torch.zeros(B, D)
        e[:, d] = eps
        xp, _ = solve(phi.detach() + e)
        xm, _ = solve(phi.detach() - e)
        fd[:, d] = ((xp - xm) * w).sum(-1) / (2 * eps)
    torch.testing.assert_close(grad, fd, rtol=1e-5, atol=1e-7)


def test_mask_gives_zero_gradient_and_no_nan():
    B, D = 3, 2
    A = _spd(B, D, 2)
    phi = torch.randn(B, D, requires_grad=True)
    x = torch.zeros(B, D)
    H = hessian(_quadratic, x, (A, phi.detach()))
    mask = torch.tensor([True, False, True])
    out = implicit_output(_quadratic, x, (A, phi), H, damping=1e-9, mask=mask)
    (grad,) = torch.autograd.grad(out.sum(), phi)
    assert torch.all(grad[1] == 0)
    assert torch.all(grad[0] != 0)
    assert torch.isfinite(grad).all()


def test_shifted_solve_handles_indefinite_and_nan():
    H = torch.stack([torch.diag(torch.tensor([1.0, -2.0])), torch.full((2, 2), float("nan")), torch.eye(2)])
    rhs = torch.ones(3, 2)
    s, ok = shifted_solve(H, rhs, 1e-6)
    assert ok.tolist() == [True, False, True]
    assert torch.isfinite(s).all()
    torch.testing.assert_close(s[2], torch.ones(2) / (1 + 1e-6), rtol=1e-5, atol=1e-8)


def test_unrolled_loop_is_differentiable_and_matches_the_implicit_gradient():
    """keep_graph: the unrolled Newton iterates carry the parameters' gradient, which at
    convergence equals the implicit one."""
    B, D = 3, 4
    A = _spd(B, D, 3)
    phi = torch.randn(B, D, requires_grad=True)
    r = newton(_quadratic, torch.zeros(B, D), (A, phi), steps=30, damping=1e-12, grad_tol=0.0,
               keep_graph=True)
    assert r.x.requires_grad and float(r.grad_norm.max()) < 1e-9
    w = torch.randn(B, D)
    (g_unroll,) = torch.autograd.grad((r.x * w).sum(), phi)
    out = implicit_output(_quadratic, r.x.detach(), (A, phi), r.hessian, damping=0.0)
    (g_implicit,) = torch.autograd.grad((out * w).sum(), phi)
    torch.testing.assert_close(g_unroll, g_implicit, rtol=1e-6, atol=1e-9)


def test_torch_and_numba_shift_rules_agree():
    """One shift rule in two languages: the same μ for indefinite and definite matrices."""
    import numpy as np

    from e2eplan.opt import newton as newton_numba
    from e2eplan.opt.newton_torch import shifted_cholesky

    g = torch.Generator().manual_seed(5)
    Q, _ = torch.linalg.qr(torch.randn(4, 5, 5, generator=g))
    lows = torch.tensor([-3.0, -0.1, 0.5, 2.0])
    H = Q @ torch.diag_embed(torch.stack([torch.linspace(float(lo), 10.0, 5) for lo in lows])) @ Q.transpose(-1, -2)
    H = 0.5 * (H + H.transpose(-1, -2))
    L, mu, ok = shifted_cholesky(H, 1e-6)
    assert ok.all()
    for b in range(4):
        Ln = np.empty((5, 5))
        mu_n = newton_numba.shifted_cholesky(H[b].numpy(), 1e-6, Ln)
        assert float(mu[b]) == pytest.approx(mu_n, rel=1e-12)
        np.testing.assert_allclose(L[b].numpy(), Ln, atol=1e-10)
