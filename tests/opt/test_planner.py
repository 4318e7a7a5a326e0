"""plan_in_cubes / plan_in_cubes_batch: feasibility on known-feasible corridors, convergence
from poor starts, flags on infeasible and degenerate input, batch == single, torch path."""

import numpy as np
import pytest

from e2eplan.opt import (
    Limits,
    PlanInputError,
    SolverOptions,
    objective,
    plan_in_cubes,
    plan_in_cubes_batch,
)
from tests.opt.corridors import feasible_corridor

CUBE_TOL = 0.02
"""Constraint points: inside their cubes up to 2 smoothing widths (m)."""
DENSE_TOL = 0.05
"""Dense samples (32 per piece), with cube_margin = 0.1 m: inside the union of the two cubes
around them and within the limits (m, m/s, m/s²) up to 5 cm / 0.05. (Cubes constrain the
constraint points only; between two of them the curve can cut a notch of the union.)"""
MARGIN = SolverOptions(cube_margin=0.1, feasibility_tol=DENSE_TOL)


def _all_finite(r):
    return all(np.isfinite(np.asarray(a)).all() for a in (r.q, r.T, r.coeffs, r.energy,
                                                          r.max_violation, r.cost))


@pytest.mark.parametrize("seed", range(6))
def test_feasible_corridor_solution_inside_cubes_and_limits(seed):
    head, tail, centers, half, _, _ = feasible_corridor(seed, boxes=seed % 2 == 1)
    r = plan_in_cubes(head, tail, centers, half, options=MARGIN)
    assert r.converged and r.feasible and r.ok
    assert _all_finite(r)
    h3 = half if half.ndim == 2 else half[:, None]
    pts = objective.constraint_points(r.coeffs, r.T, 5)
    assert (np.abs(pts - centers) - h3).max() <= CUBE_TOL
    dense = objective.dense_violations(r.coeffs, r.T, head, centers, half, Limits(), 32)
    assert max(dense.values()) <= DENSE_TOL
    assert r.max_violation == pytest.approx(max(dense.values()), abs=1e-9)
    assert np.allclose(r.coeffs[0, 0], head[0]) and np.allclose(r.coeffs[0, 1], head[1])
    end = objective.poly.evaluate_local(r.coeffs, 3, r.T[-1])
    assert np.allclose(end, tail[0])
    assert r.energy < r.cost and (r.T > 0).all()


def test_paper_formulation_keeps_constraint_points_inside():
    head, tail, centers, half, _, _ = feasible_corridor(21)
    r = plan_in_cubes(head, tail, centers, half)  # cube_margin 0: points only, as the paper
    pts = objective.constraint_points(r.coeffs, r.T, 5)
    assert r.converged
    assert (np.abs(pts - centers) - half[:, None]).max() <= CUBE_TOL


def test_tail_none_uses_last_cube_centre():
    head, tail, centers, half, _, _ = feasible_corridor(4)
    r = plan_in_cubes(head, None, centers, half)
    assert np.allclose(objective.poly.evaluate_local(r.coeffs, 3, r.T[-1]), centers[-1])
    assert np.allclose(objective.poly.evaluate_local(r.coeffs, 3, r.T[-1], 1), 0.0,
                       atol=1e-8)


def test_converges_from_poor_starts_to_the_same_cost():
    head, tail, centers, half, _, _ = feasible_corridor(8)
    good = plan_in_cubes(head, tail, centers, half)
    rng = np.random.default_rng(0)
    for _ in range(3):
        q0 = good.q + rng.normal(scale=1.5, size=good.q.shape)
        T0 = rng.uniform(0.2, 8.0, size=4)
        r = plan_in_cubes(head, tail, centers, half, init=(q0, T0),
                          options=SolverOptions(max_iterations=1000))
        assert r.converged
        assert r.cost == pytest.approx(good.cost, rel=2e-2)
        assert r.max_violation <= 0.15


def test_infeasible_corridor_is_flagged():
    head, tail, centers, half, _, _ = feasible_corridor(2)
    far = centers.copy()
    far[10:] += np.array([0.0, 30.0, 0.0])  # a 30 m jump between two tiny cubes
    r = plan_in_cubes(head, tail, far, np.full(20, 0.05))
    assert not r.feasible and not r.ok
    assert r.max_violation > 1.0
    assert _all_finite(r)


@pytest.mark.parametrize("case", ["zero_length", "coincident", "huge_velocity", "tiny_cubes"])
def test_degenerate_input_never_nan(case):
    head, tail, centers, half, _, _ = feasible_corridor(5)
    if case == "zero_length":
        centers = np.zeros((20, 3))
        head = np.zeros((3, 3))
        tail = np.zeros((3, 3))
    elif case == "coincident":
        centers = np.repeat(centers[-1:], 20, axis=0)
    elif case == "huge_velocity":
        head[1] = [300.0, -200.0, 50.0]
        head[2] = [1e3, 0.0, -1e3]
    else:
        half = np.full(20, 1e-6)
    r = plan_in_cubes(head, tail, centers, half)
    assert _all_finite(r)
    assert r.max_violation >= 0.0
    if case == "zero_length":
        assert r.converged and r.feasible and r.energy == pytest.approx(0.0, abs=1e-9)
    if case == "huge_velocity":
        assert not r.feasible  # the start itself breaks the speed limit


def test_non_finite_input_is_flagged_not_nan():
    head, tail, centers, half, _, _ = feasible_corridor(6)
    centers = centers.copy()
    centers[3, 1] = np.nan
    r = plan_in_cubes(head, tail, centers, half)
    assert not r.converged and not r.feasible
    assert np.isfinite(r.q).all() and np.isfinite(r.T).all() and np.isfinite(r.coeffs).all()
    assert r.cost == np.inf and not np.isnan(r.max_violation)


def test_batch_equals_single_and_mixed_batch():
    probs = [feasible_corridor(s, boxes=True) for s in range(4)]
    head, tail, centers, half = (np.stack(a) for a in zip(*[p[:4] for p in probs]))
    bad_centers = centers.copy()
    bad_centers[2, 0, 0] = np.inf
    rb = plan_in_cubes_batch(head, tail, bad_centers, half)
    assert rb.q.shape == (4, 3, 3) and rb.coeffs.shape == (4, 4, 6, 3) and len(rb) == 4
    assert list(rb.converged) == [True, True, False, True]
    assert np.isfinite(rb.coeffs).all() and np.isfinite(rb.T).all()
    for b in (0, 3):
        r1 = plan_in_cubes(head[b], tail[b], centers[b], half[b])
        assert r1.cost == pytest.approx(rb.cost[b], rel=1e-12)
        assert np.allclose(r1.coeffs, rb.coeffs[b])
        assert rb.item(b).iterations == r1.iterations


def test_bad_shapes_and_options_raise_one_line_errors():
    head, tail, centers, half, _, _ = feasible_corridor(0)
    with pytest.raises(PlanInputError):
        plan_in_cubes(head, tail, centers[:19], half[:19])
    with pytest.raises(PlanInputError):
        plan_in_cubes(head, tail, centers, half[:5])
    with pytest.raises(PlanInputError):
        plan_in_cubes(head, tail, centers, half, options=SolverOptions(duration_floor=-1.0))
    with pytest.raises(PlanInputError):
        plan_in_cubes_batch(head[None], tail[None], centers[None], half[None], backend="x")


def test_torch_backend_polishes_numba_solution():
    probs = [feasible_corridor(s) for s in (1, 3)]
    head, tail, centers, half = (np.stack(a) for a in zip(*[p[:4] for p in probs]))
    rn = plan_in_cubes_batch(head, tail, centers, half)
    rt = plan_in_cubes_batch(head, tail, centers, half, backend="torch", device="cpu",
                             init=(rn.q, rn.T), options=SolverOptions(max_iterations=8))
    assert np.isfinite(rt.coeffs).all() and np.isfinite(rt.cost).all()
    assert (rt.cost <= rn.cost * (1 + 1e-9)).all()
    assert np.allclose(rt.cost, rn.cost, rtol=1e-2)
    assert rt.max_violation.max() <= rn.max_violation.max() + 0.05


@pytest.mark.parametrize("bad", [0.0, -0.1])
def test_zero_or_negative_half_sides_are_refused(bad):
    head, tail, centers, half, _, _ = feasible_corridor(0)
    half = half.copy()
    half[7] = bad
    with pytest.raises(PlanInputError, match="half sides must be > 0"):
        plan_in_cubes(head, tail, centers, half)
    with pytest.raises(PlanInputError, match="half sides must be > 0"):
        plan_in_cubes_batch(head[None], tail[None], centers[None], half[None])
    with pytest.raises(PlanInputError, match="cube_margin"):
        plan_in_cubes(head, tail, centers, np.full(20, 0.05),
                      options=SolverOptions(cube_margin=0.05))


def test_wrong_init_strings_and_single_shapes_raise_plan_input_errors():
    head, tail, centers, half, _, _ = feasible_corridor(0)
    with pytest.raises(PlanInputError, match=r"init must be \(q0 \(3, 3\), T0 \(4,\)\)"):
        plan_in_cubes(head, tail, centers, half, init=(np.zeros((2, 3)), np.ones(4)))
    with pytest.raises(PlanInputError, match="init must be a pair"):
        plan_in_cubes(head, tail, centers, half, init=np.zeros(3))
    with pytest.raises(PlanInputError, match=r"init must be \(q0 \(2, 3, 3\)"):
        plan_in_cubes_batch(head[None].repeat(2, 0), tail[None].repeat(2, 0),
                            centers[None].repeat(2, 0), half[None].repeat(2, 0),
                            init=(np.zeros((3, 3)), np.ones(4)))
    with pytest.raises(PlanInputError, match="centers must be an array of numbers"):
        plan_in_cubes(head, tail, [["a", "b", "c"]] * 20, half)
    with pytest.raises(PlanInputError, match="head must be an array of numbers"):
        plan_in_cubes("start", tail, centers, half)
    with pytest.raises(PlanInputError, match=r"head must be \(3, 3\) rows p, v, a, got \(2, 3\)"):
        plan_in_cubes(head[:2], tail, centers, half)
    with pytest.raises(PlanInputError, match=r"half must be \(20,\) or \(20, 3\), got \(19,\)"):
        plan_in_cubes(head, tail, centers, half[:19])
    with pytest.raises(PlanInputError, match=r"centers must be \(N\*lam, 3\), got \(20, 2\)"):
        plan_in_cubes(head, tail, centers[:, :2], half)
    with pytest.raises(PlanInputError, match="multiple of lam"):
        plan_in_cubes(head, tail, centers, half, options=SolverOptions(limit_samples=12))


@pytest.mark.parametrize("seed", [3, 11])
def test_time_optimal_solution_stays_within_one_percent_of_the_limits(seed):
    """At ρ = 1000 the speed sits on its limit; sampled only K times per piece it peaks above
    it in between. The penalty's limit_margin keeps the dense excess under 1 %; without it
    the same problems exceed the true limit."""
    head, tail, centers, half, _, _ = feasible_corridor(seed)
    excess = {}
    for margin in (0.0, SolverOptions().limit_margin):
        r = plan_in_cubes(head, tail, centers, half, rho=1000.0,
                          options=SolverOptions(limit_margin=margin))
        vel = objective.poly.sample_pieces(r.coeffs, r.T, np.linspace(0, 1, 65), 1)
        excess[margin] = np.linalg.norm(vel, axis=-1).max() / Limits().v_max - 1.0
    assert excess[0.0] > 0.0
    assert excess[SolverOptions().limit_margin] <= 0.01
