"""The generic implicit-differentiation machinery against closed forms and re-solved optima."""

import torch

from e2eplan.opt.implicit import batched_hessian, damped_solve, implicit_output, newton_polish

import pytest


@pytest.fixture(autouse=True)
def _float64():
    old = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    yield
    torch.set_default_dtype(old)


def _quadratic(A, phi):
    return lambda x: 0.5 * torch.einsum("bi,bij,bj->b", x, A, x) - (phi * x).sum(-1) + 0.1 * (x**4).sum(-1)


def _spd(B, D, seed):
    g = torch.Generator().manual_seed(seed)
    M = torch.randn(B, D, D, generator=g)
    return M @ M.transpose(-1, -2) + D * torch.eye(D)


def test_hessian_matches_closed_form():
    A = _spd(3, 4, 0)
    x = torch.randn(3, 4)
    J, g, H = batched_hessian(_quadratic(A, torch.zeros(3, 4)), x)
    expected = A + torch.diag_embed(1.2 * x**2)
    torch.testing.assert_close(H, expected)
    torch.testing.assert_close(g, torch.einsum("bij,bj->bi", A, x) + 0.4 * x**3)


def test_implicit_gradient_matches_finite_differences_of_the_resolved_optimum():
    B, D = 4, 3
    A = _spd(B, D, 1)
    phi = torch.randn(B, D, requires_grad=True)

    def solve(p):
        x, gn, H = newton_polish(_quadratic(A, p.detach()), torch.zeros(B, D), steps=50, damping=1e-12, grad_tol=1e-13)
        assert float(gn.max()) < 1e-10
        return x, H

    x_star, H = solve(phi)
    out = implicit_output(_quadratic(A, phi), x_star, H, damping=0.0)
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
    _, _, H = batched_hessian(_quadratic(A, phi.detach()), x)
    mask = torch.tensor([True, False, True])
    out = implicit_output(_quadratic(A, phi), x, H, damping=1e-9, mask=mask)
    (grad,) = torch.autograd.grad(out.sum(), phi)
    assert torch.all(grad[1] == 0)
    assert torch.all(grad[0] != 0)
    assert torch.isfinite(grad).all()


def test_damped_solve_handles_indefinite_and_nan():
    H = torch.stack([torch.diag(torch.tensor([1.0, -2.0])), torch.full((2, 2), float("nan")), torch.eye(2)])
    rhs = torch.ones(3, 2)
    s, ok = damped_solve(H, rhs, 1e-6)
    assert ok.tolist() == [True, False, True]
    assert torch.isfinite(s).all()
    torch.testing.assert_close(s[2], torch.ones(2) / (1 + 1e-6), rtol=1e-5, atol=1e-8)
