"""Each penalty term (e2eplan.opt.penalties): gradient against central differences, the numba
scalar twin equal to the vectorised body, torch autograd equal to the returned gradient; the
roles of the penalty samples; the between-points term in the whole objective."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from e2eplan.opt import Limits, SolverOptions, objective, penalties, plan_in_cubes
from e2eplan.ops import NUMPY_OPS, torch_ops
from e2eplan.traj.flatness import GRAVITY
from tests.opt.corridors import feasible_corridor

MU = 0.05
LIM = Limits()
COS_TILT = math.cos(math.radians(LIM.tilt_max_deg))

TERMS = {
    # name: (vectorised f(x (..., 3)) -> (value, grad), scalar twin on one (3,), scale of x)
    "cube": (lambda x, o: penalties.cube_penalty(x, o.const([0.1, -0.2, 0.3], x),
                                                 o.const([0.4, 0.5, 0.3], x), MU, o),
             lambda x: _cube_twin(x), 1.0),
    "speed": (lambda x, o: penalties.norm_limit_penalty(x, LIM.v_max, MU, o),
              lambda x: penalties.norm_limit_s(*x, LIM.v_max, MU), 4.0),
    "acc": (lambda x, o: penalties.norm_limit_penalty(x, LIM.a_max, MU, o),
            lambda x: penalties.norm_limit_s(*x, LIM.a_max, MU), 8.0),
    "thrust": (lambda x, o: penalties.thrust_penalty(x, GRAVITY, LIM.thrust_min, LIM.thrust_max,
                                                     MU, o),
               lambda x: penalties.thrust_s(*x, GRAVITY, LIM.thrust_min, LIM.thrust_max, MU),
               10.0),
    "tilt": (lambda x, o: penalties.tilt_penalty(x, GRAVITY, COS_TILT, MU, o),
             lambda x: penalties.tilt_s(*x, GRAVITY, COS_TILT, MU), 12.0),
}


def _cube_twin(x):
    c, h = (0.1, -0.2, 0.3), (0.4, 0.5, 0.3)
    parts = [penalties.cube_axis_s(x[d], c[d], h[d], MU) for d in range(3)]
    return (sum(p[0] for p in parts), *(p[1] for p in parts))


def _points(name, seed, n=64):
    """Samples around the term's active boundary (inside, in the smoothing band, beyond)."""
    rng = np.random.default_rng(seed)
    return rng.normal(scale=TERMS[name][2], size=(n, 3))


@pytest.mark.parametrize("name", sorted(TERMS))
def test_gradient_matches_central_differences(name):
    f = TERMS[name][0]
    x = _points(name, 0)
    val, grad = f(x, NUMPY_OPS)
    assert (val > 0).any() and (val == 0).any()  # both sides of the constraint are sampled
    eps = 1e-6
    for d in range(3):
        e = np.zeros(3)
        e[d] = eps
        fd = (f(x + e, NUMPY_OPS)[0] - f(x - e, NUMPY_OPS)[0]) / (2 * eps)
        np.testing.assert_allclose(grad[:, d], fd, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("name", sorted(TERMS))
def test_scalar_twin_equals_vectorised_body(name):
    f, twin, _ = TERMS[name]
    x = _points(name, 1)
    val, grad = f(x, NUMPY_OPS)
    tw = np.array([twin(tuple(float(v) for v in p)) for p in x])
    np.testing.assert_allclose(tw[:, 0], val, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(tw[:, 1:], grad, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("name", sorted(TERMS))
def test_torch_autograd_equals_returned_gradient(name):
    f = TERMS[name][0]
    x = torch.tensor(_points(name, 2), requires_grad=True)
    val, grad = f(x, torch_ops())
    (auto,) = torch.autograd.grad(val.sum(), x)
    torch.testing.assert_close(auto, grad, rtol=1e-12, atol=1e-12)
    ref_val, _ = f(x.detach().numpy(), NUMPY_OPS)
    np.testing.assert_allclose(val.detach().numpy(), ref_val, rtol=1e-13, atol=1e-15)


@given(x=st.floats(-1.0, 1.0), mu=st.floats(1e-3, 0.5))
@settings(max_examples=50, deadline=None)
def test_smoothed_l1_is_c1_one_sided_and_linear_beyond_mu(x, mu):
    v, d = penalties.smoothed_l1_s(x, mu)
    assert v >= 0.0 and 0.0 <= d <= 1.0
    if x <= 0:
        assert v == 0.0 and d == 0.0
    if x >= mu:
        assert v == pytest.approx(x - mu / 2) and d == 1.0
    e = 1e-7
    fd = (penalties.smoothed_l1_s(x + e, mu)[0] - penalties.smoothed_l1_s(x - e, mu)[0]) / (2 * e)
    assert d == pytest.approx(fd, abs=1e-5)


@pytest.mark.parametrize("samples,lam", [(10, 5), (20, 5), (4, 4), (6, 3)])
def test_sample_roles_cover_every_sample_once_or_at_the_midpoint_twice(samples, lam):
    point, this, prev, prev_start, k, kp = penalties.sample_grid(3, samples, lam)
    per = samples // lam
    assert point.sum() == 3 * lam  # every constraint point exactly once
    np.testing.assert_array_equal(np.nonzero(point[0])[0] + 1, per * np.arange(1, lam + 1))
    np.testing.assert_array_equal(k[point == 1], np.arange(3 * lam))
    between = point == 0
    owners = this + prev + prev_start
    assert (owners[between] >= 1).all() and (owners[between] <= 2).all()
    r = (np.arange(1, samples + 1) - 1) % per + 1  # position within the sub-interval
    both = owners == 2
    np.testing.assert_array_equal(both[0], (2 * r == per) & (r != per))  # only the midpoint
    # the nearer point's cube: this side after the midpoint, prev side before it
    assert ((this == 1) == (between & (2 * r >= per))).all()
    assert (prev_start[1:] == 0).all() and (prev_start[0, per:] == 0).all()


def test_between_term_is_zero_inside_and_equal_in_every_path():
    head, tail, centers, half, ref, T = feasible_corridor(4)
    from e2eplan.traj import timemap

    opts = SolverOptions()
    tau = timemap.T_to_tau(T - opts.duration_floor)
    big = np.full_like(half, 5.0)
    q = np.stack([ref[i + 1, 0] for i in range(3)])
    assert objective.cost_terms(q, tau, head, tail, centers, big, LIM, 10.0, opts, 4)["between"] == 0
    small = objective.cost_terms(q, tau, head, tail, centers, half * 0.3, LIM, 10.0, opts, 4)
    assert small["between"] > 0 and small["cube"] > 0


def _excess(r, p, samples=64):
    return objective.dense_violations(r.coeffs, r.T, p[0], p[2], p[3], LIM, samples)["cube"]


def _overlapping(p):
    c, h = p[2], p[3]
    return ((np.abs(c[1:] - c[:-1]) - h[1:, None] - h[:-1, None]).max() <= 0.0)


def test_whole_trajectory_stays_in_overlapping_corridors_and_did_not_before():
    """64 samples per piece: with the between-points term every sample is within 1 cm of the
    cubes around it; the old objective (constraint points only) left some by more."""
    rng = np.random.default_rng(7)
    probs = [p for p in (feasible_corridor(rng)[:4] for _ in range(16)) if _overlapping(p)][:6]
    assert len(probs) >= 4
    new = [_excess(plan_in_cubes(*p), p) for p in probs]
    old = [_excess(plan_in_cubes(*p, options=SolverOptions(weight_between=0.0)), p)
           for p in probs]
    assert max(new) <= 0.01
    assert max(old) > 0.03
