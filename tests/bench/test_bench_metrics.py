"""Pieces of the benchmark on hand-made inputs: the cube safety test in a rotated planning frame,
which part a contact is blamed on, replans leaving their cubes, the speed sweep's episode choice,
the Wilson interval and the rollouts file round trip."""

from __future__ import annotations

import math

import numpy as np
import pytest

from e2eplan.bench.ablation import cubes_safe, split_test_rows
from e2eplan.bench.closed_loop import attribute
from e2eplan.bench.io import Episode, read_rollouts, write_rollouts
from e2eplan.bench.metrics import constraint_points, leaving_cubes, speed_sweep
from e2eplan.bench.report import wilson
from e2eplan.frames import world_to_planning, yaw_rotation
from e2eplan.traj import minco
from tests.bench.bench_cases import COLUMN, FAR, NEAR
from tests.bench.bench_cases import make_rollout as _rollout


def test_test_rows_even_subset():
    split = np.array([0, 2, 2, 1, 2, 2, 2, 0, 2])
    np.testing.assert_array_equal(split_test_rows(split, 0), [1, 2, 4, 5, 6, 8])
    np.testing.assert_array_equal(split_test_rows(split, 3), [1, 4, 8])  # positions 0, 2.5 → 2 (half to even), 5


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_cubes_safe_in_a_rotated_frame(yaw):
    """A cube on the planning x axis of the column, its face d − h from the axis (the cube turns with
    the frame, so this is exact for any yaw): unsafe 5 cm inside the inflated column, safe 5 cm out."""
    r, h = 0.25, 0.4
    origin = np.array([6.0, 7.0, 0.0])
    R = yaw_rotation(yaw)
    for dist, want in ((0.5 + r + h - 0.05, False), (0.5 + r + h + 0.05, True)):
        centre_world = np.array([10.0, 10.0, 2.0]) - dist * R[:, 0]
        c_plan = world_to_planning(centre_world[None], origin, yaw)
        got = cubes_safe(COLUMN, origin, yaw, c_plan, np.array([h]), r)
        assert got is want, (yaw, dist)
    # the ground counts: a cube reaching below z = r is unsafe
    c_plan = world_to_planning(np.array([[2.0, 2.0, h + 0.1]]), origin, yaw)
    assert not cubes_safe(COLUMN, origin, yaw, c_plan, np.array([h]), r)
    assert not cubes_safe(COLUMN, origin, yaw, np.full((1, 3), np.nan), np.array([h]), r)


def _calls(centre_plan, half, P=2):
    return {"cube_center": np.tile(np.asarray(centre_plan, float), (P, 20, 1)), "cube_half": np.full((P, 20), half),
            "frame_position": np.zeros((P, 3)), "frame_yaw": np.zeros(P), "primitive": np.zeros(P, np.int64)}




@pytest.mark.parametrize("case, want", [
    ("tracking", "tracking"), ("inside_cube", "unsafe_cubes"), ("outside_cube", "left_cubes"),
    ("classical", "unsafe_plan"), ("kept", "kept"), ("slow", "late"), ("braking", "brake"), ("gate", "gate"),
])
def test_contact_attribution(case, want):
    pos = [FAR, FAR, [9.45, 10.0, 2.0]]
    ref = [FAR, FAR, FAR if case == "tracking" else NEAR]
    action = ["new", "keep" if case == "kept" else "brake" if case in ("braking", "gate") else "new"]
    latency = [5.0, 300.0 if case == "slow" else 5.0]
    r = _rollout(pos, ref, [0.0, 0.1], action, latency, collided=True, min_clearance=-0.05)
    r.plan_reason[1] = "gate" if case == "gate" else r.plan_reason[1]
    calls = {} if case == "classical" else _calls(NEAR if case != "outside_cube" else FAR, 0.3)
    event, t, cause = attribute(COLUMN, r, calls, margin=0.25, near_miss=0.25, replan_period_ms=200.0, leave_tol=0.02)
    assert (event, t, cause) == ("contact", pytest.approx(0.2), want)


def test_near_miss_at_the_closest_sample_and_no_event():
    pos = [FAR, [9.3, 10.0, 2.0], FAR]  # 0.2 m from the surface at t = 0.1
    r = _rollout(pos, [FAR, FAR, FAR], [0.0], ["new"], [5.0], min_clearance=0.2)
    assert attribute(COLUMN, r, {}, margin=0.25, near_miss=0.25, replan_period_ms=200.0, leave_tol=0.02) == \
        ("near_miss", pytest.approx(0.1), "tracking")
    r = _rollout([FAR] * 3, [FAR] * 3, [0.0], ["new"], [5.0], min_clearance=4.0)
    event, t, cause = attribute(COLUMN, r, {}, margin=0.25, near_miss=0.25, replan_period_ms=200.0, leave_tol=0.02)
    assert event == "" and cause == "" and math.isnan(t)


def test_leaving_cubes_in_the_call_frame():
    """A world-frame trajectory of a call at (origin, yaw) against cubes centred on its own
    constraint points (planning frame): inside; one cube moved 3 cm off along planning y: leaves."""
    yaw, origin = 0.9, np.array([3.0, -2.0, 1.5])
    head = np.array([[0.0, 0, 0], [1.0, 0.5, 0], [0, 0, 0]])
    tail = np.array([[8.0, 1.0, 0.5], [0, 0, 0], [0, 0, 0]])
    q = np.array([[2.0, 0.5, 0.1], [4.0, 1.0, 0.3], [6.0, 1.0, 0.4]])
    T = np.array([1.0, 1.2, 1.1, 1.3])
    c_plan = minco.coefficients(head, tail, q, T)
    pts_plan = constraint_points(c_plan, T, 5)
    R = yaw_rotation(yaw)
    c_world = np.einsum("ij,nkj->nki", R, c_plan)
    c_world[:, 0] += origin
    np.testing.assert_allclose(world_to_planning(constraint_points(c_world, T, 5), origin, yaw), pts_plan, atol=1e-12)
    r = _rollout([FAR], [FAR], [0.0, 0.2], ["new", "new"], [5.0, 5.0], coeffs=np.stack([c_world, c_world]), T=np.stack([T, T]))
    half = np.full((2, 20), 0.05)
    centres = np.stack([pts_plan, pts_plan])
    centres[1, 7, 1] += 0.05 + 0.03
    calls = {"cube_center": centres, "cube_half": half, "frame_position": np.stack([origin, origin]),
             "frame_yaw": np.array([yaw, yaw]), "primitive": np.zeros(2, np.int64)}
    np.testing.assert_array_equal(leaving_cubes(Episode(r, 4.0, False, calls), 0.02), [False, True])
    np.testing.assert_array_equal(leaving_cubes(Episode(r, 4.0, False, calls), 0.04), [False, False])


def test_speed_sweep_uses_the_main_episodes_of_the_sweep_seeds():
    """Each point: success on its own episodes (the main limit: the main episodes of the sweep's
    seeds) with its Wilson interval, the largest and the open-stretch speeds, and its ρ."""
    def ep(seed, v, sweep, reached, top=3.0, open_v=2.0, rho=10.0):
        r = _rollout([FAR], [FAR], [0.0], ["new"], [1.0])
        r.seed, r.reached, r.planner = seed, reached, "classical"
        return Episode(r, v, sweep, max_speed=top, open_speed=open_v, rho=rho)

    eps = [ep(0, 4.0, False, True), ep(1, 4.0, False, False), ep(2, 4.0, False, False, top=99.0),
           ep(0, 2.0, True, True, 1.5, 1.0, 0.2), ep(1, 2.0, True, True, 1.9, 1.4, 0.2),
           ep(0, 8.0, True, False, 7.0, 5.0, 640.0), ep(1, 8.0, True, True, 8.1, float("nan"), 640.0)]
    sw = speed_sweep(eps)["classical"]
    assert set(sw) == {"2", "4", "8"}
    assert {v: (c["success_rate"], c["episodes"]) for v, c in sw.items()} == {"2": (1.0, 2), "4": (0.5, 2), "8": (0.5, 2)}
    assert sw["4"]["ci95"] == pytest.approx(list(wilson(1, 2)))
    assert sw["2"]["ci95"] == pytest.approx(list(wilson(2, 2)))
    assert sw["4"]["max_speed"] == 3.0  # seed 2 (99 m/s) is not one of the sweep's seeds
    assert sw["8"]["max_speed"] == 8.1 and sw["8"]["open_speed"] == 5.0  # NaN open speeds are left out
    assert sw["2"]["open_speed"] == pytest.approx(1.2) and sw["2"]["open_speed_ratio"] == pytest.approx(0.6)
    assert (sw["2"]["rho"], sw["4"]["rho"], sw["8"]["rho"]) == (0.2, 10.0, 640.0)


def test_wilson_interval():
    lo, hi = wilson(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    assert wilson(0, 0) == (0.0, 1.0)


def test_rollouts_round_trip(tmp_path):
    r = _rollout([FAR, NEAR], [FAR, NEAR], [0.0, 0.1], ["new", "keep"], [3.0, 4.0], collided=True, min_clearance=0.1)
    eps = [Episode(r, 6.0, True, _calls(NEAR, 0.3), "contact", 0.1, "unsafe_cubes", 1.5), Episode(r, 4.0, False)]
    path = write_rollouts(tmp_path / "rollouts.h5", eps, body_radius=0.15, config={"bench": {}}, inputs={})
    back = read_rollouts(path)
    assert [(e.speed_limit, e.sweep, e.event, e.cause) for e in back] == [(6.0, True, "contact", "unsafe_cubes"), (4.0, False, "", "")]
    np.testing.assert_array_equal(back[0].rollout.position, r.position)
    assert back[0].rollout.plan_action == ["new", "keep"]
    np.testing.assert_array_equal(back[0].calls["cube_center"], eps[0].calls["cube_center"])
    assert back[1].calls == {}
