"""The kernels' partials behind the layer's compiled implicit backward (the gradient of
finish_batch, the mixed derivative of implicit_vjp_batch, energy_batch) and the penalties' curvature
twins, against torch autograd of the torch objective (exact) and central differences."""

import dataclasses
import math

import numpy as np
import pytest
import torch
from hypothesis import example, given, settings
from hypothesis import strategies as st

from e2eplan.opt import Limits, kernels, objective_torch, penalties, planner
from e2eplan.ops import torch_ops
from e2eplan.traj import minco_torch
from e2eplan.traj.flatness import GRAVITY
from tests.opt.test_objective import OPTS, RHO, compiled_objective, perturbed_problem, torch_args

MU = 0.05
LIM = Limits()
COS_TILT = math.cos(math.radians(LIM.tilt_max_deg))

CURVATURES = {
    # name: (gradient twin (x, y, z) -> (value, gx, gy, gz), curvature twin (x, u) -> H u,
    #        vectorised body for torch, scale of x)
    "speed": (lambda x, y, z: penalties.norm_limit_s(x, y, z, LIM.v_max, MU),
              lambda x, u: penalties.norm_limit_hvp_s(*x, LIM.v_max, MU, *u),
              lambda a, o: penalties.norm_limit_penalty(a, LIM.v_max, MU, o)[0], 4.0),
    "thrust": (lambda x, y, z: penalties.thrust_s(x, y, z, GRAVITY, LIM.thrust_min, LIM.thrust_max, MU),
               lambda x, u: penalties.thrust_hvp_s(*x, GRAVITY, LIM.thrust_min, LIM.thrust_max, MU, *u),
               lambda a, o: penalties.thrust_penalty(a, GRAVITY, LIM.thrust_min, LIM.thrust_max, MU, o)[0],
               10.0),
    "tilt": (lambda x, y, z: penalties.tilt_s(x, y, z, GRAVITY, COS_TILT, MU),
             lambda x, u: penalties.tilt_hvp_s(*x, GRAVITY, COS_TILT, MU, *u),
             lambda a, o: penalties.tilt_penalty(a, GRAVITY, COS_TILT, MU, o)[0], 12.0),
}


@pytest.mark.parametrize("name", sorted(CURVATURES))
def test_curvature_twin_matches_differences_of_the_gradient_and_autograd(name):
    grad_twin, hvp, body, scale = CURVATURES[name]
    rng = np.random.default_rng(0)
    x = rng.normal(scale=scale, size=(400, 3))
    u = rng.normal(size=(400, 3))
    got = np.array([hvp(tuple(p), tuple(w)) for p, w in zip(x, u)])
    assert (np.abs(got).max(1) > 0).sum() > 100 and (np.abs(got).max(1) == 0).sum() > 10
    eps = 1e-6
    fd = np.array([(np.array(grad_twin(*(p + eps * w))[1:]) - np.array(grad_twin(*(p - eps * w))[1:]))
                   / (2 * eps) for p, w in zip(x, u)])
    np.testing.assert_allclose(got, fd, rtol=1e-6, atol=1e-6)
    X = torch.tensor(x, requires_grad=True)
    (g,) = torch.autograd.grad(body(X, torch_ops()).sum(), X, create_graph=True)
    (auto,) = torch.autograd.grad((g * torch.tensor(u)).sum(), X)
    np.testing.assert_allclose(got, auto.numpy(), rtol=1e-10, atol=1e-10)


@given(p=st.floats(-1.0, 1.0), c=st.floats(-0.3, 0.3), h=st.floats(0.01, 0.5))
@settings(max_examples=60, deadline=None)
def test_cube_axis_sides_and_curvatures_are_the_penalty_derivatives(p, c, h):
    v, hi, lo = penalties.cube_axis_sides_s(p, c, h, MU)
    v0, g0 = penalties.cube_axis_s(p, c, h, MU)
    assert v == v0 and hi - lo == g0
    dhi, dlo = penalties.cube_axis_dd_s(p, c, h, MU)
    e = 1e-7
    for dv, ref in ((lambda q: penalties.cube_axis_sides_s(q, c, h, MU)[1], dhi),
                    (lambda q: penalties.cube_axis_sides_s(q, c, h, MU)[2], -dlo)):
        assert (dv(p + e) - dv(p - e)) / (2 * e) == pytest.approx(ref, abs=1e-5 / MU)


def _problem(seed, boxes, options):
    x, head, tail, centers, half = perturbed_problem(seed, boxes)
    hb, tb, cb, hfb, lam = planner.prepare_batch(head[None], tail[None], centers[None], half[None], 4)
    prm = planner.pack_params(Limits(), options, RHO, lam)
    return np.ascontiguousarray(x), (hb[0], tb[0], cb[0], hfb[0]), prm


def _torch_J(x, arrays, options):
    H_, T_, C_, S_ = (torch.tensor(a[None], requires_grad=True) for a in arrays)
    X = torch.tensor(x[None], requires_grad=True)
    return objective_torch.cost_x(X, H_, T_, C_, S_, rho=RHO, options=options), X, (H_, T_, C_, S_)


OPTION_SETS = {"default": OPTS, "no_between": dataclasses.replace(OPTS, weight_between=0.0)}


def compiled_jvp(x, v, arrays, prm):
    """D_v ∂J/∂φ = ∂/∂φ [vᵀ∇ₓJ] (head, tail (3, 3), centers, half (M, 3)) by the layer's compiled
    backward: :func:`kernels.implicit_vjp_batch` with the factor L = I gives −∂/∂φ [vᵀ∇ₓJ]."""
    n = x.size
    outs = [np.empty((1, 3, 3)), np.empty((1, 3, 3)), np.empty((1, *arrays[2].shape)), np.empty((1, *arrays[2].shape))]
    kernels.implicit_vjp_batch(x[None], v[None], np.eye(n)[None], np.ones(1, np.bool_), 4,
                               *(np.ascontiguousarray(a[None]) for a in arrays), prm, *outs)
    return [-o[0] for o in outs]


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 1000), boxes=st.booleans(), which=st.sampled_from(sorted(OPTION_SETS)))
def test_compiled_gradient_equals_torch_autograd(seed, boxes, which):
    """J and ∇ₓJ of the layer's compiled call against autograd of the torch objective, on
    perturbed problems where every penalty is active, with and without the between-points term."""
    options = OPTION_SETS[which]
    x, arrays, prm = _problem(seed, boxes, options)
    f, _, g = compiled_objective(x, arrays, prm)
    J, X, _ = _torch_J(x, arrays, options)
    (ref,) = torch.autograd.grad(J.sum(), X)
    ref = ref[0].numpy()
    assert f == pytest.approx(J.item(), rel=1e-12)
    assert np.abs(ref - g).max() <= 1e-11 * max(1.0, np.abs(ref).max())


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 1000), boxes=st.booleans(), which=st.sampled_from(sorted(OPTION_SETS)))
@example(seed=417, boxes=False, which="default")
def test_param_grad_jvp_is_the_exact_mixed_derivative(seed, boxes, which):
    """D_v ∂J/∂φ = ∂/∂φ [vᵀ∇ₓJ] against torch's second-order autograd (round-off agreement,
    the layer's gradients stay as they were) and central differences of vᵀ∇ₓJ along a
    direction w in the parameters (the mixed partials are symmetric)."""
    options = OPTION_SETS[which]
    x, arrays, prm = _problem(seed, boxes, options)
    rng = np.random.default_rng(seed)
    v = rng.normal(size=x.size)
    got = compiled_jvp(x, v, arrays, prm)
    J, X, P = _torch_J(x, arrays, options)
    (gx,) = torch.autograd.grad(J.sum(), X, create_graph=True)
    refs = torch.autograd.grad((gx * torch.tensor(v[None])).sum(), P)
    for ref, g in zip(refs, got):
        ref = ref[0].numpy()
        assert np.abs(ref - g).max() <= 1e-9 * max(1.0, np.abs(ref).max())
    w = [rng.normal(size=a.shape) for a in arrays]
    eps = 1e-6
    vg = [v @ compiled_objective(x, [a + sign * eps * d for a, d in zip(arrays, w)], prm)[2] for sign in (1, -1)]
    fd = (vg[0] - vg[1]) / (2 * eps)
    exact = sum(float((g * d).sum()) for g, d in zip(got, w))
    scale = sum(float(np.abs(g * d).sum()) for g, d in zip(got, w))
    # a sanity check of the exact one above, relative to the size of the terms it sums: central
    # differences of a stiff penalty carry eps² times its third derivative (≤ 5e-6 of it over
    # 1200 problems, seeds 0-299)
    assert abs(fd - exact) <= 2e-5 * max(1.0, scale)


def test_energy_batch_equals_the_torch_minco_energy_and_its_gradient():
    rng = np.random.default_rng(3)
    B, N = 5, 4
    head = rng.normal(size=(B, 3, 3))
    tail = rng.normal(size=(B, 3, 3))
    q = rng.normal(scale=2.0, size=(B, N - 1, 3))
    T = rng.uniform(0.3, 2.5, size=(B, N))
    E = np.empty(B)
    grads = [np.empty((B, 3, 3)), np.empty((B, 3, 3)), np.empty((B, N - 1, 3)), np.empty((B, N))]
    kernels.energy_batch(head, tail, q, T, E, *grads)
    args = [torch.tensor(a, requires_grad=True) for a in (head, tail, q, T)]
    ref = minco_torch.energy(minco_torch.coefficients(*args), args[3])
    np.testing.assert_allclose(E, ref.detach().numpy(), rtol=1e-11)
    for r, g in zip(torch.autograd.grad(ref.sum(), args), grads):
        np.testing.assert_allclose(g, r.numpy(), rtol=1e-9, atol=1e-9 * np.abs(r.numpy()).max())
    bad = T.copy()
    bad[1, 2] = np.nan
    kernels.energy_batch(head, tail, q, bad, E, *grads)
    assert np.isnan(E[1]) and np.isfinite(np.delete(E, 1)).all() and np.isnan(grads[3][1]).all()
