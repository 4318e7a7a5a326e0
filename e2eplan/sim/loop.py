"""The receding-horizon loop: one closed-loop episode, ``fly(world, planner, seed, settings) -> Rollout``.

An episode (DESIGN §9) starts at rest at a seeded random point of a map edge, facing the goal at
the opposite edge (the expert's :func:`~e2eplan.expert.planner.episode_endpoints`), and runs
physics steps at ``physics_rate`` until the body's centre is within ``goal_tolerance`` of the
goal (**reached**), the body's sphere touches an obstacle, the ground or the ceiling
(**collision**, exact signed distance < ``body_radius``, checked every physics step), no plan has
succeeded for ``stall_time`` (**stalled**) or ``time_limit`` passes (**timeout**).

- Every 1/camera_rate s the camera renders the depth image at the body's pose and full attitude
  (noise, NaN dropout, then NaN/inf → no return); on every replan tick (1/replan_rate s) the
  planner gets it with the :class:`~e2eplan.sim.planners.base.VehicleState` (known localisation:
  simulated position and velocity, the reference's acceleration; the planning frame's yaw is
  :func:`e2eplan.frames.heading_of` (velocity, goal − position), as the expert takes it), other
  frames go to ``planner.observe``. Simulated time stands still during the call; its wall-clock
  latency is recorded.
- A successful plan is tracked from now. When a plan fails, the previous trajectory is kept while
  ``planner.trajectory_safe`` says its rest is safe (in the planner's map); otherwise the vehicle
  brakes along a stopping trajectory (:func:`stopping_trajectory`), and keeps replanning.
- **Yaw command**: the target heading is :func:`~e2eplan.frames.heading_of` (reference velocity,
  goal − position) — the same rule as the planning frame's, on the reference — and the commanded
  yaw turns towards it at most ``controller.yaw_rate_max``, its rate the feed-forward yaw rate.
  So the camera looks where the drone goes.
- The controller runs at ``control_rate`` on the newest reference: position … jerk of the tracked
  trajectory at the current time (held at its end).

Pure in its inputs: the same world, planner (reset here), seed and settings give the same rollout
(latencies aside: they are wall-clock). One PyBullet DIRECT client and one renderer per episode,
both closed on return; no global state — safe to run episodes in parallel processes.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from e2eplan.expert.config import RecordExpertsConfig
from e2eplan.expert.grid import OccupancyGrid, free_threshold
from e2eplan.expert.planner import PlannerSettings, episode_endpoints
from e2eplan.frames import HEADING_MIN_SPEED, heading_of, yaw_quaternion
from e2eplan.geometry import World
from e2eplan.render.camera import Camera, augment_depth
from e2eplan.sim.config import SimConfig
from e2eplan.sim.controller import control_law, mix, wrap_angle
from e2eplan.traj.flatness import GRAVITY
from e2eplan.traj.poly import FALLING, NCOEF
from e2eplan.sim.planners.base import Planner, Trajectory, VehicleState
from e2eplan.traj import minco

CLEARANCE_TOL = 0.002
"""The recorded min_clearance is exact to this (m); contacts are exact."""

END_REASONS = ("reached", "collision", "stalled", "timeout")
"""Why an episode ended."""


@dataclass(frozen=True)
class FlySettings:
    """Everything an episode needs besides the world, the planner and the seed (picklable)."""

    sim: SimConfig
    """The ``sim`` section."""
    camera: Camera
    """``common.camera``."""
    planner: PlannerSettings
    """The ``common`` values (limits, ρ, N, λ, drone radius, horizon)."""
    endpoints: RecordExpertsConfig
    """``record_experts``: where episodes start and end (edge_offset, start_height) and the grid's
    clearance from ground and ceiling."""


def fly_settings(params) -> FlySettings:
    """The settings of an episode from the resolved :class:`e2eplan.config.Params`."""
    from e2eplan.expert.stage import settings_of

    return FlySettings(sim=params.sim, camera=params.common.camera, planner=settings_of(params),
                       endpoints=params.record_experts)


@dataclass
class Rollout:
    """One episode (world frame). Fields as schema ``e2eplan/rollout`` (DESIGN §12), plus extras."""

    time: np.ndarray
    """(K,) s, at the logging rate."""
    position: np.ndarray
    """(K, 3)."""
    velocity: np.ndarray
    """(K, 3)."""
    quaternion: np.ndarray
    """(K, 4) x, y, z, w body attitude."""
    reference: np.ndarray
    """(K, 3) the reference position being tracked (extra)."""
    plan_time: np.ndarray
    """(P,) simulated time of each replan."""
    plan_latency_ms: np.ndarray
    """(P,) total wall-clock latency of each call."""
    plan_parts_ms: dict[str, np.ndarray]
    """part → (P,) latency of that part (0 where the call did not reach it)."""
    plan_objective: np.ndarray
    """(P,) energy + ρΣT (NaN where not ok)."""
    plan_ok: np.ndarray
    """(P,) bool."""
    plan_reason: list[str]
    """(P,) failure reason ('' when ok)."""
    plan_action: list[str]
    """(P,) what the loop did: 'new', 'keep' (previous trajectory still safe) or 'brake'."""
    plan_coeffs: np.ndarray
    """(P, N, 6, 3) each successful plan (zeros where none)."""
    plan_durations: np.ndarray
    """(P, N) (zeros where none)."""
    world: str
    planner: str
    seed: int
    start: np.ndarray
    goal: np.ndarray
    reached: bool
    collided: bool
    flight_time: float
    """Simulated seconds from the start to the end of the episode."""
    min_clearance: float
    """Least exact distance (m) from the body's centre to an obstacle, the ground or the ceiling."""
    end_reason: str
    """One of :data:`END_REASONS`."""
    physics_steps: int = 0
    wall_s: dict[str, float] = field(default_factory=dict)
    """Wall-clock seconds by part of the loop (physics, control, render, plan, contact); not stored."""

    @property
    def mean_speed(self) -> float:
        """Path length / flight time, m/s."""
        if self.flight_time <= 0 or self.position.shape[0] < 2:
            return 0.0
        return float(np.linalg.norm(np.diff(self.position, axis=0), axis=1).sum() / self.flight_time)


def hover_trajectory(position: np.ndarray, t0: float, duration: float) -> Trajectory:
    """Holding ``position`` (3,) from t0 for ``duration`` s (one constant piece)."""
    c = np.zeros((1, 6, 3))
    c[0, 0] = position
    return Trajectory(coeffs=c, durations=np.array([float(duration)]), t0=float(t0))


def stopping_trajectory(head: np.ndarray, t0: float, brake_acc: float) -> Trajectory:
    """A one-piece minimum-jerk stop from ``head`` (3, 3) rows p, v, a to rest at p + v·T/2.

    From (p, v, 0), p(s) = p + vT(s − s³ + s⁴/2), s = t/T, whose largest deceleration is 1.5‖v‖/T:
    T = max(1.5‖v‖/brake_acc, 0.5 s) keeps it at brake_acc.
    """
    head = np.asarray(head, dtype=np.float64)
    speed = float(np.linalg.norm(head[1]))
    T = max(1.5 * speed / brake_acc, 0.5)
    tail = np.zeros((3, 3))
    tail[0] = head[0] + 0.5 * T * head[1]
    coeffs = minco.coefficients(head, tail, np.zeros((0, 3)), np.array([T]))
    return Trajectory(coeffs=coeffs, durations=np.array([T]), t0=float(t0))


@njit(cache=True, nogil=True)
def _tracker_step(t_local, coeffs, durations, position, velocity, R, omega, fallback, yaw, yaw_step, dt_ctrl,
                  min_speed, mass, J, kp, kv, kR, kw, g, A_inv, rotor_max):
    """One control step, compiled: the reference's position … jerk at t_local (held at the ends,
    as :func:`e2eplan.traj.poly.evaluate`), the rate-limited yaw towards the heading of the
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
    for k in range(4):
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
            state.omega_body, np.asarray(heading_fallback, dtype=np.float64), self.yaw, self.yaw_step, self.dt,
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


def episode_rng(base_seed: int, seed: int, stream: int) -> np.random.Generator:
    """Generator ``stream`` of episode ``seed`` (0: endpoints, 1: camera noise)."""
    return np.random.default_rng(np.random.SeedSequence([int(base_seed), int(seed), int(stream)]))


def endpoints(world: World, seed: int, settings: FlySettings) -> tuple[np.ndarray, np.ndarray]:
    """Start and goal (3,) of episode ``seed``: the expert's rule (a random edge, the opposite edge)."""
    e, st = settings.endpoints, settings.planner
    # episode_endpoints reads only the grid's resolution and clearance threshold
    grid = OccupancyGrid(occ=np.zeros((1, 1, 1), bool), resolution=e.resolution,
                         threshold=free_threshold(st.drone_radius, e.resolution, e.grid_margin), origin=np.zeros(3))
    return episode_endpoints(world, grid, e, episode_rng(settings.sim.seed, seed, 0))


def fly(world: World, planner: Planner, seed: int, settings: FlySettings, *, world_name: str = "") -> Rollout:
    """Fly one episode (see the module docstring)."""
    from e2eplan.geometry import signed_distance
    from e2eplan.render import make_renderer
    from e2eplan.sim.quadrotor import Quadrotor

    sim, cam = settings.sim, settings.camera
    qp = sim.quadrotor
    start, goal = endpoints(world, seed, settings)
    noise_rng = episode_rng(sim.seed, seed, 1)
    dt = 1.0 / sim.physics_rate
    n_ctrl, n_cam, n_log = sim.steps_per(sim.control_rate), sim.steps_per(sim.camera.rate), sim.steps_per(sim.log_rate)
    n_plan = sim.steps_per(sim.replan_rate)
    max_steps = int(round(sim.time_limit * sim.physics_rate))
    wall = {"physics": 0.0, "control": 0.0, "render": 0.0, "plan": 0.0, "contact": 0.0}

    yaw = heading_of(np.zeros(3), goal - start)
    traj = hover_trajectory(start, 0.0, sim.time_limit)
    braking = False
    last_ok = 0.0
    log: dict[str, list] = {k: [] for k in ("time", "position", "velocity", "quaternion", "reference")}
    plans: dict[str, list] = {k: [] for k in ("time", "latency", "objective", "ok", "reason", "action", "coeffs",
                                               "durations")}
    parts: dict[str, list[float]] = {p: [] for p in getattr(planner, "parts", ())}
    N = settings.planner.pieces
    min_clear = math.inf
    d_last, p_last = math.inf, None
    end_reason, steps = "timeout", 0
    rotors = None
    planner.reset(world.size)
    quad = Quadrotor(qp, sim.physics_rate)
    renderer = make_renderer(sim.camera.renderer, world, cam)
    try:
        tracker = Tracker(sim, yaw, quad.A)
        quad.reset(start, yaw_quaternion(yaw))
        for k in range(max_steps + 1):
            t = k * dt
            state = quad.state()
            p = state.position
            # ---- contact (exact geometry). The signed distance is 1-Lipschitz, so while
            # d_last − moved stays above both body_radius and min_clearance − 2 mm the call cannot
            # find a contact nor lower the minimum by more than 2 mm: it is skipped.
            t0 = time.perf_counter()
            moved = 0.0 if p_last is None else float(np.linalg.norm(p - p_last))
            lower = d_last - moved
            if p_last is None or lower < qp.body_radius or lower < min_clear - CLEARANCE_TOL:
                d_last, p_last = float(signed_distance(world, p[None], bounds=True)[0]), p.copy()
                min_clear = min(min_clear, d_last)
            wall["contact"] += time.perf_counter() - t0
            steps = k
            if min_clear < qp.body_radius:
                end_reason = "collision"
                break
            if np.linalg.norm(p - goal) <= sim.goal_tolerance:
                end_reason = "reached"
                break
            if k == max_steps:
                break
            if k % n_log == 0:
                log["time"].append(t)
                log["position"].append(p)
                log["velocity"].append(state.velocity)
                log["quaternion"].append(state.quaternion)
                log["reference"].append(traj.at(t))
            # ---- camera and planner
            if k % n_cam == 0:
                t0 = time.perf_counter()
                depth = renderer.render(p, state.quaternion)
                if sim.camera.noise_std > 0 or sim.camera.dropout > 0:
                    depth = augment_depth(depth, cam, noise_rng, sim.camera.noise_std, sim.camera.dropout)
                wall["render"] += time.perf_counter() - t0
                vstate = VehicleState(time=t, position=p, velocity=state.velocity, acceleration=traj.at(t, 2),
                                      quaternion=state.quaternion, yaw=heading_of(state.velocity, goal - p))
                t0 = time.perf_counter()
                if k % n_plan == 0:
                    out = planner.plan(depth, vstate, goal)
                    if out.ok and out.trajectory is not None:
                        traj, braking, last_ok, action = out.trajectory, False, t, "new"
                    elif not braking and traj.t_end > t and planner.trajectory_safe(traj, t):
                        action = "keep"
                    else:
                        if not braking:
                            traj = stopping_trajectory(np.stack([p, state.velocity, traj.at(t, 2)]), t, sim.brake_acc)
                            braking = True
                        action = "brake"
                    plans["time"].append(t)
                    plans["latency"].append(float(out.latency_ms.get("total", 0.0)))
                    plans["objective"].append(float(out.objective) if out.ok else math.nan)
                    plans["ok"].append(bool(out.ok))
                    plans["reason"].append("" if out.ok else str(out.reason or "failed"))
                    plans["action"].append(action)
                    ok_traj = out.trajectory if out.ok and out.trajectory is not None and out.trajectory.durations.shape[0] == N else None
                    plans["coeffs"].append(ok_traj.coeffs if ok_traj is not None else np.zeros((N, 6, 3)))
                    plans["durations"].append(ok_traj.durations if ok_traj is not None else np.zeros(N))
                    for part in parts:
                        parts[part].append(float(out.latency_ms.get(part, 0.0)))
                    if t - last_ok >= sim.stall_time:
                        end_reason = "stalled"
                        break
                else:
                    planner.observe(depth, vstate)
                wall["plan"] += time.perf_counter() - t0
            # ---- control
            if k % n_ctrl == 0:
                t0 = time.perf_counter()
                rotors, _ = tracker(t, state, traj, goal - p)
                wall["control"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            quad.step(rotors, state)
            wall["physics"] += time.perf_counter() - t0
    finally:
        quad.close()
        renderer.close()

    def arr(key, shape):
        return np.asarray(log[key], dtype=np.float64).reshape(shape)

    K = len(log["time"])
    P = len(plans["time"])
    return Rollout(
        time=arr("time", (K,)), position=arr("position", (K, 3)), velocity=arr("velocity", (K, 3)),
        quaternion=arr("quaternion", (K, 4)), reference=arr("reference", (K, 3)),
        plan_time=np.asarray(plans["time"], dtype=np.float64).reshape(P),
        plan_latency_ms=np.asarray(plans["latency"], dtype=np.float64).reshape(P),
        plan_parts_ms={part: np.asarray(v, dtype=np.float64).reshape(P) for part, v in parts.items()},
        plan_objective=np.asarray(plans["objective"], dtype=np.float64).reshape(P),
        plan_ok=np.asarray(plans["ok"], dtype=bool).reshape(P),
        plan_reason=plans["reason"], plan_action=plans["action"],
        plan_coeffs=np.asarray(plans["coeffs"], dtype=np.float64).reshape(P, N, 6, 3),
        plan_durations=np.asarray(plans["durations"], dtype=np.float64).reshape(P, N),
        world=world_name, planner=str(getattr(planner, "name", type(planner).__name__)), seed=int(seed),
        start=start, goal=goal, reached=end_reason == "reached", collided=end_reason == "collision",
        flight_time=float(steps * dt), min_clearance=float(min_clear), end_reason=end_reason, physics_steps=steps,
        wall_s=wall,
    )
