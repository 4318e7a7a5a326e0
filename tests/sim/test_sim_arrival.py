"""Arrival (issue 19 §5): the last few metres on an open map with the tiny learned planner of the
model tests: the goal closer than the horizon goes to the model itself, which plans its arrival
corridor to rest at it; the loop ends 'reached' within goal_tolerance, with no circling or stall."""

from __future__ import annotations

import numpy as np
import pytest

from e2eplan.sim.loop import endpoints, fly, fly_settings
from e2eplan.traj import poly
from tests.sim.sim_cases import model_cases, open_world, params

pytest.importorskip("pybullet")
pytest.importorskip("open3d")
pytest.importorskip("torch")


def _fly(gate: bool, latency: str):
    from e2eplan.model.planner import ARRIVAL, LearnedPlanner
    from e2eplan.sim.planners.learned import LearnedSimPlanner

    p = params("sim.time_limit=12")
    s = fly_settings(p)
    world = open_world()  # 9 × 3 × 4 m: the goal 6 m from the start, inside the 8 m horizon
    seed = next(k for k in range(40) if abs(np.diff([e[0] for e in endpoints(world, k, s)]))[0] > 5.5)
    g = None
    if gate:
        from e2eplan.model.planner import make_gate

        g = make_gate(p.common)  # as LearnedPlanner.from_files / load_learned build it
    lp = LearnedPlanner(model_cases().make_net(), top_k=3, pieces=p.common.pieces, lam=p.common.lam,
                        horizon=p.common.horizon, gate=g)
    pl = LearnedSimPlanner(lp, "learned", p.common.horizon)
    return fly(world, pl, seed, s, latency=latency, latency_ms=60.0), pl, s, ARRIVAL


def _check_arrival(r, pl, s, ARRIVAL):
    assert r.end_reason == "reached" and not r.collided
    assert np.linalg.norm(r.position[-1] - r.goal) <= s.sim.goal_tolerance + 0.05
    straight = float(np.linalg.norm(r.goal - r.start))
    assert 5.5 < straight < s.planner.horizon
    flown = float(np.linalg.norm(np.diff(r.position, axis=0), axis=1).sum())
    assert flown < 1.15 * straight  # no circling
    assert r.flight_time < 8.0 and r.plan_ok.all() and set(r.plan_action[:-1]) == {"new"}
    # every call was given the goal itself (not a point at the horizon) and planned the arrival
    # corridor: each plan ends at rest at the goal
    assert set(pl.calls.primitive) == {ARRIVAL}
    for c, T in zip(r.plan_coeffs, r.plan_durations):
        end = poly.evaluate(c, T, np.array(T.sum()), 0).reshape(3)
        vel = poly.evaluate(c, T, np.array(T.sum()), 1).reshape(3)
        assert np.allclose(end, r.goal, atol=1e-3) and np.allclose(vel, 0.0, atol=1e-6)


@pytest.mark.parametrize("latency", ["none", "fixed"])
def test_the_learned_planner_flies_the_last_metres_to_rest_at_the_goal(latency):
    _check_arrival(*_fly(gate=False, latency=latency))


def test_the_learned_planner_with_its_depth_gate_flies_the_last_metres():
    _check_arrival(*_fly(gate=True, latency="fixed"))
