"""Why an episode failed: the cause of each contact or near miss, and of each timeout or stall.

**Contacts and near misses** (:func:`attribute`). The event is the last logged sample for a
contact, the logged sample of least clearance for a near miss (an episode without contact whose
minimum clearance is below ``bench.near_miss``, by default the planners' margin
``common.drone_radius``). At the event's time t the loop was flying the plan row j that took over
last (takeover = the call's tick + its latency L in the loop: 0 for ``sim.latency = none``, the
fixed figure, or the call's wall-clock time for ``measured``). The first rule that holds names it:

- ``late``: no plan had taken over yet, or (``sim.latency = none`` only, where the simulation
  hides it) the plan took longer than one replanning period to compute;
- ``gate``: the vehicle was braking because the learned planner's run-time gate rejected every
  candidate (the row that began the brake has reason 'gate');
- ``brake``: the vehicle was braking after another failure (not converged, invalid state, no
  path …);
- ``kept``: a replan had failed and the vehicle flew on the previous trajectory;
- otherwise the tracked reference's clearance at t decides: at least ``common.drone_radius`` →
  ``tracking`` (the plan kept its margin, the body did not follow it); below it the plan was at
  fault: for a learned planner ``left_cubes`` when the reference lay outside all of the plan's
  cubes by more than ``bench.leave_tol``, else ``unsafe_cubes`` (the network's cubes let it near an
  obstacle); for the classical planner (whose corridor is not recorded) ``unsafe_plan``.

**Timeouts and stalls** (:func:`attribute_end`), over the episode's last ``window`` seconds (the
loop's ``stall_time``), first rule that holds:

- ``stuck_gate`` / ``stuck_braking``: at least half of the window's replans failed (the vehicle
  braked, held its stop or flew out a kept plan), or the loop ended the episode as stalled;
  ``stuck_gate`` when most of those failures were the gate's rejections;
- ``circling``: it came within ``near`` (the planning horizon: the goal was the local goal) of the
  goal and then flew more than twice that distance without arriving;
- ``stopped``: its mean speed in the window was below ``STOP_SPEED`` while plans succeeded (it hovered);
- ``slow``: it was still closing in (the distance to the goal fell by more than 1 m over the
  window) when time ran out;
- ``lost``: it moved but did not close in on the goal.
"""

from __future__ import annotations

import numpy as np

from e2eplan.frames import world_to_planning
from e2eplan.geometry import World, signed_distance
from e2eplan.sim.loop import Rollout

CAUSES = ("unsafe_cubes", "left_cubes", "unsafe_plan", "tracking", "gate", "brake", "kept", "late")
"""Which part failed at a contact or near miss."""

END_CAUSES = ("stuck_gate", "stuck_braking", "circling", "stopped", "slow", "lost")
"""Why a timeout or stall did not reach the goal."""

STOP_SPEED = 0.3
"""m/s: below this mean speed over the window the vehicle counts as stopped."""


def takeover_times(r: Rollout, latency: str, fixed_ms: float) -> np.ndarray:
    """(P,) simulated time at which each call's outcome (a new plan, a kept one or a brake) took
    over (NaN: never, the episode ended first): the loop's record ``plan_takeover`` where it has
    one, else the tick plus the latency L the loop applied (see the module docstring)."""
    rec = getattr(r, "plan_takeover", None)
    if rec is not None and (np.isfinite(rec).any() or "pending" in r.plan_action):
        return np.asarray(rec, dtype=np.float64).copy()
    t = np.asarray(r.plan_time, dtype=np.float64)
    if latency == "fixed":
        return t + 1e-3 * float(fixed_ms)
    if latency == "measured":
        return t + 1e-3 * np.asarray(r.plan_latency_ms, dtype=np.float64)
    return t.copy()


def _brake_reason(r: Rollout, j: int) -> str:
    """The failure reason of the row that began the brake row j belongs to."""
    i = j
    while i > 0 and r.plan_action[i - 1] == "brake":
        i -= 1
    return str(r.plan_reason[i])


def attribute(world: World, r: Rollout, calls: dict[str, np.ndarray], *, margin: float, near_miss: float,
              replan_period_ms: float, leave_tol: float, latency: str = "none",
              fixed_ms: float = 0.0) -> tuple[str, float, str]:
    """(event, time, cause) of an episode (see the module docstring); ('', nan, '') without event."""
    if r.position.shape[0] == 0:
        return ("contact", 0.0, "late") if r.collided else ("", float("nan"), "")
    if r.collided:
        event, k = "contact", r.position.shape[0] - 1
    elif r.min_clearance < near_miss:
        event = "near_miss"
        k = int(np.argmin(signed_distance(world, r.position, bounds=True)))
    else:
        return "", float("nan"), ""
    t = float(r.time[k])
    rows = np.flatnonzero(takeover_times(r, latency, fixed_ms) <= t + 1e-9)
    if rows.size == 0:
        return event, t, "late"
    j = int(rows[-1])
    action = r.plan_action[j]
    if action == "brake":
        return event, t, "gate" if _brake_reason(r, j) == "gate" else "brake"
    if action != "new":
        return event, t, "kept"
    if latency == "none" and r.plan_latency_ms[j] > replan_period_ms:
        return event, t, "late"
    ref = r.reference[k]
    if float(signed_distance(world, ref[None], bounds=True)[0]) >= margin:
        return event, t, "tracking"
    if not calls:
        return event, t, "unsafe_plan"
    p_plan = world_to_planning(ref[None], calls["frame_position"][j], calls["frame_yaw"][j])[0]
    excess = np.max(np.abs(p_plan[None] - calls["cube_center"][j]), axis=-1) - calls["cube_half"][j]
    return event, t, "left_cubes" if float(excess.min()) > leave_tol else "unsafe_cubes"


def attribute_end(r: Rollout, *, window: float, near: float) -> str:
    """The cause (one of :data:`END_CAUSES`) of a timeout or stall; '' for any other ending."""
    if r.end_reason not in ("timeout", "stalled") or r.reached or r.collided:
        return ""
    t_end = float(r.time[-1]) if r.time.size else 0.0
    t0 = t_end - float(window)
    rows = np.flatnonzero(np.asarray(r.plan_time) >= t0)
    failed = [str(r.plan_reason[j]) for j in rows if not r.plan_ok[j]]
    if r.end_reason == "stalled" or (rows.size and len(failed) >= 0.5 * rows.size):
        return "stuck_gate" if failed and failed.count("gate") > 0.5 * len(failed) else "stuck_braking"
    if r.position.shape[0] < 2:
        return "stopped"
    dist = np.linalg.norm(r.position - np.asarray(r.goal)[None], axis=1)
    inside = np.flatnonzero(dist < near)
    if inside.size:
        step = np.linalg.norm(np.diff(r.position[inside[0]:], axis=0), axis=1)
        if float(step.sum()) > 2.0 * near:
            return "circling"
    w = np.flatnonzero(r.time >= t0)
    w = w if w.size >= 2 else np.arange(max(0, r.time.size - 2), r.time.size)
    span = float(r.time[w[-1]] - r.time[w[0]])
    path = float(np.linalg.norm(np.diff(r.position[w], axis=0), axis=1).sum())
    if span <= 0 or path / span < STOP_SPEED:
        return "stopped"
    if dist[w[0]] - dist[w[-1]] > 1.0:
        return "slow"
    return "lost"
