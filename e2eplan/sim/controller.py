"""Geometric tracking controller on SE(3) (Lee, Leok, McClamroch, CDC 2010) with differential-
flatness feed-forward, and the X-configuration rotor mixer. Pure numpy: no simulator import.

Frames: world x east, y north, z up; body x forward (the camera's axis), z along the thrust.
R (3, 3) maps body to world (columns: body axes in world coordinates); Ω (3,) is the body-frame
angular velocity, Ṙ = R Ω̂.

Position loop (mass-normalised): a_cmd = a_d − kp e_p − kv e_v with e_p = p − p_d, e_v = v − v_d;
the desired thrust axis is b3_d = (a_cmd + g e_z)/‖·‖, the collective thrust f = m (a_cmd + g e_z)·R e_z.
Desired attitude R_d (:func:`flatness_rotation`): b3_d and the heading x_c = (cos ψ, sin ψ, 0),
y_d = b3_d × x_c / ‖·‖, x_d = y_d × b3_d (the construction of :func:`e2eplan.frames.flatness_quaternion`).
Feed-forward body rates Ω_d (:func:`flatness_body_rates`) from the reference jerk and yaw rate
(exact derivative of that construction; the angular-acceleration feed-forward, which needs snap,
is left out). Attitude loop (inertia-normalised):

    e_R = ½ vee(R_dᵀR − RᵀR_d),  e_Ω = Ω − RᵀR_d Ω_d,
    τ = J(−kR e_R − kw e_Ω) + Ω × JΩ − J Ω̂ RᵀR_d Ω_d.

The functions are loop-style numpy (:func:`e2eplan.traj._jit.jitable`): they are the readable
reference when called from Python and compile into the loop's numba kernel
(:func:`e2eplan.sim.loop.Tracker`), which a test holds equal to them.
"""

from __future__ import annotations

import math

import numpy as np

from e2eplan.sim.config import ControllerGains, QuadrotorParams
from e2eplan.traj._jit import jitable
from e2eplan.traj.flatness import GRAVITY


@jitable
def hat(w: np.ndarray) -> np.ndarray:
    """(3,) → the skew matrix (3, 3) with hat(w) x = w × x."""
    M = np.zeros((3, 3))
    M[0, 1], M[0, 2] = -w[2], w[1]
    M[1, 0], M[1, 2] = w[2], -w[0]
    M[2, 0], M[2, 1] = -w[1], w[0]
    return M


@jitable
def vee(M: np.ndarray) -> np.ndarray:
    """Skew matrix (3, 3) → (3,), the inverse of :func:`hat`."""
    out = np.empty(3)
    out[0], out[1], out[2] = M[2, 1], M[0, 2], M[1, 0]
    return out


@jitable
def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b for (3,) vectors."""
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@jitable
def flatness_rotation(thrust_world: np.ndarray, yaw: float) -> np.ndarray:
    """Attitude R (3, 3) with body z along ``thrust_world`` (3,) (= a + g e_z, not zero) and body x
    the heading (cos yaw, sin yaw, 0) projected orthogonally to it."""
    z = thrust_world / np.sqrt(np.sum(thrust_world * thrust_world))
    x_c = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    y = cross(z, x_c)
    n = np.sqrt(np.sum(y * y))
    if n < 1e-9:  # thrust along the heading: keep a valid frame
        y = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
        n = 1.0
    y = y / n
    x = cross(y, z)
    R = np.empty((3, 3))
    for i in range(3):
        R[i, 0], R[i, 1], R[i, 2] = x[i], y[i], z[i]
    return R


@jitable
def flatness_body_rates(R_d: np.ndarray, thrust_world: np.ndarray, jerk_world: np.ndarray, yaw: float,
                        yaw_rate: float) -> np.ndarray:
    """Body rates Ω_d (3,) of :func:`flatness_rotation` (thrust f = a + g e_z, so ḟ = jerk).

    With ż = (ḟ − (z·ḟ) z)/‖f‖ and Ṙ = R Ω̂: Ω_x = −ż·y, Ω_y = ż·x and, differentiating
    y = z × x_c / n (n = ‖z × x_c‖), Ω_z = ẋ·y = (ψ̇ (y_c·y) − ż·(x_c × x)) / n with
    y_c = (−sin ψ, cos ψ, 0).
    """
    x = R_d[:, 0].copy()
    y = R_d[:, 1].copy()
    z = R_d[:, 2].copy()
    f = np.sqrt(np.sum(thrust_world * thrust_world))
    zdot = (jerk_world - np.sum(z * jerk_world) * z) / f
    x_c = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    y_c = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    zx = cross(z, x_c)
    n = max(np.sqrt(np.sum(zx * zx)), 1e-9)
    out = np.empty(3)
    out[0] = -np.sum(zdot * y)
    out[1] = np.sum(zdot * x)
    out[2] = (yaw_rate * np.sum(y_c * y) - np.sum(zdot * cross(x_c, x))) / n
    return out


@jitable
def control_law(position, velocity, R, omega, p_d, v_d, a_d, j_d, yaw, yaw_rate, mass, J, kp, kv, kR, kw, g):
    """The SE(3) law (module docstring): state (p, v (3,), R (3, 3), Ω (3,)), reference (p, v, a, j
    (3,), ψ, ψ̇), mass, J (3,) and the gains (3,) each → (thrust N, torque (3,) N·m, R_d, Ω_d)."""
    a_cmd = a_d - kp * (position - p_d) - kv * (velocity - v_d)
    f_cmd = a_cmd.copy()
    f_cmd[2] += g
    if f_cmd[2] < 0.05 * g:  # never command thrust pointing down
        f_cmd[2] = 0.05 * g
    R_d = flatness_rotation(f_cmd, yaw)
    omega_d = flatness_body_rates(R_d, f_cmd, j_d, yaw, yaw_rate)
    thrust = mass * (f_cmd[0] * R[0, 2] + f_cmd[1] * R[1, 2] + f_cmd[2] * R[2, 2])
    RtRd = R.T @ R_d
    e_R = 0.5 * vee(RtRd.T - RtRd)
    w_d_body = RtRd @ omega_d
    e_w = omega - w_d_body
    torque = J * (-kR * e_R - kw * e_w) + cross(omega, J * omega) - J * cross(omega, w_d_body)
    return max(thrust, 0.0), torque, R_d, omega_d


@jitable
def mix(thrust: float, torque: np.ndarray, A_inv: np.ndarray, rotor_max: float) -> np.ndarray:
    """Collective thrust and body torques → rotor thrusts (4,) in [0, rotor_max].

    When the exact allocation saturates, the yaw torque is given up first (scaled down until the
    rotors fit), then the rotors are clipped (roll/pitch and thrust kept as far as possible).
    """
    wrench = np.array([thrust, torque[0], torque[1], torque[2]])
    f = A_inv @ wrench
    if f.min() >= 0.0 and f.max() <= rotor_max:
        return f
    wrench[3] = 0.0
    no_yaw = A_inv @ wrench
    yaw_part = f - no_yaw
    scale = 1.0
    for i in range(4):  # largest s in [0, 1] with 0 ≤ no_yaw + s·yaw_part ≤ rotor_max
        if yaw_part[i] > 1e-12:
            scale = min(scale, max(0.0, (rotor_max - no_yaw[i]) / yaw_part[i]))
        elif yaw_part[i] < -1e-12:
            scale = min(scale, max(0.0, -no_yaw[i] / yaw_part[i]))
    return np.minimum(np.maximum(no_yaw + scale * yaw_part, 0.0), rotor_max)


@jitable
def wrap_angle(a: float) -> float:
    """An angle in (−π, π]."""
    return math.atan2(math.sin(a), math.cos(a))


class Reference:
    """A point of the reference (world frame): position … jerk, yaw and yaw rate."""

    __slots__ = ("position", "velocity", "acceleration", "jerk", "yaw", "yaw_rate")

    def __init__(self, position, velocity, acceleration, jerk, yaw: float, yaw_rate: float = 0.0) -> None:
        self.position, self.velocity, self.acceleration, self.jerk = position, velocity, acceleration, jerk
        self.yaw, self.yaw_rate = float(yaw), float(yaw_rate)


class Command:
    """What the controller asks of the vehicle (thrust N, torque (3,) N·m), and what it aimed at
    (R_d (3, 3), Ω_d (3,))."""

    __slots__ = ("thrust", "torque", "R_d", "omega_d")

    def __init__(self, thrust: float, torque: np.ndarray, R_d: np.ndarray, omega_d: np.ndarray) -> None:
        self.thrust, self.torque, self.R_d, self.omega_d = float(thrust), torque, R_d, omega_d


class GeometricController:
    """The SE(3) tracking controller (see the module docstring); stateless."""

    def __init__(self, params: QuadrotorParams, gains: ControllerGains, g: float = GRAVITY) -> None:
        self.m = float(params.mass)
        self.J = np.asarray(params.inertia, dtype=np.float64)
        self.kp = np.asarray(gains.kp, dtype=np.float64)
        self.kv = np.asarray(gains.kv, dtype=np.float64)
        self.kR = np.asarray(gains.kR, dtype=np.float64)
        self.kw = np.asarray(gains.kw, dtype=np.float64)
        self.g = float(g)

    def __call__(self, position: np.ndarray, velocity: np.ndarray, R: np.ndarray, omega: np.ndarray,
                 ref: Reference) -> Command:
        """State: position, velocity (3,) world, attitude R (3, 3), body rates ω (3,) → command."""
        f = lambda x: np.asarray(x, dtype=np.float64)  # noqa: E731
        thrust, torque, R_d, omega_d = control_law(
            f(position), f(velocity), f(R), f(omega), f(ref.position), f(ref.velocity), f(ref.acceleration),
            f(ref.jerk), ref.yaw, ref.yaw_rate, self.m, self.J, self.kp, self.kv, self.kR, self.kw, self.g)
        return Command(thrust=thrust, torque=torque, R_d=R_d, omega_d=omega_d)


# --------------------------------------------------------------------------- rotors


def mixer_matrix(params: QuadrotorParams) -> np.ndarray:
    """A (4, 4) with (f, τx, τy, τz) = A @ rotor thrusts, X configuration.

    Rotors 0..3 at body (+l, −l), (−l, −l), (−l, +l), (+l, +l) · arm/√2 (front-right, back-right,
    back-left, front-left; x forward, y left); rotors 0 and 2 spin so that their drag torque is
    −κ f about z, rotors 1 and 3 +κ f (κ = drag_to_thrust). Torque of rotor i: r_i × (0, 0, f_i).
    """
    l = params.arm_length / math.sqrt(2.0)
    pos = np.array([[l, -l], [-l, -l], [-l, l], [l, l]])
    k = params.drag_to_thrust
    return np.array([
        [1.0, 1.0, 1.0, 1.0],
        pos[:, 1],            # τx = y_i f_i
        -pos[:, 0],           # τy = −x_i f_i
        [-k, k, -k, k],
    ])


def wrench_of(rotors: np.ndarray, A: np.ndarray) -> tuple[float, np.ndarray]:
    """Rotor thrusts (4,) → collective thrust (N) and body torques (3,) (N·m)."""
    w = A @ rotors
    return float(w[0]), w[1:].copy()
