"""The planner interface of the closed loop, and the pieces every planner shares.

A planner (:class:`LoopPlanner`, structural) is called by :func:`e2eplan.sim.loop.fly` at the
replanning rate with the newest depth image, the vehicle's state and the global goal, and
returns a :class:`ReplanOutcome`: a world-frame trajectory to track from now, or a failure, with
the latency of each part of the call. Episode-scoped state (a map) is cleared by ``reset``.
Frames: everything the loop hands over and takes back is in the world frame; the planning frame
(DESIGN §2) of a call is ``(state.position, state.yaw)``, and :func:`state_in_planning` and
:func:`trajectory_from_planning` convert for planners that work in it (the learned ones).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from e2eplan.frames import vectors_world_to_planning, world_to_planning, yaw_rotation
from e2eplan.sim.config import PLANNERS, PlannerKind  # noqa: F401  (re-exported)
from e2eplan.traj import poly




@dataclass(frozen=True)
class VehicleState:
    """What a planner knows of the vehicle at a replan (known localisation; world frame).

    With latency in the loop (:mod:`e2eplan.sim.loop`) the kinematic state is the one the tracked
    reference predicts for the moment the new plan takes over (``time``), while the depth image was
    taken earlier, at ``camera_position`` / ``camera_quaternion`` (the body's pose at the replan
    tick). Without latency they coincide up to the tracking error. Observed frames
    (``LoopPlanner.observe``) carry the body's simulated state at the frame.
    """

    time: float
    """Simulated time, s, of the state (when a plan made from it takes over)."""
    position: np.ndarray
    """(3,) body centre, m: the planning frame's origin."""
    velocity: np.ndarray
    """(3,) m/s."""
    acceleration: np.ndarray
    """(3,) m/s² (the reference's: the commanded one; a state estimator's accelerometer would give
    the same up to the tracking error)."""
    quaternion: np.ndarray
    """(4,) x, y, z, w body attitude at ``time`` (at a replan: the flatness attitude of the
    predicted acceleration with the planning frame's yaw)."""
    yaw: float
    """Heading of the planning frame, rad: as the expert takes it,
    :func:`e2eplan.frames.heading_of` (velocity, goal − position)."""
    camera_position: np.ndarray | None = None
    """(3,) where the depth image was taken (the camera centre = body centre), m; None → ``position``."""
    camera_quaternion: np.ndarray | None = None
    """(4,) x, y, z, w body attitude the depth image was taken at; None → ``quaternion``."""

    def __post_init__(self) -> None:
        if self.camera_position is None:
            object.__setattr__(self, "camera_position", np.asarray(self.position, dtype=np.float64))
        if self.camera_quaternion is None:
            object.__setattr__(self, "camera_quaternion", np.asarray(self.quaternion, dtype=np.float64))

    @property
    def head(self) -> np.ndarray:
        """(3, 3) rows p, v, a: the start state of a plan."""
        return np.stack([self.position, self.velocity, self.acceleration])


@dataclass(frozen=True)
class Trajectory:
    """A piecewise-quintic trajectory in the world frame that starts at simulated time ``t0``."""

    coeffs: np.ndarray
    """(N, 6, 3) ascending in local time."""
    durations: np.ndarray
    """(N,) s."""
    t0: float
    """Simulated time of its start, s."""

    @property
    def t_end(self) -> float:
        return float(self.t0 + self.durations.sum())

    def at(self, t: float, deriv: int = 0) -> np.ndarray:
        """Derivative ``deriv`` (3,) at simulated time t (held at the ends)."""
        return poly.evaluate(self.coeffs, self.durations, np.array(t - self.t0), deriv)

    def derivatives(self, t: float, count: int = 4) -> np.ndarray:
        """(count, 3) position, velocity, … (derivatives 0..count−1) at simulated time t, in one
        evaluation (the controller's hot path; held at the ends like :meth:`at`)."""
        piece, tl = poly.locate(self.durations, np.array(t - self.t0))
        pw = poly.powers(tl)
        c = self.coeffs[int(piece)]
        out = np.empty((count, 3))
        for k in range(count):
            out[k] = (pw[: poly.NCOEF - k] * poly.FALLING[k, k:]) @ c[k:]
        return out

    def samples(self, t_from: float, dt: float, deriv: int = 0) -> np.ndarray:
        """(S, 3) derivative ``deriv`` from t_from to the end every dt (the end included)."""
        t_from = min(max(t_from, self.t0), self.t_end)
        n = max(1, int(np.ceil((self.t_end - t_from) / dt)))
        t = np.minimum(t_from + dt * np.arange(n + 1), self.t_end)
        return poly.evaluate(self.coeffs, self.durations, t - self.t0, deriv)


@dataclass
class ReplanOutcome:
    """What a planner returns for one call."""

    trajectory: Trajectory | None
    """The new trajectory (world) when ``ok``."""
    ok: bool
    """A trajectory was found and passed the planner's own checks."""
    reason: str | None = None
    """Why not, when not ok (e.g. one of e2eplan.expert.planner.FAILURE_REASONS)."""
    objective: float = float("nan")
    """energy + ρΣT of the trajectory (NaN when none)."""
    latency_ms: dict[str, float] = field(default_factory=dict)
    """Wall-clock milliseconds per part of the call, and ``total`` (depth in → trajectory out)."""


@runtime_checkable
class LoopPlanner(Protocol):
    """The interface :func:`e2eplan.sim.loop.fly` flies (structural; see :class:`LoopPlannerBase`)."""

    name: str
    """Written to the rollout's ``planner`` attribute."""
    parts: tuple[str, ...]
    """Names of the latency parts ``plan`` reports (besides ``total``)."""

    def reset(self, world_size: np.ndarray) -> None:
        """Start an episode in a world of size (W, L, ceiling) (the flight volume; no obstacles)."""
        ...

    def observe(self, depth: np.ndarray, state: VehicleState) -> None:
        """A depth image (H, W) m taken between replans (a mapping planner fuses it)."""
        ...

    def plan(self, depth: np.ndarray, state: VehicleState, goal: np.ndarray) -> ReplanOutcome:
        """Depth (H, W) m (no return = far; never NaN), the state and the global goal (3,) world."""
        ...

    def safe_until(self, trajectory: Trajectory, t_from: float) -> float:
        """Simulated time (s) up to which the rest of ``trajectory`` from t_from is verified safe in
        what the planner knows now: ``trajectory.t_end`` when all of it is, t_from when nothing is."""
        ...

    def trajectory_safe(self, trajectory: Trajectory, t_from: float) -> bool:
        """Whether the rest of ``trajectory`` from t_from is verified safe: ``safe_until(...) >= t_end``."""
        ...


class LoopPlannerBase:
    """Defaults for the optional parts of :class:`LoopPlanner`: nothing to reset or fuse, and nothing to
    check a trajectory against (``safe_until`` is its end while some of it is left: kept while it
    lasts); ``trajectory_safe`` from ``safe_until``."""

    name = "planner"
    parts: tuple[str, ...] = ()

    def reset(self, world_size: np.ndarray) -> None:
        pass

    def observe(self, depth: np.ndarray, state: VehicleState) -> None:
        pass

    def safe_until(self, trajectory: Trajectory, t_from: float) -> float:
        return trajectory.t_end if t_from < trajectory.t_end else float(t_from)

    def trajectory_safe(self, trajectory: Trajectory, t_from: float) -> bool:
        return t_from < trajectory.t_end and self.safe_until(trajectory, t_from) >= trajectory.t_end


class Stopwatch:
    """Accumulates wall-clock milliseconds per part: ``with watch("search"): ...``."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = {}
        self._t0 = time.perf_counter()

    def add(self, part: str, seconds: float) -> None:
        self.ms[part] = self.ms.get(part, 0.0) + 1e3 * seconds

    def total(self) -> dict[str, float]:
        """The parts and ``total`` since construction."""
        return {**self.ms, "total": 1e3 * (time.perf_counter() - self._t0)}


def local_goal(position: np.ndarray, goal: np.ndarray, horizon: float) -> tuple[np.ndarray, bool]:
    """The local goal at distance ``horizon`` towards ``goal`` (the expert's rule, DESIGN §4), and
    whether it is the global goal itself (within the horizon)."""
    d = np.asarray(goal, dtype=np.float64) - position
    dist = float(np.linalg.norm(d))
    if dist <= horizon:
        return np.asarray(goal, dtype=np.float64).copy(), True
    return position + horizon * d / dist, False


def state_in_planning(state: VehicleState, goal_world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """velocity, acceleration and goal (3,) each in the call's planning frame (state.position, state.yaw)."""
    v = vectors_world_to_planning(state.velocity[None], state.yaw)[0]
    a = vectors_world_to_planning(state.acceleration[None], state.yaw)[0]
    g = world_to_planning(np.asarray(goal_world, dtype=np.float64)[None], state.position, state.yaw)[0]
    return v, a, g


def trajectory_from_planning(coeffs_plan: np.ndarray, durations: np.ndarray, state: VehicleState) -> Trajectory:
    """A planning-frame trajectory (N, 6, 3) → the world-frame :class:`Trajectory` starting now:
    every coefficient vector rotated by the frame's yaw, the origin added to the constant term."""
    R = yaw_rotation(state.yaw)
    c = np.einsum("ij,nkj->nki", R, np.asarray(coeffs_plan, dtype=np.float64))
    c[:, 0, :] += state.position
    return Trajectory(coeffs=c, durations=np.asarray(durations, dtype=np.float64).copy(), t0=float(state.time))
