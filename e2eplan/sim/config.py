"""Configuration of closed-loop flight (section ``sim``): vehicle, controller, camera, rates, the
classical planner's map, and the episode (DESIGN §9, §12 ``e2eplan fly``).

Pure dataclasses (imported by :mod:`e2eplan.config`); nothing here imports PyBullet or Open3D.
Rates are in Hz and must divide each other as gym-pybullet-drones' BaseAviary requires: the
physics rate is an integer multiple of the control, camera and logging rates, and the camera
rate an integer multiple of the replanning rate (:meth:`SimConfig.validate`).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from e2eplan.fields import param


class PlannerKind(str, enum.Enum):
    """Which planner ``e2eplan fly --planner`` flies (parses straight from the flag)."""

    CLASSICAL = "classical"
    """Occupancy map fused from the depth images, then the expert's search, corridor and MINCO."""
    LEARNED = "learned"
    """The joint (w/ Opt.) model (wired by the bench issue)."""
    LEARNED_NOOPT = "learned-noopt"
    """The imitation (w/o Opt.) model (wired by the bench issue)."""


PLANNERS = tuple(k.value for k in PlannerKind)
"""The planner names, for checks that must not import the planners (the bench's config)."""


class Latency(str, enum.Enum):
    """How a plan call's latency enters the closed loop (``sim.latency``, ``e2eplan fly --latency``;
    DESIGN §9). The rule of each is in :mod:`e2eplan.sim.loop`."""

    NONE = "none"
    """L = 0: a plan takes over at the tick it was asked for (simulated time stands still during the call)."""
    FIXED = "fixed"
    """L = ``sim.latency_ms`` (deterministic rollouts; the bench sets each planner's calibrated figure)."""
    MEASURED = "measured"
    """L = the call's wall-clock time (rollouts depend on the machine and its load)."""


LATENCIES = tuple(x.value for x in Latency)


@dataclass(frozen=True)
class QuadrotorParams:
    """The rigid body and its four rotors (X configuration, rotors at ±45° from body x)."""

    mass: float = param(1.0, gt=0.0, le=100.0)
    """Mass m, kg."""
    inertia: tuple[float, float, float] = (0.0082, 0.0082, 0.0149)
    """Principal moments of inertia (Jxx, Jyy, Jzz), kg·m², body axes (x forward, z up along the thrust)."""
    arm_length: float = param(0.17, gt=0.0, le=5.0)
    """Distance (m) from the centre of mass to each rotor axis."""
    rotor_thrust_max: float = param(7.0, gt=0.0, le=1000.0)
    """Largest thrust (N) of one rotor; the collective limit is 4× this (28 N ≈ 2.85 m g by
    default, above DESIGN's thrust_max 18 m/s² with room for feedback)."""
    drag_to_thrust: float = param(0.016, gt=0.0, le=1.0)
    """Rotor drag torque per unit thrust, m (yaw torque = ±drag_to_thrust · rotor thrust)."""
    motor_time_constant: float = param(0.02, ge=0.0, le=1.0)
    """Time constant (s) of each rotor's first-order thrust response to its command (0: instant)."""
    body_radius: float = param(0.15, gt=0.0, le=5.0)
    """Radius (m) of the body's sphere: a contact is the exact signed distance of the body's
    centre (ground and ceiling included) below it. The planners keep ``common.drone_radius``."""

    def validate(self) -> None:
        if len(self.inertia) != 3 or min(self.inertia) <= 0:
            raise ValueError(f"inertia must be 3 positive moments, got {list(self.inertia)}")
        a, b, c = sorted(self.inertia)
        if a + b < c:
            raise ValueError(f"inertia {list(self.inertia)} violates the triangle inequality")

    @property
    def thrust_max(self) -> float:
        """Largest collective thrust, N."""
        return 4.0 * self.rotor_thrust_max

    @property
    def torque_max(self) -> tuple[float, float, float]:
        """Largest body torques (N·m) about x, y (two rotors against two) and z, each alone."""
        lever = self.arm_length / math.sqrt(2.0)
        roll = 2.0 * lever * self.rotor_thrust_max
        return (roll, roll, 2.0 * self.drag_to_thrust * self.rotor_thrust_max)


@dataclass(frozen=True)
class ControllerGains:
    """Gains of the geometric tracking controller on SE(3) (Lee, Leok, McClamroch 2010), mass- and
    inertia-normalised: the force is m·(−kp e_p − kv e_v + …), the torque J·(−kR e_R − kw e_Ω) + ….
    With the normalisation the closed loop's natural frequencies are √kp and √kR (rad/s)."""

    kp: tuple[float, float, float] = (16.0, 16.0, 25.0)
    """Position gain per world axis, 1/s²."""
    kv: tuple[float, float, float] = (7.0, 7.0, 9.0)
    """Velocity gain per world axis, 1/s."""
    kR: tuple[float, float, float] = (900.0, 900.0, 200.0)
    """Attitude gain per body axis, 1/s² (√900 = 30 rad/s roll/pitch bandwidth)."""
    kw: tuple[float, float, float] = (54.0, 54.0, 25.0)
    """Angular-rate gain per body axis, 1/s (damping ratio 0.9 with kR)."""
    yaw_rate_max: float = param(3.0, gt=0.0, le=100.0)
    """Largest commanded yaw rate, rad/s: the commanded yaw turns towards the heading at most this fast."""

    def validate(self) -> None:
        for name in ("kp", "kv", "kR", "kw"):
            v = getattr(self, name)
            if len(v) != 3 or min(v) <= 0:
                raise ValueError(f"{name} must be 3 positive gains, got {list(v)}")


@dataclass(frozen=True)
class SimCameraConfig:
    """The depth camera on the body (intrinsics are ``common.camera``)."""

    renderer: str = param("open3d", choices=("open3d", "pybullet"))
    """Depth renderer: 'open3d' (ray casting, fast; default) or 'pybullet' (TinyRenderer)."""
    rate: float = param(10.0, gt=0.0, le=1000.0)
    """Frames per second (an integer multiple of ``replan_rate``, a divisor of ``physics_rate``)."""
    noise_std: float = param(0.0, ge=0.0, le=10.0)
    """Depth noise std (m) at 1 m, growing with depth² (as render-dataset's augmentation); 0 off."""
    dropout: float = param(0.0, ge=0.0, le=1.0)
    """Probability that a pixel returns NaN (no return); 0 off."""


@dataclass(frozen=True)
class ClassicalConfig:
    """The classical planner's map (search, corridor and MINCO take ``record_experts``' settings)."""

    resolution: float = param(0.15, ge=0.02, le=2.0)
    """Voxel edge (m) of the occupancy map (the search grid)."""
    max_range: float = param(10.0, gt=0.0, le=100.0)
    """Depth returns beyond this (m) clear free space up to it but mark nothing occupied."""
    pixel_stride: int = param(2, ge=1, le=64)
    """Fuse every pixel_stride-th pixel along u and v."""
    log_odds_hit: float = param(0.85, gt=0.0, le=10.0)
    """Log-odds added to the voxel a return falls in (once per image)."""
    log_odds_miss: float = param(0.4, gt=0.0, le=10.0)
    """Log-odds subtracted from each voxel a ray crosses before its return (once per image; a hit in
    the same image wins)."""
    log_odds_min: float = param(-2.0, le=0.0)
    """Lower clamp of the log-odds."""
    log_odds_max: float = param(3.5, ge=0.0)
    """Upper clamp of the log-odds."""
    margin: float = param(0.0, ge=0.0, le=2.0)
    """Extra clearance (m) of the inflation: a search cell is blocked when its centre is within
    drone_radius + margin + √3·resolution of an occupied voxel's centre (then every point of a free
    cell keeps drone_radius + margin from every observed surface point in that voxel), or when it
    is that close to the ground, the ceiling or the map's edge."""
    check_dt: float = param(0.05, gt=0.0, le=1.0)
    """Sampling step (s) of the map check of a trajectory (a new plan, or the kept one after a failure)."""

    def validate(self) -> None:
        if not self.log_odds_min < 0.0 < self.log_odds_max:
            raise ValueError("need log_odds_min < 0 < log_odds_max")


@dataclass(frozen=True)
class SimConfig:
    """Closed-loop flight: ``e2eplan fly`` and the benchmark's episodes."""

    physics_rate: float = param(240.0, gt=0.0, le=10000.0)
    """Physics steps per second (PyBullet DIRECT, one client per episode)."""
    control_rate: float = param(240.0, gt=0.0, le=10000.0)
    """Controller updates per second (a divisor of physics_rate)."""
    replan_rate: float = param(5.0, gt=0.0, le=1000.0)
    """Replan ticks per second (a divisor of the camera rate); a tick is skipped while the previous
    call's plan has not taken over yet (``latency``)."""
    latency: str = param("none", choices=LATENCIES)
    """How a plan call's latency L enters the loop: 'none' (L = 0), 'fixed' (L = latency_ms) or
    'measured' (L = the call's wall-clock time). The vehicle tracks the current reference during
    the call; the new plan takes over L after its tick, planned from the state the current
    reference predicts for that moment."""
    latency_ms: float = param(50.0, ge=0.0, le=10000.0)
    """The fixed latency (ms) of latency='fixed', and the first call's predicted latency of
    'measured'. The bench sets each planner's calibrated figure here."""
    log_rate: float = param(48.0, gt=0.0, le=10000.0)
    """Rows per second of the rollout's state log (a divisor of physics_rate)."""
    time_limit: float = param(60.0, gt=0.0, le=3600.0)
    """Simulated seconds after which an episode ends unreached."""
    stall_time: float = param(6.0, gt=0.0, le=3600.0)
    """An episode also ends (unreached) after this many simulated seconds without a successful plan."""
    goal_tolerance: float = param(0.5, gt=0.0, le=100.0)
    """The goal is reached when the body's centre comes within this distance (m)."""
    look_around_deg: float = param(40.0, ge=0.0, le=180.0)
    """Look around when stuck: once no plan has been ok for ``look_after`` s, the heading a slow vehicle
    turns to (and plans in) is the goal's direction turned by +1, −1, +2, −2, … times this angle in turn,
    each held ``look_hold`` s, so the camera shows the planner other ways round what blocks it (0: off)."""
    look_after: float = param(1.0, gt=0.0, le=3600.0)
    """Seconds without an ok plan before looking around."""
    look_hold: float = param(0.7, gt=0.0, le=3600.0)
    """Seconds each look-around heading is held."""
    brake_acc: float = param(4.0, gt=0.0, le=100.0)
    """Deceleration (m/s²) that sizes the brake flown when a replan fails and the current trajectory
    is not verified safe to its end: a minimum-jerk stop along its path, harder (up to
    ``common.limits.a_max``) when the verified part is shorter than this stop."""
    brake_path_tol: float = param(0.05, gt=0.0, le=1.0)
    """A brake along the path may leave the sampled path by at most this (m); otherwise (or when the
    verified part is too short to stop in at a_max) the loop flies the straight stop."""
    seed: int = param(0, ge=0)
    """Base seed: episode seed s draws from SeedSequence([seed, s])."""
    quadrotor: QuadrotorParams = field(default_factory=QuadrotorParams)
    """Vehicle."""
    controller: ControllerGains = field(default_factory=ControllerGains)
    """Tracking controller."""
    camera: SimCameraConfig = field(default_factory=SimCameraConfig)
    """Depth camera on the body."""
    classical: ClassicalConfig = field(default_factory=ClassicalConfig)
    """Classical (map-based) planner."""

    def validate(self) -> None:
        def multiple(a: float, b: float) -> bool:
            k = a / b
            return k >= 1.0 - 1e-9 and abs(k - round(k)) < 1e-9

        for name in ("control_rate", "log_rate"):
            if not multiple(self.physics_rate, getattr(self, name)):
                raise ValueError(f"physics_rate ({self.physics_rate}) must be an integer multiple of {name} ({getattr(self, name)})")
        if not multiple(self.physics_rate, self.camera.rate):
            raise ValueError(f"physics_rate ({self.physics_rate}) must be an integer multiple of camera.rate ({self.camera.rate})")
        if not multiple(self.camera.rate, self.replan_rate):
            raise ValueError(f"camera.rate ({self.camera.rate}) must be an integer multiple of replan_rate ({self.replan_rate})")

    @property
    def latency_mode(self) -> Latency:
        return Latency(self.latency)

    def steps_per(self, rate: float) -> int:
        """Physics steps per period of ``rate``."""
        return int(round(self.physics_rate / rate))
