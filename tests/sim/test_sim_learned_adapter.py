"""The planning-frame adapter the bench wraps LearnedPlanner with: frames in and out, the goal
itself when closer than the horizon, the image's capture pose as ``camera_pose``, failure reasons,
and verification (safe_until) against the newest depth image by the depth gate."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from e2eplan.frames import yaw_quaternion
from e2eplan.sim.planners.base import LoopPlanner, Trajectory, VehicleState
from e2eplan.sim.planners.learned import PlanningFrameAdapter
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
    pl = PlanningFrameAdapter(fake, name="learned", horizon=8.0, rho=10.0)
    assert isinstance(pl, LoopPlanner)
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
    assert set(out.latency_ms) == {"preprocess", "network", "optimisation", "gate", "selection", "frames", "total"}
    assert out.latency_ms["gate"] == 0.0  # no gate: nothing verified
    assert out.latency_ms["total"] >= 3.3 and out.objective > 0


def test_adapter_reports_a_failed_model_call():
    state = VehicleState(time=0.0, position=np.array([3.0, 4.0, 1.5]), velocity=np.zeros(3), acceleration=np.zeros(3),
                         quaternion=yaw_quaternion(0.0), yaw=0.0)
    out = PlanningFrameAdapter(FakeModel(ok=False), name="learned", horizon=8.0, rho=10.0).plan(
        np.full((96, 160), 20.0, np.float32), state, np.array([9.0, 4.0, 1.5]))
    assert not out.ok and out.trajectory is None and np.isnan(out.objective) and out.reason == "not_ok"


def _state(t=4.0, yaw=0.7, position=(3.0, 4.0, 1.5), camera_position=None, camera_yaw=None):
    return VehicleState(time=t, position=np.array(position), velocity=np.array([1.0, 2.0, 0.1]),
                        acceleration=np.array([0.3, -0.2, 0.0]), quaternion=yaw_quaternion(yaw), yaw=yaw,
                        camera_position=None if camera_position is None else np.array(camera_position),
                        camera_quaternion=None if camera_yaw is None else yaw_quaternion(camera_yaw))


def test_vehicle_state_camera_pose_defaults_to_its_own():
    s = _state()
    assert np.array_equal(s.camera_position, s.position) and np.array_equal(s.camera_quaternion, s.quaternion)
    s = _state(camera_position=(1.0, 4.0, 1.5), camera_yaw=0.2)
    assert np.allclose(s.camera_position, [1.0, 4.0, 1.5]) and np.allclose(s.camera_quaternion, yaw_quaternion(0.2))


def test_a_goal_closer_than_the_horizon_is_passed_itself():
    state = _state()
    goal = state.position + np.array([2.0, -1.0, 0.3])  # 2.3 m: closer than the 8 m horizon
    fake = FakeModel()
    out = PlanningFrameAdapter(fake, name="learned", horizon=8.0, rho=10.0).plan(np.full((96, 160), 20.0, np.float32), state, goal)
    R = np.array([[np.cos(0.7), -np.sin(0.7), 0], [np.sin(0.7), np.cos(0.7), 0], [0, 0, 1]])
    assert np.allclose(R @ fake.seen[0][2] + state.position, goal)
    assert np.allclose(out.trajectory.at(out.trajectory.t_end), goal)


class PosedModel(FakeModel):
    """A model whose plan takes ``camera_pose`` (DESIGN §12) and reports a reason when not ok."""

    def __init__(self, ok=True, reason=""):
        super().__init__(ok)
        self.reason, self.poses = reason, []

    def plan(self, depth, velocity, acceleration, goal, *, camera_pose=None):
        self.poses.append(camera_pose)
        res = super().plan(depth, velocity, acceleration, goal)
        res.reason = self.reason
        return res


def test_the_capture_pose_reaches_a_model_that_takes_camera_pose():
    gate = pytest.importorskip("e2eplan.model.gate")
    # the plan is made for a state 1.6 m ahead of (and turned from) where the image was taken
    state = _state(position=(4.6, 4.0, 1.5), yaw=0.3, camera_position=(3.0, 4.0, 1.5), camera_yaw=0.1)
    model = PosedModel()
    PlanningFrameAdapter(model, name="learned", horizon=8.0, rho=10.0).plan(np.full((96, 160), 20.0, np.float32), state,
                                                                          np.array([30.0, 4.0, 2.0]))
    R, t = model.poses[0]
    R_ref, t_ref = gate.optical_from_planning(state.camera_position, state.camera_quaternion, state.position, state.yaw)
    assert np.allclose(R, R_ref) and np.allclose(t, t_ref)
    # exact geometry: the capture camera's centre maps to the optical origin, its body x to optical +z
    c_plan = np.array([[np.cos(0.3), np.sin(0.3), 0], [-np.sin(0.3), np.cos(0.3), 0], [0, 0, 1]]) @ (state.camera_position - state.position)
    assert np.allclose(R @ c_plan + t, 0.0, atol=1e-12)
    fwd_plan = np.array([np.cos(0.1 - 0.3), np.sin(0.1 - 0.3), 0.0])
    assert np.allclose(R @ fwd_plan, [0.0, 0.0, 1.0], atol=1e-12)
    # a model without the keyword is called without it (FakeModel would raise TypeError otherwise)
    assert PlanningFrameAdapter(FakeModel(), name="l", horizon=8.0, rho=1.0).plan(
        np.full((96, 160), 20.0, np.float32), state, np.array([30.0, 4.0, 2.0])).ok


@pytest.mark.parametrize("reason, expected", [("gate", "gate"), ("not_converged", "not_converged"), ("", "not_ok")])
def test_failure_reasons_pass_through(reason, expected):
    out = PlanningFrameAdapter(PosedModel(ok=False, reason=reason), name="learned", horizon=8.0, rho=10.0).plan(
        np.full((96, 160), 20.0, np.float32), _state(), np.array([30.0, 4.0, 2.0]))
    assert not out.ok and out.trajectory is None and out.reason == expected


def _straight(t0=2.0, speed=2.0, duration=4.0, start=(3.0, 4.0, 1.5)):
    """Along world +x from ``start`` at ``speed`` (one piece)."""
    c = np.zeros((1, 6, 3))
    c[0, 0], c[0, 1] = start, (speed, 0.0, 0.0)
    return Trajectory(c, np.array([duration]), t0)


def test_safe_until_checks_the_rest_against_the_newest_image_in_its_capture_pose():
    gate_mod = pytest.importorskip("e2eplan.model.gate")
    from tests.sim.sim_cases import params

    cam = params().common.camera
    r = 0.25
    # self_radius covers the samples near the camera whose sphere is not yet in the view
    gate = gate_mod.DepthGate(cam, gate_mod.GateSettings(radius=r, self_radius=0.6, dt=0.04))
    pl = PlanningFrameAdapter(FakeModel(), name="learned", horizon=8.0, rho=10.0, gate=gate)
    tr = _straight()
    assert pl.safe_until(tr, 2.0) == tr.t_end  # no image yet: nothing to check against (the default)
    wall = 5.0
    seen = VehicleState(time=2.0, position=np.array([3.0, 4.0, 1.5]), velocity=np.zeros(3), acceleration=np.zeros(3),
                        quaternion=yaw_quaternion(0.0), yaw=0.0)
    pl.observe(np.full(cam.shape, wall, np.float32), seen)  # a wall 5 m ahead of the camera, x = 8
    until = pl.safe_until(tr, 2.0)
    # exact geometry: the sphere's front reaches the wall when 2 (t − 2) + r = 5
    cross = 2.0 + (wall - r) / 2.0
    assert cross - 0.04 - 1e-9 <= until <= cross
    assert not pl.trajectory_safe(tr, 2.0)
    # checked from later on, it is the same crossing (world frame, local times)
    assert pl.safe_until(tr, 3.0) == pytest.approx(until, abs=0.04 + 1e-9)
    # a newer image (a clear view) replaces it
    pl.observe(np.full(cam.shape, cam.far, np.float32), seen)
    assert pl.safe_until(tr, 2.0) == tr.t_end and pl.trajectory_safe(tr, 2.0)
    # the same wall seen from a camera turned 90° away: unknown near the camera is unsafe, the
    # wall is out of view, so the rest is verified only while it stays inside self_radius
    turned = VehicleState(time=2.0, position=np.array([3.0, 4.0, 1.5]), velocity=np.zeros(3), acceleration=np.zeros(3),
                          quaternion=yaw_quaternion(np.pi / 2), yaw=np.pi / 2)
    pl.observe(np.full(cam.shape, wall, np.float32), turned)
    assert pl.safe_until(tr, 2.0) <= 2.0 + 0.6 / 2.0 + 1e-9


def test_a_new_plan_of_a_model_without_a_gate_is_verified_by_the_adapters():
    gate_mod = pytest.importorskip("e2eplan.model.gate")
    from tests.sim.sim_cases import params

    cam = params().common.camera
    gate = gate_mod.DepthGate(cam, gate_mod.GateSettings(radius=0.25, self_radius=0.6))
    state = VehicleState(time=0.0, position=np.array([3.0, 4.0, 1.5]), velocity=np.zeros(3), acceleration=np.zeros(3),
                         quaternion=yaw_quaternion(0.0), yaw=0.0)
    pl = PlanningFrameAdapter(FakeModel(), name="learned", horizon=8.0, rho=10.0, gate=gate)
    goal = np.array([9.0, 4.0, 1.5])  # 6 m ahead
    out = pl.plan(np.full(cam.shape, 4.0, np.float32), state, goal)  # a wall 4 m ahead: the plan crosses it
    assert not out.ok and out.reason == "gate" and out.latency_ms["gate"] > 0
    out = pl.plan(np.full(cam.shape, cam.far, np.float32), state, goal)  # a clear view
    assert out.ok and pl.safe_until(out.trajectory, 0.0) == out.trajectory.t_end
