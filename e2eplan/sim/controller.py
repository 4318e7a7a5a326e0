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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from e2eplan.sim.config import ControllerGains, QuadrotorParams
from e2eplan.traj.flatness import GRAVITY

E_Z = np.array([0.0, 0.0, 1.0])


def hat(w: np.ndarray) -> np.ndarray:
    """(3,) → the skew matrix (3, 3) with hat(w) x = w × x."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def vee(M: np.ndarray) -> np.ndarray:
    """Skew matrix (3, 3) → (3,), the inverse of :func:`hat`."""
    return np.array([M[2, 1], M[0, 2], M[1, 0]])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b for (3,) vectors (np.cross costs ~20 µs a call; this is the controller's hot path)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def flatness_rotation(thrust_world: np.ndarray, yaw: float) -> np.ndarray:
    """Attitude R (3, 3) with body z along ``thrust_world`` (3,) (= a + g e_z, not zero) and body x
    the heading (cos yaw, sin yaw, 0) projected orthogonally to it."""
    z = thrust_world / np.linalg.norm(thrust_world)
    x_c = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    y = cross(z, x_c)
    n = np.linalg.norm(y)
    if n < 1e-9:  # thrust along the heading: keep a valid frame
        y = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
        n = 1.0
    y = y / n
    return np.column_stack([cross(y, z), y, z])


def flatness_body_rates(R_d: np.ndarray, thrust_world: np.ndarray, jerk_world: np.ndarray, yaw: float,
                        yaw_rate: float) -> np.ndarray:
    """Body rates Ω_d (3,) of :func:`flatness_rotation` (thrust f = a + g e_z, so ḟ = jerk).

    With ż = (ḟ − (z·ḟ) z)/‖f‖ and Ṙ = R Ω̂: Ω_x = −ż·y, Ω_y = ż·x and, differentiating
    y = z × x_c / n (n = ‖z × x_c‖), Ω_z = ẋ·y = (ψ̇ (y_c·y) − ż·(x_c × x)) / n with
    y_c = (−sin ψ, cos ψ, 0).
    """
    x, y, z = R_d[:, 0], R_d[:, 1], R_d[:, 2]
    f = np.linalg.norm(thrust_world)
    zdot = (jerk_world - np.dot(z, jerk_world) * z) / f
    x_c = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    y_c = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    n = max(float(np.linalg.norm(cross(z, x_c))), 1e-9)
    wz = (yaw_rate * np.dot(y_c, y) - np.dot(zdot, cross(x_c, x))) / n
    return np.array([-np.dot(zdot, y), np.dot(zdot, x), wz])


@dataclass(frozen=True)
class Reference:
    """A point of the reference (world frame): position … jerk, yaw and yaw rate."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    yaw: float
    yaw_rate: float = 0.0


@dataclass(frozen=True)
class Command:
    """What the controller asks of the vehicle, and what it aimed at."""

    thrust: float
    """Collective thrust, N."""
    torque: np.ndarray
    """(3,) body torques, N·m."""
    R_d: np.ndarray
    """(3, 3) desired attitude."""
    omega_d: np.ndarray
    """(3,) desired body rates, rad/s."""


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
        e_p = position - ref.position
        e_v = velocity - ref.velocity
        a_cmd = ref.acceleration - self.kp * e_p - self.kv * e_v
        f_cmd = a_cmd + self.g * E_Z
        if f_cmd[2] < 0.05 * self.g:  # never command thrust pointing down
            f_cmd = np.array([f_cmd[0], f_cmd[1], 0.05 * self.g])
        R_d = flatness_rotation(f_cmd, ref.yaw)
        omega_d = flatness_body_rates(R_d, f_cmd, ref.jerk, ref.yaw, ref.yaw_rate)
        thrust = self.m * float(np.dot(f_cmd, R[:, 2]))
        RtRd = R.T @ R_d
        e_R = 0.5 * vee(RtRd.T - RtRd)
        w_d_body = RtRd @ omega_d
        e_w = omega - w_d_body
        Jw = self.J * omega
        torque = self.J * (-self.kR * e_R - self.kw * e_w) + cross(omega, Jw) - self.J * cross(omega, w_d_body)
        return Command(thrust=max(thrust, 0.0), torque=torque, R_d=R_d, omega_d=omega_d)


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


def mix(thrust: float, torque: np.ndarray, A_inv: np.ndarray, rotor_max: float) -> np.ndarray:
    """Collective thrust and body torques → rotor thrusts (4,) in [0, rotor_max].

    When the exact allocation saturates, the yaw torque is given up first (scaled down until the
    rotors fit), then the rotors are clipped (roll/pitch and thrust kept as far as possible).
    """
    wrench = np.array([thrust, torque[0], torque[1], torque[2]])
    f = A_inv @ wrench
    if f.min() >= 0.0 and f.max() <= rotor_max:
        return f
    no_yaw = A_inv @ np.array([thrust, torque[0], torque[1], 0.0])
    yaw_part = f - no_yaw
    scale = 1.0
    for i in range(4):  # largest s in [0, 1] with 0 ≤ no_yaw + s·yaw_part ≤ rotor_max
        if yaw_part[i] > 1e-12:
            scale = min(scale, max(0.0, (rotor_max - no_yaw[i]) / yaw_part[i]))
        elif yaw_part[i] < -1e-12:
            scale = min(scale, max(0.0, -no_yaw[i] / yaw_part[i]))
    return np.clip(no_yaw + scale * yaw_part, 0.0, rotor_max)


def wrench_of(rotors: np.ndarray, A: np.ndarray) -> tuple[float, np.ndarray]:
    """Rotor thrusts (4,) → collective thrust (N) and body torques (3,) (N·m)."""
    w = A @ rotors
    return float(w[0]), w[1:].copy()


def wrap_angle(a: float) -> float:
    """An angle in (−π, π]."""
    return float(math.atan2(math.sin(a), math.cos(a)))
