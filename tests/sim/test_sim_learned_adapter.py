"""The planning-frame adapter the bench wraps LearnedPlanner with: frames in and out."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from e2eplan.frames import yaw_quaternion
from e2eplan.sim.planners.base import Planner, VehicleState
from e2eplan.sim.planners.learned import PlanningFramePlanner
from e2eplan.traj import minco


class FakeModel:
    """Plans in the planning frame: one min-jerk piece from (0, v, a) to (goal, 0, 0)."""

    def __init__(self, ok=True):
        self.ok, self.seen = ok, []

    def plan(self, depth, velocity, acceleration, goal):
        self.seen.append((velocity, acceleration, goal))
        head = np.stack([np.zeros(3), velocity, acceleration])
        tail = np.zeros((3, 3))
        tail[0] = goal
        T = np.array([1.5, 1.5])
        c = minco.coefficients(head, tail, 0.5 * goal[None], T)
        return SimpleNamespace(coeffs=c, durations=T, ok=self.ok,
                               latency_ms={"preprocess": 0.1, "network": 1.0, "optimisation": 2.0, "selection": 0.1, "total": 3.3})


def test_adapter_moves_state_goal_and_trajectory_between_frames():
    yaw = 0.7
    state = VehicleState(time=4.0, position=np.array([3.0, 4.0, 1.5]), velocity=np.array([1.0, 2.0, 0.1]),
                         acceleration=np.array([0.3, -0.2, 0.0]), quaternion=yaw_quaternion(yaw), yaw=yaw)
    goal = np.array([30.0, 4.0, 2.0])
    fake = FakeModel()
    pl = PlanningFramePlanner(fake, name="learned", horizon=8.0, rho=10.0)
    assert isinstance(pl, Planner)
    out = pl.plan(np.full((96, 160), 20.0, np.float32), state, goal)
    assert out.ok and out.trajectory.t0 == 4.0
    v, a, g = fake.seen[0]
    R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    assert np.allclose(R @ v, state.velocity) and np.allclose(R @ a, state.acceleration)
    local = state.position + 8.0 * (goal - state.position) / np.linalg.norm(goal - state.position)
    assert np.allclose(R @ g + state.position, local)
    tr = out.trajectory
    assert np.allclose(tr.at(4.0), state.position) and np.allclose(tr.at(4.0, 1), state.velocity)
    assert np.allclose(tr.at(4.0, 2), state.acceleration) and np.allclose(tr.at(tr.t_end), local)
    assert set(out.latency_ms) == {"preprocess", "network", "optimisation", "selection", "frames", "total"}
    assert out.latency_ms["total"] >= 3.3 and out.objective > 0


def test_adapter_reports_a_failed_model_call():
    state = VehicleState(time=0.0, position=np.array([3.0, 4.0, 1.5]), velocity=np.zeros(3), acceleration=np.zeros(3),
                         quaternion=yaw_quaternion(0.0), yaw=0.0)
    out = PlanningFramePlanner(FakeModel(ok=False), name="learned", horizon=8.0, rho=10.0).plan(
        np.full((96, 160), 20.0, np.float32), state, np.array([9.0, 4.0, 1.5]))
    assert not out.ok and out.trajectory is None and np.isnan(out.objective) and out.reason == "not_ok"
