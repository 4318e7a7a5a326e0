"""The loop's control step (:class:`Tracker`: commanded yaw and the SE(3) controller on the tracked
reference, one compiled call) and :func:`track`, a reference flown open-loop (physics and control
alone, no planner or camera).

**Yaw command**: the target heading is :func:`~e2eplan.frames.heading_of` (reference velocity,
fallback direction) — in the loop the fallback is goal − position, the planning frame's rule on the
reference, so when the reference is slow (braking, hovering) the camera turns towards the goal —
and the commanded yaw turns towards it at most ``controller.yaw_rate_max``, its rate the
feed-forward yaw rate.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from e2eplan.frames import HEADING_MIN_SPEED, heading_of
from e2eplan.kernel import kernel
from e2eplan.sim.config import SimConfig
from e2eplan.sim.controller import control_law, mix, wrap_angle
from e2eplan.sim.planners.base import Trajectory
from e2eplan.traj.flatness import GRAVITY
from e2eplan.traj.poly import FALLING, NCOEF


@kernel()
def _tracker_step(t_local, coeffs, durations, position, velocity, R, omega, fallback, yaw, yaw_step, dt_ctrl,
                  min_speed, mass, J, kp, kv, kR, kw, g, A_inv, rotor_max):
    """One control step, compiled: the reference's position … jerk at t_local (the start state
    before its start; past its end, the end point at rest: velocity, acceleration and jerk zero —
    a held nonzero end jerk would feed forward body rates for ever and offset the hover), the
    rate-limited yaw towards the heading of the
    reference velocity (else of ``fallback``, as :func:`e2eplan.frames.heading_of`), the SE(3) law
    and the mixer → (rotors (4,), new yaw, reference position (3,))."""
    N = durations.shape[0]
    total = 0.0
    for i in range(N):
        total += durations[i]
    t = min(max(t_local, 0.0), total)
    piece, start = 0, 0.0
    while piece < N - 1 and t >= start + durations[piece]:
        start += durations[piece]
        piece += 1
    tl = t - start
    pw = np.empty(NCOEF)
    pw[0] = 1.0
    for n in range(1, NCOEF):
        pw[n] = pw[n - 1] * tl
    d = np.zeros((4, 3))
    for k in range(1 if t_local > total else 4):  # past its end the reference rests at its end point
        for n in range(k, NCOEF):
            w = FALLING[k, n] * pw[n - k]
            for ax in range(3):
                d[k, ax] += w * coeffs[piece, n, ax]
    if math.hypot(d[1, 0], d[1, 1]) >= min_speed:
        target = math.atan2(d[1, 1], d[1, 0])
    elif math.hypot(fallback[0], fallback[1]) > 1e-9:
        target = math.atan2(fallback[1], fallback[0])
    else:
        target = 0.0
    dyaw = min(max(wrap_angle(target - yaw), -yaw_step), yaw_step)
    yaw = wrap_angle(yaw + dyaw)
    thrust, torque, _, _ = control_law(position, velocity, R, omega, d[0].copy(), d[1].copy(), d[2].copy(),
                                       d[3].copy(), yaw, dyaw / dt_ctrl, mass, J, kp, kv, kR, kw, g)
    return mix(thrust, torque, A_inv, rotor_max), yaw, d[0].copy()


class Tracker:
    """The control step of the loop: commanded yaw (rate-limited towards the heading of the
    reference velocity, else of ``heading_fallback``) and the SE(3) controller → rotor thrusts.
    One compiled call per step (:func:`_tracker_step`; the tests hold it equal to the numpy
    composition of :class:`~e2eplan.sim.planners.base.Trajectory`, heading_of, the controller and mix)."""

    def __init__(self, sim: SimConfig, yaw: float, A: np.ndarray) -> None:
        q, c = sim.quadrotor, sim.controller
        self.A_inv = np.linalg.inv(A)
        self.rotor_max = float(q.rotor_thrust_max)
        self.yaw = float(yaw)
        self.dt = sim.steps_per(sim.control_rate) / sim.physics_rate
        self.yaw_step = c.yaw_rate_max * self.dt
        self.mass = float(q.mass)
        self.J = np.asarray(q.inertia, dtype=np.float64)
        self.gains = tuple(np.asarray(v, dtype=np.float64) for v in (c.kp, c.kv, c.kR, c.kw))

    def __call__(self, t: float, state, traj: Trajectory, heading_fallback: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """→ rotor thrusts (4,) and the reference position (3,) at time t."""
        rotors, self.yaw, p_ref = _tracker_step(
            float(t - traj.t0), traj.coeffs, traj.durations, state.position, state.velocity, state.rotation,
            state.omega_body, np.ascontiguousarray(heading_fallback, dtype=np.float64), self.yaw, self.yaw_step, self.dt,
            HEADING_MIN_SPEED, self.mass, self.J, *self.gains, GRAVITY, self.A_inv, self.rotor_max)
        return rotors, p_ref


@dataclass
class TrackResult:
    """A reference flown open-loop (no planner, no camera): physics and control alone."""

    time: np.ndarray
    """(K,) s, every physics step."""
    position: np.ndarray
    """(K, 3)."""
    reference: np.ndarray
    """(K, 3) reference position at the same times."""
    yaw: np.ndarray
    """(K,) the body's heading (rad), atan2 of body x's horizontal part."""
    wall_s: float
    """Wall-clock seconds of the physics and control steps."""

    @property
    def error(self) -> np.ndarray:
        """(K,) ‖position − reference‖, m."""
        return np.linalg.norm(self.position - self.reference, axis=1)


def track(traj: Trajectory, sim: SimConfig, *, duration: float | None = None, yaw: float | None = None) -> TrackResult:
    """Fly ``traj`` (starting at rest-or-moving at its start state) for ``duration`` s (default: to
    its end) with the loop's controller and yaw command; the heading fallback is the current yaw."""
    from e2eplan.sim.quadrotor import Quadrotor

    duration = traj.t_end - traj.t0 if duration is None else duration
    p0, v0, a0 = traj.derivatives(traj.t0, 3)
    yaw0 = heading_of(v0, np.array([1.0, 0.0, 0.0])) if yaw is None else yaw
    n = int(round(duration * sim.physics_rate))
    n_ctrl = sim.steps_per(sim.control_rate)
    dt = 1.0 / sim.physics_rate
    out_p, out_r, out_y = np.empty((n + 1, 3)), np.empty((n + 1, 3)), np.empty(n + 1)
    with Quadrotor(sim.quadrotor, sim.physics_rate) as quad:
        from e2eplan.frames import flatness_quaternion

        quad.reset(p0, flatness_quaternion(a0, yaw0), v0)
        tracker = Tracker(sim, yaw0, quad.A)
        rotors = None
        t_wall = time.perf_counter()
        for k in range(n + 1):
            t = traj.t0 + k * dt
            state = quad.state()
            if k % n_ctrl == 0:
                rotors, out_r[k] = tracker(t, state, traj, state.rotation[:, 0])
            else:
                out_r[k] = traj.at(t)
            out_p[k] = state.position
            out_y[k] = math.atan2(state.rotation[1, 0], state.rotation[0, 0])
            if k < n:
                quad.step(rotors, state)
        wall = time.perf_counter() - t_wall
    return TrackResult(time=traj.t0 + dt * np.arange(n + 1), position=out_p, reference=out_r, yaw=out_y, wall_s=wall)
