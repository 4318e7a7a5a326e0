"""The PyBullet rigid body and closed-loop tracking: free fall, torques, hover, a MINCO reference at 4 m/s."""

from __future__ import annotations

import numpy as np
import pytest

from e2eplan.frames import quaternion_to_rotation
from e2eplan.sim.config import QuadrotorParams, SimConfig
from e2eplan.sim.loop import hover_trajectory, track
from e2eplan.sim.quadrotor import Quadrotor
from e2eplan.traj.flatness import GRAVITY
from tests.sim.sim_cases import minco_reference

pytest.importorskip("pybullet")

TRACK_RMS_M = 0.10
"""The issue's aim for the RMS tracking error of the 4 m/s reference."""


def test_free_fall_and_body_torques():
    P = QuadrotorParams(motor_time_constant=0.0)
    with Quadrotor(P, 240.0) as q:
        q.reset([0, 0, 10.0], [0, 0, 0, 1])
        for _ in range(240):
            q.step(np.zeros(4))
        s = q.state()
        assert np.allclose(s.velocity, [0, 0, -GRAVITY], atol=1e-9)
        # a body torque at an arbitrary attitude gives J⁻¹τ in body axes (no damping, world-frame application)
        quat = np.array([0.2, -0.3, 0.5, 0.8]) / np.linalg.norm([0.2, -0.3, 0.5, 0.8])
        q.reset([0, 0, 10.0], quat)
        A_inv = np.linalg.inv(q.A)
        tau = np.array([0.004, -0.006, 0.001])
        rotors = A_inv @ np.array([P.mass * GRAVITY, *tau])
        for _ in range(12):
            q.step(rotors)
        s = q.state()
        expected = tau / np.array(P.inertia) * (12 / 240.0)
        assert np.allclose(s.omega_body, expected, rtol=2e-2, atol=1e-5), (s.omega_body, expected)
        assert np.allclose(s.rotation, quaternion_to_rotation(s.quaternion))


def test_rotor_lag_is_first_order():
    P = QuadrotorParams(motor_time_constant=0.05)
    with Quadrotor(P, 240.0) as q:
        q.reset([0, 0, 10.0], [0, 0, 0, 1])
        hover = P.mass * GRAVITY / 4
        for _ in range(12):  # 0.05 s = one time constant
            q.step(np.full(4, hover + 1.0))
        assert np.allclose(q.rotors, hover + (1 - np.exp(-1.0)), atol=1e-12)
        q.step(np.full(4, 1e6))  # commands are clipped to the rotor's range
        assert np.all(q.rotors <= P.rotor_thrust_max)


def test_hover_holds_within_1cm():
    sim = SimConfig()
    hover = hover_trajectory(np.array([3.0, 4.0, 2.0]), 0.0, 4.0)
    out = track(hover, sim, yaw=0.4)
    assert out.error.max() < 0.01, out.error.max()
    assert np.allclose(out.yaw[-1], 0.4, atol=1e-3)


def test_minco_reference_at_4_m_s_is_tracked():
    ref = minco_reference(4.0)
    out = track(ref, SimConfig())
    v = np.linalg.norm(np.gradient(out.reference, out.time, axis=0), axis=1)
    assert 3.9 < v.max() < 4.1
    rms = float(np.sqrt(np.mean(out.error ** 2)))
    assert rms < TRACK_RMS_M, rms
    assert out.error.max() < 2 * TRACK_RMS_M
    # the camera (body x) looks along the velocity at speed
    fast = v > 2.0
    heading = np.arctan2(np.gradient(out.reference[:, 1], out.time), np.gradient(out.reference[:, 0], out.time))
    dyaw = np.angle(np.exp(1j * (out.yaw - heading)))[fast]
    assert np.abs(dyaw).max() < 0.1


def test_hover_recovers_from_a_push_to_within_1cm():
    from e2eplan.sim.loop import Tracker

    sim = SimConfig()
    target = np.array([3.0, 4.0, 2.0])
    hover = hover_trajectory(target, 0.0, 10.0)
    roll = 0.2
    with Quadrotor(sim.quadrotor, sim.physics_rate) as q:
        q.reset(target + [0.05, -0.05, 0.03], [np.sin(roll / 2), 0, 0, np.cos(roll / 2)], velocity=np.array([0.5, 0.3, -0.2]))
        tracker = Tracker(sim, 0.0, q.A)
        err = []
        for k in range(int(4 * sim.physics_rate)):
            s = q.state()
            rotors, _ = tracker(k / sim.physics_rate, s, hover, s.rotation[:, 0])
            q.step(rotors, s)
            err.append(np.linalg.norm(s.position - target))
    err = np.array(err)
    assert err.max() < 0.3 and err[int(2.5 * sim.physics_rate):].max() < 0.01, (err.max(), err[-1])


def test_a_reference_held_past_its_end_is_held_to_1cm_while_the_yaw_turns():
    """A minimum-jerk stop ends with a nonzero jerk; held past its end the reference rests there (no
    jerk feed-forward for ever), so the body settles on it even while the commanded yaw turns."""
    from e2eplan.frames import yaw_quaternion
    from e2eplan.sim.loop import Tracker, stopping_trajectory

    sim = SimConfig()
    stop = stopping_trajectory(np.array([[3.0, 4.0, 2.0], [2.5, 1.0, 0.0], [0.0, 0.0, 0.0]]), 0.0, 4.0)
    assert np.linalg.norm(stop.at(stop.t_end - 1e-9, 3)) > 1.0  # the end jerk is not small
    end = stop.at(stop.t_end)
    with Quadrotor(sim.quadrotor, sim.physics_rate) as q:
        q.reset(stop.at(0.0), yaw_quaternion(0.38), velocity=stop.at(0.0, 1))
        tracker = Tracker(sim, 0.38, q.A)
        n = int((stop.t_end + 2.5) * sim.physics_rate)
        err = np.empty(n)
        for k in range(n):
            s = q.state()
            rotors, _ = tracker(k / sim.physics_rate, s, stop, np.array([-1.0, 0.2, 0.0]))  # turn ~150°
            q.step(rotors, s)
            err[k] = np.linalg.norm(s.position - end)
    assert err[int((stop.t_end + 1.5) * sim.physics_rate):].max() < 0.01, err[-1]
