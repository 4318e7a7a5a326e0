"""One closed-loop episode's record, :class:`Rollout` (world frame; schema ``e2eplan/rollout`` is its
file, :mod:`e2eplan.sim.io`), filled by :func:`e2eplan.sim.loop.fly`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

END_REASONS = ("reached", "collision", "stalled", "timeout")
"""Why an episode ended."""

ACTIONS = ("new", "keep", "brake", "pending")
"""What the loop did with a plan call's result at its takeover (``Rollout.plan_action``): fly the new
plan; keep the current trajectory (verified to its end); brake (a new brake, or one continued);
'pending': the episode ended before the result took over."""

BRAKES = ("", "path", "straight", "continue")
"""``Rollout.plan_brake``: no brake at this row; a new brake along the current path or the
straight fallback (:mod:`e2eplan.sim.brake`); a brake still verified to its end, continued."""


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
    """(P,) simulated time of each replan tick (a call; skipped ticks have no row)."""
    plan_latency_ms: np.ndarray
    """(P,) total wall-clock latency of each call (the planner's ``latency_ms['total']``)."""
    plan_parts_ms: dict[str, np.ndarray]
    """part → (P,) latency of that part (0 where the call did not reach it)."""
    plan_objective: np.ndarray
    """(P,) energy + ρΣT (NaN where not ok)."""
    plan_ok: np.ndarray
    """(P,) bool."""
    plan_reason: list[str]
    """(P,) failure reason ('' when ok)."""
    plan_action: list[str]
    """(P,) what the loop did with the result at its takeover: one of :data:`ACTIONS`."""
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
    plan_latency_used_ms: np.ndarray | None = None
    """(P,) the latency L (ms) the loop simulated: the result took over L after its tick ('none': 0;
    'fixed': the figure; 'measured': the call's wall-clock time; each rounded up to a physics step)."""
    plan_state_time: np.ndarray | None = None
    """(P,) simulated time of the predicted state each call planned from (tick + the predicted
    latency; equal to plan_takeover but for 'measured')."""
    plan_takeover: np.ndarray | None = None
    """(P,) simulated time each result took over (NaN: the episode ended first, action 'pending')."""
    plan_brake: list[str] | None = None
    """(P,) one of :data:`BRAKES`."""
    plan_brake_deviation: np.ndarray | None = None
    """(P,) largest distance (m) of a new brake from the sampled path it brakes along (NaN without
    a new brake): within ``sim.brake_path_tol`` for 'path'."""
    plan_safe_until: np.ndarray | None = None
    """(P,) ``planner.safe_until`` of the current trajectory at a failed result's takeover (NaN
    where the call succeeded or never took over)."""
    latency: str = "none"
    """How latency entered the loop (``sim.latency``)."""
    latency_ms: float = 0.0
    """The fixed figure (ms) of 'fixed', the first call's prediction of 'measured', 0 for 'none'."""

    def __post_init__(self) -> None:
        """Per-plan extras not given (an older file, a hand-made rollout) read as unknown: NaN / ''."""
        P = int(np.asarray(self.plan_time).shape[0])
        for name in ("plan_latency_used_ms", "plan_state_time", "plan_takeover", "plan_brake_deviation",
                     "plan_safe_until"):
            if getattr(self, name) is None:
                setattr(self, name, np.full(P, np.nan))
        if self.plan_brake is None:
            self.plan_brake = [""] * P

    @property
    def mean_speed(self) -> float:
        """Path length / flight time, m/s."""
        if self.flight_time <= 0 or self.position.shape[0] < 2:
            return 0.0
        return float(np.linalg.norm(np.diff(self.position, axis=0), axis=1).sum() / self.flight_time)
