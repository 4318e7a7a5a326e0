"""The receding-horizon loop: one closed-loop episode, ``fly(world, planner, seed, settings) -> Rollout``.

An episode (DESIGN §9) starts at rest at a seeded random point of a map edge, facing the goal at
the opposite edge (the expert's rule, :func:`~e2eplan.episodes.edge_endpoints`), and runs
physics steps at ``physics_rate`` until the body's centre is within ``goal_tolerance`` of the
goal (**reached**), the body's sphere touches an obstacle, the ground or the ceiling
(**collision**, exact signed distance < ``body_radius``, checked every physics step), no plan has
succeeded for ``stall_time`` (**stalled**) or ``time_limit`` passes (**timeout**).

- **Camera**: every 1/camera_rate s the camera renders the depth image at the body's simulated
  pose and full attitude (noise, NaN dropout, then NaN/inf → no return). Frames that are not a
  replan call go to ``planner.observe`` with the body's simulated state.
- **Replan ticks** every 1/replan_rate s. At a tick t the planner gets the image just taken and a
  :class:`~e2eplan.sim.planners.base.VehicleState` for the moment t + L̂ its plan will take over:
  position, velocity and acceleration the *current reference* predicts at t + L̂, the planning
  frame's yaw :func:`e2eplan.frames.heading_of` (predicted velocity, goal − predicted position) —
  the expert's rule on the predicted state — and the flatness attitude of that state; the image's
  pose (``camera_position``/``camera_quaternion``) is the body's simulated pose at t (known
  localisation). The vehicle keeps tracking the current reference during the call; the result
  takes over L after the tick (``sim.latency``, or ``fly(..., latency=, latency_ms=)``):

  - ``none``: L̂ = L = 0 — the result takes over at its tick (simulated time stands still during
    the call);
  - ``fixed``: L̂ = L = ``latency_ms`` rounded up to a physics step — deterministic rollouts;
  - ``measured``: L = the call's wall-clock time (timed around ``planner.plan``) rounded up to a
    physics step; L̂ = the previous call's L (``latency_ms`` for the first call). The plan, made
    for t + L̂, is tracked from t + L on (from its start state while t + L < t + L̂).

  A tick that comes while a result is pending is skipped (the planner is busy; the frame goes to
  ``observe``), so a planner slower than the replan period replans as fast as it can.
- **Takeover** of a result at time t_s: an ok plan is flown ('new'). Otherwise the current
  trajectory is kept ('keep') only when the planner verifies it to its end
  (``planner.safe_until(traj, t_s) >= traj.t_end``), and a brake that is still verified to its end
  is continued ('brake', brake 'continue'). Else the vehicle brakes ('brake'): a minimum-jerk stop
  along the current trajectory's path to rest no later than its last verified point
  (:func:`e2eplan.sim.brake.brake_along`, sized by ``brake_acc``, at most ``common.limits.a_max``,
  within ``brake_path_tol`` of the path), or the straight stop when the verified part is too short
  (brake 'straight'). An unverified old plan is never flown. Replanning goes on while braking and
  stopped; slow references turn the commanded yaw (and so the camera) towards the goal
  (:mod:`e2eplan.sim.tracker`), and once no plan has been ok for ``sim.look_after`` s, by turns
  ±``sim.look_around_deg``, ±2× … away from it (:func:`look_direction`): what blocks the view ahead
  may be passed on another side the camera has not seen. The calls plan in that heading too.
- The controller runs at ``control_rate`` on the newest reference: position … jerk of the tracked
  trajectory at the current time (held at its end); the yaw command is :class:`~e2eplan.sim.tracker.Tracker`'s.
- Recorded per call (``Rollout.plan_*``): the tick, the simulated and the wall-clock latency, the
  predicted state's time, the takeover time, the action, the failure reason, the brake and its
  deviation from the path, and ``safe_until`` of a failed call's takeover.

Pure in its inputs: the same world, planner (reset here), seed and settings give the same rollout
with ``none`` or ``fixed`` latency (wall-clock latencies aside). One PyBullet DIRECT client and one
renderer per episode, both closed on return; no global state — safe to run episodes in parallel
processes.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from e2eplan.episodes import edge_endpoints
from e2eplan.expert.config import RecordExpertsConfig
from e2eplan.expert.grid import free_threshold
from e2eplan.expert.planner import ExpertPlannerSettings
from e2eplan.frames import flatness_quaternion, heading_of, yaw_quaternion
from e2eplan.geometry import World
from e2eplan.render.camera import Camera, augment_depth
from e2eplan.sim.brake import brake_along, hover_trajectory, stopping_trajectory  # noqa: F401  (re-exported)
from e2eplan.sim.config import Latency, SimConfig
from e2eplan.sim.planners.base import (
    LoopPlanner,
    ReplanOutcome,
    Trajectory,
    VehicleState,
)
from e2eplan.sim.rollout import ACTIONS, BRAKES, END_REASONS, Rollout  # noqa: F401  (re-exported)
from e2eplan.sim.tracker import Tracker, TrackResult, track  # noqa: F401  (re-exported)

CLEARANCE_TOL = 0.002
"""The recorded min_clearance is exact to this (m); contacts are exact."""

@dataclass(frozen=True)
class FlySettings:
    """Everything an episode needs besides the world, the planner and the seed (picklable)."""

    sim: SimConfig
    """The ``sim`` section."""
    camera: Camera
    """``common.camera``."""
    planner: ExpertPlannerSettings
    """The ``common`` values (limits, ρ, N, λ, drone radius, horizon)."""
    endpoints: RecordExpertsConfig
    """``record_experts``: where episodes start and end (edge_offset, start_height) and the grid's
    clearance from ground and ceiling."""


def fly_settings(params) -> FlySettings:
    """The settings of an episode from the resolved :class:`e2eplan.config.Params`."""
    from e2eplan.expert.stage import settings_of

    return FlySettings(sim=params.sim, camera=params.common.camera, planner=settings_of(params),
                       endpoints=params.record_experts)


def episode_rng(base_seed: int, seed: int, stream: int) -> np.random.Generator:
    """Generator ``stream`` of episode ``seed`` (0: endpoints, 1: camera noise)."""
    return np.random.default_rng(np.random.SeedSequence([int(base_seed), int(seed), int(stream)]))


def endpoints(world: World, seed: int, settings: FlySettings) -> tuple[np.ndarray, np.ndarray]:
    """Start and goal (3,) of episode ``seed``: the expert's rule (a random edge, the opposite edge)."""
    e, st = settings.endpoints, settings.planner
    threshold = free_threshold(st.drone_radius, e.resolution, e.grid_margin)  # the expert grid's
    return edge_endpoints(world.size, e.edge_offset, e.start_height, threshold, e.resolution,
                          episode_rng(settings.sim.seed, seed, 0))


def latency_steps(ms: float, physics_rate: float) -> int:
    """Physics steps of a latency (ms), rounded up: a result takes over at a physics step."""
    return int(math.ceil(float(ms) * 1e-3 * physics_rate - 1e-9)) if ms > 0 else 0


def resolve_latency(sim: SimConfig, latency: str | Latency | None = None, latency_ms: float | None = None) -> tuple[Latency, float]:
    """(mode, fixed ms) of an episode: the arguments of :func:`fly`, else ``sim.latency``/``latency_ms``."""
    value = sim.latency if latency is None else latency
    try:
        mode = Latency(value)
    except ValueError:
        raise ValueError(f"latency must be one of {', '.join(x.value for x in Latency)}, got {value!r}") from None
    ms = float(sim.latency_ms if latency_ms is None else latency_ms)
    if not (math.isfinite(ms) and 0.0 <= ms <= 1e4):
        raise ValueError(f"latency_ms must be in [0, 10000] ms, got {ms!r}")
    return mode, ms


def look_direction(to_goal: np.ndarray, stuck_s: float, sim) -> np.ndarray:
    """The heading fallback (3,) of a slow vehicle: ``to_goal`` (goal − position, world), turned about
    z by k·``sim.look_around_deg`` once no plan has been ok for ``stuck_s`` ≥ ``sim.look_after`` s,
    k = +1, −1, +2, −2, … each held ``sim.look_hold`` s (cycling through ±180°)."""
    d = np.asarray(to_goal, dtype=np.float64)
    step = math.radians(float(sim.look_around_deg))
    if step <= 0.0 or stuck_s < sim.look_after:
        return d
    n_max = max(int(math.pi // step), 1)
    i = int((stuck_s - sim.look_after) // sim.look_hold) % (2 * n_max)
    angle = (i // 2 + 1) * step * (1.0 if i % 2 == 0 else -1.0)
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * d[0] - s * d[1], s * d[0] + c * d[1], d[2]])


def predicted_state(traj: Trajectory, t_state: float, goal: np.ndarray, camera_position: np.ndarray,
                    camera_quaternion: np.ndarray, direction: np.ndarray | None = None) -> VehicleState:
    """The state ``traj`` (the current reference) predicts at ``t_state``, with the pose the depth
    image was taken at: position, velocity, acceleration of the reference; the planning frame's yaw
    heading_of(velocity, direction) (default direction goal − position); the flatness attitude of
    that acceleration and yaw."""
    p, v, a = traj.derivatives(t_state, 3)
    yaw = heading_of(v, np.asarray(goal, dtype=np.float64) - p if direction is None else direction)
    return VehicleState(time=float(t_state), position=p, velocity=v, acceleration=a, quaternion=flatness_quaternion(a, yaw),
                        yaw=yaw, camera_position=np.array(camera_position, dtype=np.float64),
                        camera_quaternion=np.array(camera_quaternion, dtype=np.float64))


@dataclass(frozen=True)
class Takeover:
    """What the loop does with a result at its takeover (see the module docstring)."""

    trajectory: Trajectory
    """The reference flown from now."""
    braking: bool
    """It is a brake."""
    action: str
    """One of :data:`~e2eplan.sim.rollout.ACTIONS` (not 'pending')."""
    brake: str = ""
    """One of :data:`~e2eplan.sim.rollout.BRAKES`."""
    deviation: float = math.nan
    """A new brake's largest distance from the path (m)."""
    safe_until: float = math.nan
    """``planner.safe_until`` of the current trajectory (failed calls)."""


def take_over(out: ReplanOutcome, traj: Trajectory, braking: bool, t: float, planner: LoopPlanner, sim: SimConfig,
              acc_max: float) -> Takeover:
    """The reference after the result ``out`` takes over at time t from ``traj`` (``braking``: a brake)."""
    if out.ok and out.trajectory is not None:
        return Takeover(out.trajectory, False, "new")
    check = getattr(planner, "safe_until", None)  # a planner of the older protocol has trajectory_safe only
    until = float(check(traj, t)) if check is not None else (traj.t_end if planner.trajectory_safe(traj, t) else t)
    if until >= traj.t_end:
        return Takeover(traj, True, "brake", "continue", safe_until=until) if braking else \
            Takeover(traj, False, "keep", safe_until=until)
    b = brake_along(traj, t, until, sim.brake_acc, acc_max, sim.brake_path_tol)
    return Takeover(b.trajectory, True, "brake", b.kind, b.deviation, until)


@dataclass
class _Pending:
    """A call whose result has not taken over yet."""

    row: int
    step: int
    """Physics step of the takeover."""
    outcome: ReplanOutcome


class _PlanLog:
    """The rollout's per-call rows (one per plan call; skipped ticks have none)."""

    FLOAT = ("time", "latency", "used", "state_time", "objective", "takeover", "deviation", "safe_until")

    def __init__(self, parts: tuple[str, ...], pieces: int) -> None:
        self.rows: dict[str, list] = {k: [] for k in (*self.FLOAT, "ok", "reason", "action", "brake", "coeffs", "durations")}
        self.parts: dict[str, list[float]] = {p: [] for p in parts}
        self.N = int(pieces)

    def add(self, t: float, out: ReplanOutcome, used_ms: float, state_time: float) -> int:
        r, N = self.rows, self.N
        ok_traj = out.trajectory if out.ok and out.trajectory is not None and out.trajectory.durations.shape[0] == N else None
        for key, value in (("time", t), ("latency", float(out.latency_ms.get("total", 0.0))), ("used", used_ms),
                           ("state_time", state_time), ("objective", float(out.objective) if out.ok else math.nan),
                           ("ok", bool(out.ok)), ("reason", "" if out.ok else str(out.reason or "failed")),
                           ("action", "pending"), ("takeover", math.nan), ("brake", ""), ("deviation", math.nan),
                           ("safe_until", math.nan),
                           ("coeffs", ok_traj.coeffs if ok_traj is not None else np.zeros((N, 6, 3))),
                           ("durations", ok_traj.durations if ok_traj is not None else np.zeros(N))):
            r[key].append(value)
        for part in self.parts:
            self.parts[part].append(float(out.latency_ms.get(part, 0.0)))
        return len(r["time"]) - 1

    def took_over(self, row: int, t: float, to: Takeover) -> None:
        r = self.rows
        r["takeover"][row], r["action"][row], r["brake"][row] = float(t), to.action, to.brake
        r["deviation"][row], r["safe_until"][row] = float(to.deviation), float(to.safe_until)

    def fields(self) -> dict:
        r, P, N = self.rows, len(self.rows["time"]), self.N

        def f(key):
            return np.asarray(r[key], dtype=np.float64).reshape(P)

        return dict(plan_time=f("time"), plan_latency_ms=f("latency"), plan_objective=f("objective"),
                    plan_parts_ms={p: np.asarray(v, dtype=np.float64).reshape(P) for p, v in self.parts.items()},
                    plan_ok=np.asarray(r["ok"], dtype=bool).reshape(P), plan_reason=list(r["reason"]),
                    plan_action=list(r["action"]), plan_coeffs=np.asarray(r["coeffs"], dtype=np.float64).reshape(P, N, 6, 3),
                    plan_durations=np.asarray(r["durations"], dtype=np.float64).reshape(P, N),
                    plan_latency_used_ms=f("used"), plan_state_time=f("state_time"), plan_takeover=f("takeover"),
                    plan_brake=list(r["brake"]), plan_brake_deviation=f("deviation"), plan_safe_until=f("safe_until"))


def fly(world: World, planner: LoopPlanner, seed: int, settings: FlySettings, *, world_name: str = "",
        latency: str | Latency | None = None, latency_ms: float | None = None) -> Rollout:
    """Fly one episode (see the module docstring); ``latency`` / ``latency_ms`` override
    ``settings.sim.latency`` / ``latency_ms`` (the bench's calibrated figure per planner)."""
    from e2eplan.geometry import signed_distance
    from e2eplan.render import make_renderer
    from e2eplan.sim.quadrotor import Quadrotor

    sim, cam = settings.sim, settings.camera
    mode, fixed_ms = resolve_latency(sim, latency, latency_ms)
    qp = sim.quadrotor
    start, goal = endpoints(world, seed, settings)
    noise_rng = episode_rng(sim.seed, seed, 1)
    dt = 1.0 / sim.physics_rate
    n_ctrl, n_cam, n_log = sim.steps_per(sim.control_rate), sim.steps_per(sim.camera.rate), sim.steps_per(sim.log_rate)
    n_plan = sim.steps_per(sim.replan_rate)
    max_steps = int(round(sim.time_limit * sim.physics_rate))
    acc_max = float(settings.planner.limits.a_max)
    wall = {"physics": 0.0, "control": 0.0, "render": 0.0, "plan": 0.0, "contact": 0.0}
    n_pred = 0 if mode is Latency.NONE else latency_steps(fixed_ms, sim.physics_rate)

    yaw = heading_of(np.zeros(3), goal - start)
    traj = hover_trajectory(start, 0.0, sim.time_limit)
    braking = False
    last_ok = 0.0
    pending: _Pending | None = None
    log: dict[str, list] = {k: [] for k in ("time", "position", "velocity", "quaternion", "reference")}
    plans = _PlanLog(tuple(getattr(planner, "parts", ())), settings.planner.pieces)
    min_clear = math.inf
    d_last, p_last = math.inf, None
    end_reason, steps = "timeout", 0
    rotors = None

    def apply(call: _Pending, t: float, traj: Trajectory, braking: bool, last_ok: float):
        """A result's takeover at t → (reference, braking, tick of the last ok call); recorded."""
        to = take_over(call.outcome, traj, braking, t, planner, sim, acc_max)
        plans.took_over(call.row, t, to)
        return to.trajectory, to.braking, (plans.rows["time"][call.row] if to.action == "new" else last_ok)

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
            # ---- camera, planner, takeover
            t0 = time.perf_counter()
            if pending is not None and k >= pending.step:
                traj, braking, last_ok = apply(pending, t, traj, braking, last_ok)
                pending = None
            if k % n_cam == 0:
                t1 = time.perf_counter()
                depth = renderer.render(p, state.quaternion)
                if sim.camera.noise_std > 0 or sim.camera.dropout > 0:
                    depth = augment_depth(depth, cam, noise_rng, sim.camera.noise_std, sim.camera.dropout)
                wall["render"] += time.perf_counter() - t1
                t0 += time.perf_counter() - t1
                if k % n_plan == 0 and pending is None:
                    t_pred = t + n_pred * dt
                    look = look_direction(goal - traj.at(t_pred), t - last_ok, sim)
                    vstate = predicted_state(traj, t_pred, goal, p, state.quaternion, look)
                    t1 = time.perf_counter()
                    out = planner.plan(depth, vstate, goal)
                    call_s = time.perf_counter() - t1
                    n_used = {Latency.NONE: 0, Latency.FIXED: n_pred}.get(mode)
                    if n_used is None:  # measured: this call's time; the next call predicts with it
                        n_used = latency_steps(1e3 * call_s, sim.physics_rate)
                    row = plans.add(t, out, 1e3 * n_used * dt, vstate.time)
                    if mode is Latency.MEASURED:
                        n_pred = n_used
                    pending = _Pending(row, k + n_used, out)
                    if n_used == 0:
                        traj, braking, last_ok = apply(pending, t, traj, braking, last_ok)
                        pending = None
                else:
                    planner.observe(depth, VehicleState(time=t, position=p, velocity=state.velocity,
                                                        acceleration=traj.at(t, 2), quaternion=state.quaternion,
                                                        yaw=heading_of(state.velocity, look_direction(goal - p, t - last_ok, sim))))
            wall["plan"] += time.perf_counter() - t0
            if k % n_plan == 0 and t - last_ok >= sim.stall_time:
                end_reason = "stalled"
                break
            # ---- control
            if k % n_ctrl == 0:
                t0 = time.perf_counter()
                rotors, _ = tracker(t, state, traj, look_direction(goal - p, t - last_ok, sim))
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
    return Rollout(
        time=arr("time", (K,)), position=arr("position", (K, 3)), velocity=arr("velocity", (K, 3)),
        quaternion=arr("quaternion", (K, 4)), reference=arr("reference", (K, 3)), **plans.fields(),
        world=world_name, planner=str(getattr(planner, "name", type(planner).__name__)), seed=int(seed),
        start=start, goal=goal, reached=end_reason == "reached", collided=end_reason == "collision",
        flight_time=float(steps * dt), min_clearance=float(min_clear), end_reason=end_reason, physics_steps=steps,
        wall_s=wall, latency=mode.value, latency_ms=0.0 if mode is Latency.NONE else fixed_ms,
    )
