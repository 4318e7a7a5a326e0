"""The receding-horizon loop: the classical planner crosses an easy world, a failing planner
keeps its verified plan, brakes along its path inside the verified part and turns to face the goal,
the episode ends cleanly, NaN depth never reaches a planner, reruns are identical."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from e2eplan.expert.stage import settings_of
from e2eplan.sim.brake import polyline_distance
from e2eplan.sim.controller import wrap_angle
from e2eplan.sim.loop import (
    END_REASONS,
    endpoints,
    fly,
    fly_settings,
    stopping_trajectory,
)
from e2eplan.sim.planners.base import LoopPlannerBase, ReplanOutcome, Trajectory
from e2eplan.sim.planners.classical import ClassicalPlanner
from e2eplan.traj import minco
from tests.sim.sim_cases import easy_world, params

pytest.importorskip("pybullet")
pytest.importorskip("open3d")


def _classical(p):
    return ClassicalPlanner(settings_of(p), p.record_experts, p.sim.classical, p.common.camera)


@pytest.fixture(scope="module")
def classical_twice():
    p = params("sim.time_limit=30")
    s = fly_settings(p)
    return [fly(easy_world(), _classical(p), 2, s, world_name="easy") for _ in range(2)], s


def test_classical_crosses_an_easy_world_without_contact(classical_twice):
    (r, _), s = classical_twice
    assert r.end_reason == "reached" and r.reached and not r.collided
    assert np.linalg.norm(r.position[-1] - r.goal) <= s.sim.goal_tolerance + 0.05
    assert r.min_clearance >= s.sim.quadrotor.body_radius
    assert r.plan_ok.mean() > 0.8 and np.all(np.isfinite(r.plan_objective[r.plan_ok]))
    assert r.mean_speed > 1.0
    # the episode's endpoints are the expert's rule, a pure function of the seed
    start, goal = endpoints(easy_world(), 2, s)
    assert np.allclose(r.start, start) and np.allclose(r.goal, goal)
    # tracking the replanned references
    err = np.linalg.norm(r.position - r.reference, axis=1)
    assert np.sqrt(np.mean(err ** 2)) < 0.05


def test_same_seed_same_rollout(classical_twice):
    (a, b), _ = classical_twice
    for name in ("time", "position", "velocity", "quaternion", "reference", "plan_time", "plan_objective",
                 "plan_ok", "plan_coeffs", "plan_durations", "plan_latency_used_ms", "plan_state_time", "plan_takeover",
                 "plan_brake_deviation", "plan_safe_until"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert a.plan_reason == b.plan_reason and a.plan_action == b.plan_action and a.plan_brake == b.plan_brake
    assert (a.flight_time, a.min_clearance, a.end_reason) == (b.flight_time, b.min_clearance, b.end_reason)


class Failing(LoopPlannerBase):
    """Flies a trajectory bending to the side of the goal from the first call, then fails every
    call; the first trajectory is verified to its end until ``unsafe_after`` s, then only up to
    ``verified_until`` s. Records the depth images and states it is given."""

    name = "failing"
    parts = ("work",)

    def __init__(self, first_ok: bool, unsafe_after: float = 2.5, verified_until: float = 2.9) -> None:
        self.first_ok, self.unsafe_after, self.verified_until = first_ok, unsafe_after, verified_until
        self.depths, self.states, self.first = [], [], None

    def reset(self, world_size):
        self.calls = 0

    def observe(self, depth, state):
        self.depths.append(depth)

    def plan(self, depth, state, goal):
        self.depths.append(depth)
        self.states.append(state)
        self.calls += 1
        if self.first_ok and self.calls == 1:
            d = goal - state.position
            side = np.array([-d[1], d[0], 0.0]) / np.linalg.norm(d[:2])
            tail = np.zeros((3, 3))
            tail[0] = state.position + 0.3 * d + 6.0 * side
            q = (state.position + 0.05 * d + 3.0 * side)[None]
            T = np.array([2.0, 2.0])
            c = minco.coefficients(state.head, tail, q, T)
            self.first = Trajectory(c, T, state.time)
            return ReplanOutcome(self.first, True, objective=1.0, latency_ms={"work": 0.1, "total": 0.1})
        return ReplanOutcome(None, False, "no_path", latency_ms={"work": 0.1, "total": 0.2})

    def safe_until(self, trajectory, t_from):
        if trajectory is self.first and t_from >= self.unsafe_after:
            return max(t_from, min(trajectory.t_end, self.verified_until))
        return super().safe_until(trajectory, t_from)


def test_failing_planner_brakes_along_its_path_inside_the_verified_part_then_faces_the_goal():
    p = params("sim.stall_time=4.5", "sim.camera.dropout=0.3", "sim.look_around_deg=0")  # looking around: its own test
    s = fly_settings(p)
    pl = Failing(first_ok=True)
    r = fly(easy_world(), pl, 0, s)
    assert r.end_reason == "stalled" and not r.collided and not r.reached
    j = r.plan_action.index("brake")
    assert r.plan_action[0] == "new" and set(r.plan_action[1:j]) == {"keep"} and set(r.plan_action[j:]) == {"brake"}
    first_brake = r.plan_time[j]
    assert 2.5 <= first_brake <= 2.5 + 1.0 / s.sim.replan_rate + 1e-9
    assert r.plan_brake[j] == "path" and set(r.plan_brake[j + 1:]) == {"continue"} and set(r.plan_brake[:j]) == {""}
    assert r.plan_safe_until[j] == pytest.approx(2.9) and r.plan_brake_deviation[j] <= s.sim.brake_path_tol
    assert np.isnan(r.plan_brake_deviation[:j]).all() and np.isnan(r.plan_safe_until[0])
    assert r.plan_reason[0] == "" and set(r.plan_reason[1:]) == {"no_path"}
    # the flown reference stays on the first plan's path, and comes to rest no later than its point at 2.9 s
    tr = pl.first
    times = np.linspace(first_brake, tr.t_end, 3000)
    path = np.array([tr.at(x) for x in times])
    after = r.time >= first_brake
    assert polyline_distance(r.reference[after], path).max() <= s.sim.brake_path_tol + 1e-3
    stop = r.reference[-1]
    assert times[np.argmin(np.linalg.norm(path - stop, axis=1))] <= 2.9 + 1e-3
    speed = np.linalg.norm(r.velocity, axis=1)
    assert speed[r.time < first_brake].max() > 1.0 and speed[-1] < 0.05
    acc = np.linalg.norm(np.gradient(r.velocity, r.time, axis=0), axis=1)
    assert acc[r.time > first_brake + 0.1].max() < s.planner.limits.a_max * 1.25
    # stopped, replanning goes on, and the camera turns towards the goal (it looked 90° away)
    yaw = np.arctan2(2 * (r.quaternion[:, 3] * r.quaternion[:, 2] + r.quaternion[:, 0] * r.quaternion[:, 1]),
                     1 - 2 * (r.quaternion[:, 1] ** 2 + r.quaternion[:, 2] ** 2))
    to_goal = np.arctan2(*(r.goal - r.position[-1])[1::-1])
    k = int(np.searchsorted(r.time, first_brake))
    assert abs(wrap_angle(yaw[k] - to_goal)) > np.radians(45)
    assert abs(wrap_angle(yaw[-1] - to_goal)) < np.radians(3)
    assert abs(wrap_angle(pl.states[-1].yaw - to_goal)) < np.radians(3)  # the planning frame too
    assert np.isnan(r.plan_objective[~r.plan_ok]).all() and list(r.plan_parts_ms) == ["work"]
    # dropout gave NaN pixels; the planner only ever saw finite depth in [near, far]
    cam = s.camera
    assert len(pl.depths) > 10
    for d in pl.depths:
        assert d.shape == cam.shape and np.all(np.isfinite(d)) and d.min() >= cam.near and d.max() <= cam.far
    assert any((d == cam.far).mean() > 0.25 for d in pl.depths)


def test_planner_failing_from_the_start_hovers_then_stops():
    p = params("sim.stall_time=1.0")
    r = fly(easy_world(), Failing(first_ok=False), 1, fly_settings(p))
    assert r.end_reason == "stalled" and r.flight_time == pytest.approx(1.0, abs=1e-9)
    assert np.linalg.norm(r.position - r.start, axis=1).max() < 0.01
    assert r.end_reason in END_REASONS


def test_stopping_trajectory_stops_at_the_stated_deceleration():
    head = np.array([[0.0, 0, 2], [3.0, 4.0, 0], [0, 0, 0]])
    tr = stopping_trajectory(head, 5.0, 4.0)
    T = tr.durations[0]
    assert T == pytest.approx(1.5 * 5.0 / 4.0)
    t = np.linspace(5.0, 5.0 + T, 400)
    a = np.array([np.linalg.norm(tr.at(x, 2)) for x in t])
    assert a.max() == pytest.approx(4.0, rel=1e-3)
    assert np.allclose(tr.at(5.0 + T, 1), 0, atol=1e-9) and np.allclose(tr.at(5.0 + T), [3.0 * T / 2, 4.0 * T / 2, 2.0])


def test_take_over_keeps_only_a_plan_verified_to_its_end_and_brakes_inside_the_verified_part():
    from types import SimpleNamespace

    from e2eplan.sim.loop import take_over

    sim = params().sim
    head = np.array([[0.0, 0, 2], [3.0, 0, 0], [0, 0, 0]])
    tail = np.array([[12.0, 3.0, 2], [0, 0, 0], [0, 0, 0]])
    T = np.array([2.0, 2.0])
    traj = Trajectory(minco.coefficients(head, tail, np.array([[6.0, 0.5, 2.0]]), T), T, 1.0)
    fail = ReplanOutcome(None, False, "gate")

    class Verifier(LoopPlannerBase):
        def __init__(self, until):
            self.until = until

        def safe_until(self, trajectory, t_from):
            return self.until

    new = Trajectory(traj.coeffs, traj.durations, 2.0)
    assert take_over(ReplanOutcome(new, True, objective=1.0), traj, True, 2.0, Verifier(0.0), sim, 8.0).trajectory is new
    to = take_over(fail, traj, False, 2.0, Verifier(traj.t_end), sim, 8.0)
    assert (to.action, to.brake, to.trajectory, to.braking) == ("keep", "", traj, False)
    to = take_over(fail, traj, True, 2.0, Verifier(traj.t_end), sim, 8.0)
    assert (to.action, to.brake, to.trajectory) == ("brake", "continue", traj)
    to = take_over(fail, traj, False, 2.0, Verifier(3.2), sim, 8.0)
    assert (to.action, to.brake, to.braking, to.safe_until) == ("brake", "path", True, 3.2)
    assert to.trajectory.t0 == 2.0 and to.deviation <= sim.brake_path_tol
    path = np.array([traj.at(t) for t in np.linspace(2.0, 3.2, 2000)])
    assert np.linalg.norm(path - to.trajectory.at(to.trajectory.t_end), axis=1).min() < 1e-3
    # a planner of the older protocol (trajectory_safe only) is still flown safely
    old = SimpleNamespace(trajectory_safe=lambda tr, t: False)
    to = take_over(fail, traj, False, 2.0, old, sim, 8.0)
    assert to.action == "brake" and to.safe_until == 2.0 and to.brake in ("path", "straight")
    old = SimpleNamespace(trajectory_safe=lambda tr, t: True)
    assert take_over(fail, traj, False, 2.0, old, sim, 8.0).action == "keep"


def test_planner_base_trajectory_safe_follows_safe_until():
    class Half(LoopPlannerBase):
        def safe_until(self, trajectory, t_from):
            return 0.5 * (t_from + trajectory.t_end)

    tr = Trajectory(np.zeros((1, 6, 3)), np.array([2.0]), 1.0)
    assert not Half().trajectory_safe(tr, 1.0)
    assert LoopPlannerBase().trajectory_safe(tr, 1.0) and LoopPlannerBase().safe_until(tr, 1.5) == tr.t_end
    assert not LoopPlannerBase().trajectory_safe(tr, 3.0) and LoopPlannerBase().safe_until(tr, 3.5) == 3.5


def test_look_direction_turns_by_turns_once_stuck_and_keeps_the_goal_otherwise():
    import math

    from e2eplan.config import load_params
    from e2eplan.sim.loop import look_direction

    sim = load_params(preset="tiny").sim
    to_goal = np.array([3.0, 4.0, -1.0])
    np.testing.assert_array_equal(look_direction(to_goal, 0.5 * sim.look_after, sim), to_goal)
    step = math.radians(sim.look_around_deg)
    base = math.atan2(4.0, 3.0)
    turns = []
    for i in range(6):
        d = look_direction(to_goal, sim.look_after + (i + 0.5) * sim.look_hold, sim)
        assert d[2] == to_goal[2] and np.hypot(d[0], d[1]) == pytest.approx(5.0)
        turns.append(round(math.degrees(math.remainder(math.atan2(d[1], d[0]) - base, 2 * math.pi)) / sim.look_around_deg, 6))
    assert turns == [1.0, -1.0, 2.0, -2.0, 3.0, -3.0]
    off = dataclasses.replace(sim, look_around_deg=0.0)
    np.testing.assert_array_equal(look_direction(to_goal, 100.0, off), to_goal)
    assert step > 0


class BlockedAhead(LoopPlannerBase):
    """Fails while its planning frame faces the goal (within ``cone_deg``), as a planner does whose
    view ahead is blocked; facing elsewhere it plans a short stop 0.2 m ahead in that frame."""

    name = "blocked"
    parts = ("work",)

    def __init__(self, cone_deg: float = 30.0) -> None:
        self.cone = np.radians(cone_deg)
        self.ok_yaws: list[float] = []

    def reset(self, world_size):
        self.calls = 0

    def plan(self, depth, state, goal):
        d = goal - state.position
        off = wrap_angle(state.yaw - np.arctan2(d[1], d[0]))
        if abs(off) < self.cone:
            return ReplanOutcome(None, False, "no_path", latency_ms={"work": 0.1, "total": 0.1})
        self.ok_yaws.append(float(off))
        tail = np.zeros((3, 3))
        tail[0] = state.position + 0.2 * np.array([np.cos(state.yaw), np.sin(state.yaw), 0.0])
        c = minco.coefficients(state.head, tail, np.zeros((0, 3)), np.array([1.0]))
        return ReplanOutcome(Trajectory(c, np.array([1.0]), state.time), True, None, objective=1.0,
                           latency_ms={"work": 0.1, "total": 0.1})


def test_a_vehicle_stuck_facing_the_goal_looks_around_and_plans_again():
    on = BlockedAhead()
    r = fly(easy_world(), on, 0, fly_settings(params("sim.stall_time=3.0", "sim.time_limit=4.0")))
    s = fly_settings(params()).sim
    first_ok = r.plan_time[np.flatnonzero(r.plan_ok)[0]]
    assert s.look_after <= first_ok <= s.look_after + s.look_hold  # the first turn, +look_around_deg
    assert np.degrees(on.ok_yaws[0]) == pytest.approx(s.look_around_deg, abs=1.0)
    off = BlockedAhead()
    r0 = fly(easy_world(), off, 0, fly_settings(params("sim.stall_time=3.0", "sim.time_limit=4.0", "sim.look_around_deg=0")))
    assert r0.end_reason == "stalled" and not r0.plan_ok.any() and not off.ok_yaws
