"""The quadrotor rigid body in PyBullet (DIRECT mode, one physics client per instance).

PyBullet integrates the rigid body only (mass, principal inertia, no damping, gravity −g e_z); the
four rotors are modelled by their wrench. Each rotor's thrust follows its command with a first-order
lag of ``motor_time_constant`` (discretised exactly per physics step: f ← f + (1 − e^(−dt/τ))(f_cmd − f)),
clipped to [0, rotor_thrust_max]; every physics step the rotor thrusts (4,) are turned
into the collective thrust along body z (applied at the centre of mass) and the body torques
(:func:`e2eplan.sim.controller.mixer_matrix`), both applied in world coordinates. There are no
obstacles in the PyBullet scene: contact is checked against the exact geometry by the loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from e2eplan.sim.config import QuadrotorParams
from e2eplan.sim.controller import mixer_matrix
from e2eplan.traj.flatness import GRAVITY


@dataclass(frozen=True)
class BodyState:
    """The simulated state (world frame unless named)."""

    position: np.ndarray
    """(3,) centre of mass, m."""
    quaternion: np.ndarray
    """(4,) x, y, z, w attitude (body → world)."""
    velocity: np.ndarray
    """(3,) m/s."""
    omega_body: np.ndarray
    """(3,) angular velocity in body axes, rad/s."""
    rotation: np.ndarray
    """(3, 3) body → world (from the quaternion)."""


class Quadrotor:
    """One quadrotor in its own PyBullet DIRECT client; ``step(rotor_thrusts)`` advances 1/rate s."""

    def __init__(self, params: QuadrotorParams, physics_rate: float, g: float = GRAVITY) -> None:
        from e2eplan.render.pybullet_renderer import import_pybullet

        self._pb = import_pybullet()
        self.params = params
        self.dt = 1.0 / float(physics_rate)
        self.A = mixer_matrix(params)
        tau = float(params.motor_time_constant)
        self._alpha = 1.0 if tau <= 0.0 else 1.0 - float(np.exp(-self.dt / tau))
        self._g = float(g)
        self.rotors = np.full(4, params.mass * g / 4.0)
        """(4,) current rotor thrusts, N."""
        self._cid = self._pb.connect(self._pb.DIRECT)
        pb, cid = self._pb, self._cid
        pb.setGravity(0.0, 0.0, -g, physicsClientId=cid)
        pb.setTimeStep(self.dt, physicsClientId=cid)
        shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=params.body_radius, physicsClientId=cid)
        self._body = pb.createMultiBody(baseMass=params.mass, baseCollisionShapeIndex=shape,
                                        basePosition=[0.0, 0.0, 1.0], physicsClientId=cid)
        pb.changeDynamics(self._body, -1, localInertiaDiagonal=list(params.inertia), linearDamping=0.0,
                          angularDamping=0.0, physicsClientId=cid)
        pb.setCollisionFilterGroupMask(self._body, -1, 0, 0, physicsClientId=cid)

    def reset(self, position: np.ndarray, quaternion: np.ndarray, velocity: np.ndarray | None = None,
              omega_world: np.ndarray | None = None) -> None:
        """Place the body (velocities default to zero; rotors at hover thrust)."""
        self.rotors = np.full(4, self.params.mass * self._g / 4.0)
        pb, cid = self._pb, self._cid
        pb.resetBasePositionAndOrientation(self._body, [float(v) for v in position], [float(v) for v in quaternion],
                                           physicsClientId=cid)
        v = np.zeros(3) if velocity is None else velocity
        w = np.zeros(3) if omega_world is None else omega_world
        pb.resetBaseVelocity(self._body, [float(x) for x in v], [float(x) for x in w], physicsClientId=cid)

    def state(self) -> BodyState:
        pb, cid = self._pb, self._cid
        p, q = pb.getBasePositionAndOrientation(self._body, physicsClientId=cid)
        v, w = pb.getBaseVelocity(self._body, physicsClientId=cid)
        R = np.array(pb.getMatrixFromQuaternion(q)).reshape(3, 3)
        return BodyState(position=np.array(p), quaternion=np.array(q), velocity=np.array(v),
                         omega_body=R.T @ np.array(w), rotation=R)

    def step(self, rotor_thrusts: np.ndarray, state: BodyState | None = None) -> None:
        """Move the rotors towards their commands (4,) N, apply their wrench (thrust along body z, body
        torques) and advance one physics step."""
        pb, cid = self._pb, self._cid
        st = self.state() if state is None else state
        cmd = np.clip(np.asarray(rotor_thrusts, dtype=np.float64), 0.0, self.params.rotor_thrust_max)
        self.rotors = self.rotors + self._alpha * (cmd - self.rotors)
        w = self.A @ self.rotors
        R = st.rotation
        force = R[:, 2] * w[0]
        torque = R @ w[1:]
        pb.applyExternalForce(self._body, -1, force.tolist(), st.position.tolist(), pb.WORLD_FRAME, physicsClientId=cid)
        pb.applyExternalTorque(self._body, -1, torque.tolist(), pb.WORLD_FRAME, physicsClientId=cid)
        pb.stepSimulation(physicsClientId=cid)

    def close(self) -> None:
        """Disconnect the client (idempotent)."""
        if self._cid is not None:
            try:
                self._pb.disconnect(physicsClientId=self._cid)
            finally:
                self._cid = None

    def __enter__(self) -> "Quadrotor":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
