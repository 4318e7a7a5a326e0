"""Which cause the bench gives a failure, on hand-made rollouts: a contact while braking (the gate's
or another failure's brake), the plan in effect under latency in the loop, and every cause of a
timeout or stall; and the ablation's validity rule for cubes (a broken network's cubes are never safe)."""

from __future__ import annotations

import numpy as np
import pytest

from e2eplan.bench.ablation import cubes_safe, cubes_valid
from e2eplan.bench.attribution import (
    END_CAUSES,
    attribute,
    attribute_end,
    takeover_times,
)
from tests.bench.bench_cases import COLUMN, FAR, NEAR, make_rollout

KW = dict(margin=0.25, near_miss=0.25, replan_period_ms=200.0, leave_tol=0.02)


def _calls(centre_plan, half, P):
    return {"cube_center": np.tile(np.asarray(centre_plan, float), (P, 20, 1)), "cube_half": np.full((P, 20), half),
            "frame_position": np.zeros((P, 3)), "frame_yaw": np.zeros(P), "primitive": np.zeros(P, np.int64)}


def _contact(actions, reasons, plan_time, latency_ms=(5.0, 5.0, 5.0)):
    """A contact at t = 0.2 s with the reference inside the cubes near the column."""
    r = make_rollout([FAR, FAR, [9.45, 10.0, 2.0]], [FAR, FAR, NEAR], plan_time, actions, list(latency_ms)[:len(actions)],
                     collided=True, min_clearance=-0.05)
    r.plan_reason = list(reasons)
    r.plan_ok = np.array([a == "new" for a in actions])
    return r


def test_a_brake_begun_by_the_gate_is_the_gates_even_when_later_replans_fail_otherwise():
    r = _contact(["brake", "brake"], ["gate", "not_converged"], [0.0, 0.1])
    assert attribute(COLUMN, r, _calls(NEAR, 0.3, 2), **KW)[2] == "gate"
    r = _contact(["brake", "brake"], ["not_converged", "gate"], [0.0, 0.1])
    assert attribute(COLUMN, r, _calls(NEAR, 0.3, 2), **KW)[2] == "brake"
    # a new brake run after a successful plan starts over
    r = _contact(["brake", "new", "brake"], ["gate", "", "not_converged"], [0.0, 0.05, 0.1])
    assert attribute(COLUMN, r, _calls(NEAR, 0.3, 3), **KW)[2] == "brake"


def test_the_plan_in_effect_is_the_last_that_took_over_after_its_latency():
    """Ticks at 0 (gate brake) and 0.1 s (a new plan); contact at 0.2 s. Without latency the new plan
    flies (its cubes are unsafe); with 150 ms fixed latency it takes over at 0.25 s, after the
    contact, so the gate's brake was flying; measured latency uses each call's own time."""
    r = _contact(["brake", "new"], ["gate", ""], [0.0, 0.1], latency_ms=(5.0, 150.0))
    calls = _calls(NEAR, 0.3, 2)
    assert attribute(COLUMN, r, calls, **KW)[2] == "unsafe_cubes"
    assert attribute(COLUMN, r, calls, **KW, latency="fixed", fixed_ms=150.0)[2] == "gate"
    assert attribute(COLUMN, r, calls, **KW, latency="fixed", fixed_ms=50.0)[2] == "unsafe_cubes"
    assert attribute(COLUMN, r, calls, **KW, latency="measured")[2] == "gate"
    np.testing.assert_allclose(takeover_times(r, "measured", 0.0), [0.005, 0.25])
    np.testing.assert_allclose(takeover_times(r, "fixed", 40.0), [0.04, 0.14])
    np.testing.assert_allclose(takeover_times(r, "none", 40.0), [0.0, 0.1])
    # before any plan took over: late
    assert attribute(COLUMN, r, calls, **KW, latency="fixed", fixed_ms=250.0)[2] == "late"


def test_a_slow_plan_is_late_only_where_the_simulation_hides_its_latency():
    r = _contact(["new", "new"], ["", ""], [0.0, 0.1], latency_ms=(5.0, 300.0))
    calls = _calls(NEAR, 0.3, 2)
    assert attribute(COLUMN, r, calls, **KW)[2] == "late"
    # with 300 ms measured in the loop, the slow plan has not taken over at 0.2 s: the first flies
    assert attribute(COLUMN, r, calls, **KW, latency="measured")[2] == "unsafe_cubes"


def _ending(path, *, end="timeout", actions=None, reasons=None, goal=(20.0, 0.0, 2.0), dt=0.1):
    """A rollout ending unreached along ``path`` (K, 3) logged every dt, a replan every 0.2 s."""
    path = np.asarray(path, float)
    K = path.shape[0]
    t = np.arange(K) * dt
    ticks = np.arange(0.0, t[-1] + 1e-9, 0.2)
    P = ticks.size
    actions = ["new"] * P if actions is None else [actions[i % len(actions)] for i in range(P)]
    r = make_rollout(path, path, ticks, actions, [5.0] * P)
    r.time = t
    r.velocity = np.gradient(path, dt, axis=0)
    if reasons is not None:
        r.plan_reason = [reasons if a != "new" else "" for a in actions]
    r.goal, r.start = np.asarray(goal, float), path[0].copy()
    r.reached, r.collided, r.end_reason = False, False, end
    return r


def _line(a, b, n):
    return np.linspace(a, b, n)


@pytest.mark.parametrize("case", END_CAUSES)
def test_every_timeout_cause(case):
    """Hand-made endings, one per cause (window 6 s, 'near' = 8 m; the goal at x = 20 m)."""
    n = 200  # 20 s
    if case == "stuck_gate":
        r = _ending(_line([0, 0, 2], [5, 0, 2], n), actions=["brake"], reasons="gate")
    elif case == "stuck_braking":
        r = _ending(_line([0, 0, 2], [5, 0, 2], n), actions=["new", "brake", "brake"], reasons="not_converged")
    elif case == "circling":  # reaches 4 m from the goal, then circles there (radius 2 m) for 15 s
        s = np.linspace(0.0, 6 * np.pi, 150)
        loop = np.stack([16.0 + 2.0 * np.cos(s) - 2.0, 2.0 * np.sin(s), np.full_like(s, 2.0)], 1)
        r = _ending(np.concatenate([_line([0, 0, 2], [14, 0, 2], 50), loop]))
    elif case == "stopped":
        r = _ending(np.concatenate([_line([0, 0, 2], [5, 0, 2], 50), np.tile([5.0, 0, 2], (150, 1))]))
    elif case == "slow":
        r = _ending(_line([0, 0, 2], [11, 0, 2], n))  # 0.55 m/s, still 9 m out
    else:  # lost: moving, but sideways
        r = _ending(np.concatenate([_line([0, 0, 2], [4, 0, 2], 50), _line([4, 0, 2], [4, 15, 2], 150)]))
    assert attribute_end(r, window=6.0, near=8.0) == case


def test_stalled_is_stuck_and_other_endings_have_no_end_cause():
    r = _ending(_line([0, 0, 2], [12, 0, 2], 200), end="stalled")  # moving, but the loop declared a stall
    assert attribute_end(r, window=6.0, near=8.0) == "stuck_braking"
    for end in ("reached", "collision"):
        r = _ending(_line([0, 0, 2], [12, 0, 2], 200), end=end)
        assert attribute_end(r, window=6.0, near=8.0) == ""


def test_only_valid_cubes_count_as_safe():
    """Far from every obstacle, cubes of half side 0 (what a broken network's planner returns), below
    the floor, NaN or none are unsafe; at the floor (to float32 rounding) they are safe."""
    centres = np.tile([[0.0, 0.0, 0.0]], (20, 1)) + np.linspace(0, 2, 20)[:, None] * [1.0, 0.0, 0.0]
    origin, yaw, h_min = np.array([3.0, 3.0, 3.0]), 0.3, 0.5
    assert cubes_safe(COLUMN, origin, yaw, centres, np.full(20, 0.6), 0.25, h_min)
    assert cubes_safe(COLUMN, origin, yaw, centres, np.full(20, np.float32(0.5)), 0.25, h_min)
    for half in (np.zeros(20), np.full(20, 0.49), np.r_[np.full(19, 0.6), np.nan]):
        assert not cubes_valid(centres, half, h_min)
        assert not cubes_safe(COLUMN, origin, yaw, centres, half, 0.25, h_min)
    assert not cubes_valid(np.zeros((0, 3)), np.zeros(0), h_min)


def test_the_loops_takeover_record_wins_and_a_pending_result_never_flew():
    r = _contact(["brake", "new", "pending"], ["gate", "", ""], [0.0, 0.1, 0.15])
    r.plan_takeover = np.array([0.05, 0.21, np.nan])  # the new plan took over after the contact at 0.2 s
    calls = _calls(NEAR, 0.3, 3)
    assert attribute(COLUMN, r, calls, **KW)[2] == "gate"
    np.testing.assert_array_equal(np.isnan(takeover_times(r, "none", 0.0)), [False, False, True])
    r.plan_takeover = np.array([0.05, 0.19, np.nan])
    assert attribute(COLUMN, r, calls, **KW)[2] == "unsafe_cubes"
