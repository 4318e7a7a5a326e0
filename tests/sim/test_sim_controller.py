"""The SE(3) controller's math (numpy only): flatness attitude and body rates, errors, mixer."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from e2eplan.frames import flatness_quaternion, quaternion_to_rotation
from e2eplan.sim.config import ControllerGains, QuadrotorParams
from e2eplan.sim.controller import (
    GeometricController,
    Reference,
    flatness_body_rates,
    flatness_rotation,
    hat,
    mix,
    mixer_matrix,
    vee,
    wrench_of,
)
from e2eplan.traj.flatness import GRAVITY

vec = st.lists(st.floats(-6, 6), min_size=3, max_size=3).map(np.array)


@given(vec, st.floats(-np.pi, np.pi))
@settings(max_examples=60, deadline=None)
def test_flatness_rotation_is_a_rotation_with_z_along_thrust_and_x_along_heading(acc, yaw):
    f = acc + np.array([0, 0, GRAVITY])
    R = flatness_rotation(f, yaw)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1.0)
    assert np.allclose(R[:, 2], f / np.linalg.norm(f))
    # body x is the heading projected orthogonally to body z: in span(z, heading), forward
    heading = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    assert abs(np.linalg.det(np.column_stack([R[:, 0], R[:, 2], heading]))) < 1e-9 and np.dot(R[:, 0], heading) > 0
    # the same construction as the frames module's flatness attitude (whose quaternion round
    # trip, frames.rotation_to_quaternion, is accurate to ~1e-8 only: sqrt near zero)
    assert np.allclose(R, quaternion_to_rotation(flatness_quaternion(acc, yaw)), atol=1e-6)


def _reference(t):
    """A smooth acceleration, jerk and yaw profile."""
    a = np.array([3 * np.sin(1.3 * t), 2 * np.cos(0.7 * t), 1.5 * np.sin(0.9 * t + 1)])
    j = np.array([3 * 1.3 * np.cos(1.3 * t), -2 * 0.7 * np.sin(0.7 * t), 1.5 * 0.9 * np.cos(0.9 * t + 1)])
    yaw, yaw_rate = 0.8 * np.sin(0.5 * t) + 0.3, 0.4 * np.cos(0.5 * t)
    return a, j, yaw, yaw_rate


@pytest.mark.parametrize("t", [0.0, 0.7, 1.9, 3.3, 5.1])
def test_feedforward_body_rates_match_finite_differences(t):
    a, j, yaw, yaw_rate = _reference(t)
    g = np.array([0, 0, GRAVITY])
    R = flatness_rotation(a + g, yaw)
    h = 1e-6
    ap, _, yp, _ = _reference(t + h)
    am, _, ym, _ = _reference(t - h)
    Rdot = (flatness_rotation(ap + g, yp) - flatness_rotation(am + g, ym)) / (2 * h)
    omega_fd = vee(R.T @ Rdot)
    omega = flatness_body_rates(R, a + g, j, yaw, yaw_rate)
    assert np.allclose(omega, omega_fd, atol=1e-6), (omega, omega_fd)


def test_hat_vee_inverse_and_cross():
    w, x = np.array([0.3, -1.2, 2.0]), np.array([1.0, 0.5, -0.7])
    assert np.allclose(hat(w) @ x, np.cross(w, x))
    assert np.allclose(vee(hat(w)), w)


def test_controller_on_the_reference_commands_the_feedforward():
    P, G = QuadrotorParams(), ControllerGains()
    ctrl = GeometricController(P, G)
    a, j, yaw, yaw_rate = _reference(1.1)
    ref = Reference(np.array([1.0, 2, 3]), np.array([0.5, -1, 0.2]), a, j, yaw, yaw_rate)
    R_d = flatness_rotation(a + np.array([0, 0, GRAVITY]), yaw)
    w_d = flatness_body_rates(R_d, a + np.array([0, 0, GRAVITY]), j, yaw, yaw_rate)
    cmd = ctrl(ref.position, ref.velocity, R_d, w_d, ref)
    assert np.isclose(cmd.thrust, P.mass * np.linalg.norm(a + np.array([0, 0, GRAVITY])))
    J = np.array(P.inertia)
    # zero errors: τ = ω × Jω − J (ω × ω) = ω × Jω (no angular-acceleration feed-forward)
    assert np.allclose(cmd.torque, np.cross(w_d, J * w_d), atol=1e-12)


def test_controller_pushes_back_towards_the_reference():
    ctrl = GeometricController(QuadrotorParams(), ControllerGains())
    ref = Reference(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), 0.0)
    cmd = ctrl(np.array([0.1, 0, 0]), np.zeros(3), np.eye(3), np.zeros(3), ref)
    # too far east: tilt the thrust west, i.e. a negative rotation about body y is not wanted;
    # desired body z has a −x component, so the attitude error asks for a negative pitch torque
    assert cmd.R_d[0, 2] < 0 and cmd.torque[1] < 0


def test_mixer_round_trip_and_saturation():
    P = QuadrotorParams()
    A = mixer_matrix(P)
    A_inv = np.linalg.inv(A)
    f, tau = 12.0, np.array([0.2, -0.1, 0.02])
    rotors = mix(f, tau, A_inv, P.rotor_thrust_max)
    f2, tau2 = wrench_of(rotors, A)
    assert np.isclose(f2, f) and np.allclose(tau2, tau)
    # a yaw torque beyond the rotors' range is given up first; thrust and roll/pitch kept
    rotors = mix(12.0, np.array([0.2, -0.1, 5.0]), A_inv, P.rotor_thrust_max)
    f3, tau3 = wrench_of(rotors, A)
    assert np.all(rotors >= 0) and np.all(rotors <= P.rotor_thrust_max)
    assert np.isclose(f3, 12.0) and np.allclose(tau3[:2], [0.2, -0.1]) and 0 < tau3[2] < 5.0
    # torque limits of the config are what the mixer can give
    tx, ty, tz = P.torque_max
    full = wrench_of(np.array([0, 0, 1, 1]) * P.rotor_thrust_max, A)[1]
    assert np.isclose(full[0], tx)


def test_compiled_tracker_step_equals_the_numpy_composition():
    from types import SimpleNamespace

    from e2eplan.frames import heading_of
    from e2eplan.sim.config import SimConfig
    from e2eplan.sim.controller import wrap_angle
    from e2eplan.sim.tracker import Tracker
    from tests.sim.sim_cases import minco_reference

    sim = SimConfig()
    A = mixer_matrix(sim.quadrotor)
    ref = minco_reference(4.0)
    ctrl = GeometricController(sim.quadrotor, sim.controller)
    rng = np.random.default_rng(1)
    for t in (0.0, 0.05, 1.3, 4.4, ref.t_end + 1.0):
        q = rng.normal(size=4)
        state = SimpleNamespace(position=ref.at(t) + rng.normal(0, 0.05, 3), velocity=ref.at(t, 1) + rng.normal(0, 0.1, 3),
                                rotation=quaternion_to_rotation(q / np.linalg.norm(q)), omega_body=rng.normal(0, 0.3, 3))
        fallback = np.array([0.3, -1.0, 0.0])
        tracker = Tracker(sim, 0.2, A)
        rotors, p_ref = tracker(t, state, ref, fallback)
        # the numpy reference of the same step
        target = heading_of(ref.at(t, 1), fallback)
        step = sim.controller.yaw_rate_max / sim.control_rate
        dyaw = float(np.clip(wrap_angle(target - 0.2), -step, step))
        past = t > ref.t_end  # past its end the reference rests at its end point (no held jerk)
        r = Reference(*(ref.at(t, k) * (k == 0 or not past) for k in range(4)), yaw=wrap_angle(0.2 + dyaw),
                      yaw_rate=dyaw * sim.control_rate)
        cmd = ctrl(state.position, state.velocity, state.rotation, state.omega_body, r)
        expected = mix(cmd.thrust, cmd.torque, np.linalg.inv(A), sim.quadrotor.rotor_thrust_max)
        assert np.allclose(rotors, expected, rtol=1e-10, atol=1e-10) and np.allclose(p_ref, ref.at(t))
        assert tracker.yaw == pytest.approx(r.yaw)
