"""Every figure of metrics.json, from predictions.h5 and rollouts.h5 alone (DESIGN §9).

Definitions (shares are fractions in [0, 1]):

- ablation, per model: ``safety_ratio`` = share of test samples whose Nλ cubes are all safe;
  ``energy`` = mean ∫‖jerk‖² dt over the samples whose optimisation converged (``converged``
  share given beside it); ``energy_common`` = the same over the samples both models converged on
  (a like-for-like comparison); ``objective`` = mean energy + ρΣT there.
- closed loop, per planner, over its main episodes (not the speed sweep's): ``success_rate``
  (reached the goal), ``collision_rate`` (body contact), ``near_miss_rate``; ``flight_time_s`` and
  ``mean_speed`` (path length / flight time) averaged over the successful episodes (NaN → null
  when none); ``min_clearance_m`` (mean and least over episodes); ``objective`` energy + ρΣT of
  each successful replan (mean, std); ``latency_ms`` of every replan, depth in → trajectory out
  (mean, std, p50, p95) and ``latency_parts_ms`` per part (mean, p50, p95); ``causes``: share of
  the contacts and near misses attributed to each part (:data:`e2eplan.bench.io.CAUSES`);
  learned planners: ``replans_leaving_cubes`` = share of successful replans with a constraint
  point more than ``leave_tol`` outside its cube (∞-norm).
  ``timeout_rate`` and ``stall_rate`` beside them; ``ci95``: the Wilson 95 % interval [lo, hi] of
  every rate (success, collision, near miss, timeout, stall, replans ok, gate rejections, brakes)
  and ``counts`` (k of n) behind each; ``end_causes``: share of the timeouts and stalls attributed
  to each cause (:data:`e2eplan.bench.io.END_CAUSES`), with ``causes_count`` / ``end_causes_count``
  and the shares' intervals ``causes_ci95`` / ``end_causes_ci95`` beside them; ``failures``: every unsuccessful episode under one label (its contact's cause,
  or its timeout's, or 'other'); ``plan_actions`` and ``plan_reasons``: counts of what the loop did
  at each replan and why calls failed; ``gate_rejection_rate`` (share of replans whose reason is
  'gate'), ``brake_rate`` (share of replans that braked); ``latency_mode`` and ``latency_fixed_ms``
  (how latency entered the loop; the fixed figure per planner), ``latency_flight_over_fixed`` (the
  in-flight p50 over the fixed figure: how well the calibration predicted the flights); ``rho``; ``max_speed_mps`` (mean
  over episodes of the largest speed) and ``open_speed_mps`` (mean speed on open stretches).
- ``speed_sweep``: per sweep planner and speed limit, on the sweep's seeds (at the main speed limit
  and ρ, the main episodes of those seeds): ``success_rate``, ``episodes``, ``ci95``,
  ``collision_rate``, ``rho``, ``mean_speed`` (mean over all its episodes of path length / flight
  time), ``max_speed`` (the largest logged speed of any), ``open_speed`` (mean speed on open
  stretches) and ``open_speed_ratio`` (open_speed / limit; the sweep point binds when ≥ 0.6).
- ``latency_ratio_classical_over_learned``: mean classical latency / mean learned latency.
- ``latency_calibration``: per planner, the calibrated fixed latency (p50) and its sample
  (:mod:`e2eplan.bench.calibrate`), as rollouts.h5 records it.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from e2eplan.bench.io import CAUSES, END_CAUSES, GATED_MODELS, MODELS, Episode, Predictions, present_models
from e2eplan.frames import world_to_planning
from e2eplan.traj.poly import piece_fractions, sample_pieces


def _f(x) -> float | None:
    """A JSON number (None for NaN or inf)."""
    x = float(x)
    return x if math.isfinite(x) else None


def _mean(a) -> float | None:
    a = np.asarray(a, dtype=np.float64)
    return _f(a.mean()) if a.size else None


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a share k/n ((0, 1) when n = 0)."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


def _single(values) -> float | None:
    """The one value all of ``values`` share (None when empty or mixed)."""
    u = sorted(set(float(v) for v in values))
    return _f(u[0]) if len(u) == 1 else None


def ci95(k: int, n: int) -> list[float] | None:
    """[lo, hi] Wilson interval as a JSON list (None when n = 0)."""
    return list(wilson(int(k), int(n))) if n else None


def stats(a) -> dict[str, float | None]:
    """mean, std (population), p50, p95 of a sample (None when empty)."""
    a = np.asarray(a, dtype=np.float64)
    if not a.size:
        return {"mean": None, "std": None, "p50": None, "p95": None}
    return {"mean": _f(a.mean()), "std": _f(a.std()), "p50": _f(np.percentile(a, 50)), "p95": _f(np.percentile(a, 95))}


# ----------------------------------------------------------------------------- ablation


def ablation_metrics(pred: Predictions) -> dict:
    out = {}
    for m in present_models(pred.models):
        pair = ("imitation", "joint") if m in MODELS else GATED_MODELS
        both = pred.models[pair[0]].converged & pred.models[pair[1]].converged
        p = pred.models[m]
        S = int(p.safe.shape[0])
        out[m] = {"safety_ratio": _f(p.safe.mean()) if S else None,
                  "ci95": {"safety_ratio": ci95(int(p.safe.sum()), S), "converged": ci95(int(p.converged.sum()), S)},
                  "energy": _mean(p.energy[p.converged]),
                  "samples": S,
                  "converged": _f(p.converged.mean()) if S else None,
                  "energy_common": _mean(p.energy[both]),
                  "objective": _mean(p.objective[p.converged]),
                  "common_samples": int(both.sum())}
    return out


# ----------------------------------------------------------------------------- closed loop


def constraint_points(coeffs: np.ndarray, durations: np.ndarray, lam: int) -> np.ndarray:
    """(Nλ, 3) the trajectory's constraint points at t = (j/λ)·T_i, j = 1..λ, piece after piece."""
    return sample_pieces(coeffs, durations, piece_fractions(lam)).reshape(-1, 3)


def leaving_cubes(ep: Episode, tol: float) -> np.ndarray:
    """(P_ok,) bool for each successful replan of a learned episode: a constraint point lies more than
    ``tol`` (m, ∞-norm) outside its cube (world coefficients → the call's planning frame)."""
    r, c = ep.rollout, ep.calls
    rows = np.flatnonzero(r.plan_ok)
    if not rows.size or "cube_center" not in c:
        return np.zeros(0, bool)
    n_pts, N = c["cube_center"].shape[1], r.plan_coeffs.shape[1]
    lam = n_pts // N
    out = np.zeros(rows.size, bool)
    for i, j in enumerate(rows):
        pts = constraint_points(r.plan_coeffs[j], r.plan_durations[j], lam)
        p_plan = world_to_planning(pts, c["frame_position"][j], c["frame_yaw"][j])
        excess = np.max(np.abs(p_plan - c["cube_center"][j]), axis=-1) - c["cube_half"][j]
        out[i] = bool(excess.max() > tol)
    return out


def _failure_label(e: Episode) -> str:
    """One label per unsuccessful episode: its contact's cause, its timeout's or stall's, else 'other'."""
    if e.rollout.collided:
        return e.cause or "other"
    return e.end_cause or "other"


def planner_metrics(eps: list[Episode], leave_tol: float) -> dict:
    """The closed-loop metrics of one planner's episodes."""
    n = len(eps)
    reached = np.array([e.rollout.reached for e in eps], bool)
    collided = np.array([e.rollout.collided for e in eps], bool)
    near = np.array([e.event == "near_miss" for e in eps], bool)
    timeout = np.array([e.rollout.end_reason == "timeout" for e in eps], bool)
    stalled = np.array([e.rollout.end_reason == "stalled" for e in eps], bool)
    lat = np.concatenate([e.rollout.plan_latency_ms for e in eps]) if eps else np.zeros(0)
    ok = np.concatenate([e.rollout.plan_ok for e in eps]) if eps else np.zeros(0, bool)
    obj = np.concatenate([e.rollout.plan_objective for e in eps]) if eps else np.zeros(0)
    actions = [a for e in eps for a in e.rollout.plan_action]
    reasons = [str(x) for e in eps for x, o in zip(e.rollout.plan_reason, e.rollout.plan_ok) if not o]
    parts = sorted({p for e in eps for p in e.rollout.plan_parts_ms})
    events = [e for e in eps if e.event]
    ends = [e for e in eps if e.end_cause]
    gate = sum(r == "gate" for r in reasons)
    brake = sum(a == "brake" for a in actions)
    counts = {"success_rate": (int(reached.sum()), n), "collision_rate": (int(collided.sum()), n),
              "near_miss_rate": (int(near.sum()), n), "timeout_rate": (int(timeout.sum()), n),
              "stall_rate": (int(stalled.sum()), n), "replans_ok": (int(ok.sum()), int(ok.size)),
              "gate_rejection_rate": (gate, len(actions)), "brake_rate": (brake, len(actions))}
    fixed = sorted({e.latency_fixed_ms for e in eps if e.latency == "fixed"})
    out = {
        "episodes": n,
        "success_rate": _f(reached.mean()) if n else None,
        "collision_rate": _f(collided.mean()) if n else None,
        "near_miss_rate": _f(near.mean()) if n else None,
        "timeout_rate": _f(timeout.mean()) if n else None,
        "stall_rate": _f(stalled.mean()) if n else None,
        "ci95": {k: ci95(*kn) for k, kn in counts.items()},
        "counts": {k: {"k": kn[0], "n": kn[1]} for k, kn in counts.items()},
        "flight_time_s": _mean([e.rollout.flight_time for e in eps if e.rollout.reached]),
        "mean_speed": _mean([e.rollout.mean_speed for e in eps if e.rollout.reached]),
        "max_speed_mps": _mean([e.max_speed for e in eps if np.isfinite(e.max_speed)]),
        "open_speed_mps": _mean([e.open_speed for e in eps if np.isfinite(e.open_speed)]),
        "min_clearance_m": {"mean": _mean([e.rollout.min_clearance for e in eps]),
                            "min": _f(min(e.rollout.min_clearance for e in eps)) if eps else None},
        "objective": {k: v for k, v in stats(obj[ok]).items() if k in ("mean", "std")},
        "rho": _single([e.rho for e in eps if np.isfinite(e.rho)]),
        "latency_mode": (eps[0].latency if len({e.latency for e in eps}) == 1 else "mixed") if eps else None,
        "latency_fixed_ms": _f(fixed[0]) if len(fixed) == 1 else None,
        "latency_ms": stats(lat),
        "latency_flight_over_fixed": (_f(np.percentile(lat, 50) / fixed[0]) if lat.size and len(fixed) == 1 and fixed[0] > 0
                                      else None),
        "latency_parts_ms": {p: {k: v for k, v in stats(np.concatenate([e.rollout.plan_parts_ms[p] for e in eps if p in e.rollout.plan_parts_ms])).items() if k != "std"}
                             for p in parts},
        "replans": int(lat.size),
        "replans_ok": _f(ok.mean()) if ok.size else None,
        "gate_rejection_rate": _f(gate / len(actions)) if actions else None,
        "brake_rate": _f(brake / len(actions)) if actions else None,
        "plan_actions": {a: actions.count(a) for a in sorted(set(actions))},
        "plan_reasons": {r: reasons.count(r) for r in sorted(set(reasons))},
        "end_reasons": {k: sum(e.rollout.end_reason == k for e in eps) for k in ("reached", "collision", "stalled", "timeout")},
        "events": {"contact": int(collided.sum()), "near_miss": int(near.sum())},
        "causes": {c: (_f(sum(e.cause == c for e in events) / len(events)) if events else None) for c in CAUSES},
        "causes_count": {c: sum(e.cause == c for e in events) for c in CAUSES},
        "causes_ci95": {c: ci95(sum(e.cause == c for e in events), len(events)) for c in CAUSES},
        "end_causes": {c: (_f(sum(e.end_cause == c for e in ends) / len(ends)) if ends else None) for c in END_CAUSES},
        "end_causes_count": {c: sum(e.end_cause == c for e in ends) for c in END_CAUSES},
        "end_causes_ci95": {c: ci95(sum(e.end_cause == c for e in ends), len(ends)) for c in END_CAUSES},
        "failures": dict(sorted(Counter(_failure_label(e) for e in eps if not e.rollout.reached).items(),
                                key=lambda kv: (-kv[1], kv[0]))),
    }
    if any("cube_center" in e.calls for e in eps):
        leave = np.concatenate([leaving_cubes(e, leave_tol) for e in eps])
        out["replans_leaving_cubes"] = _f(leave.mean()) if leave.size else None
    return out


def _point(sel: list[Episode], v: float) -> dict:
    """One point of the sweep: success with its interval, speeds, the objective's ρ."""
    n, k = len(sel), sum(e.rollout.reached for e in sel)
    open_v = _mean([e.open_speed for e in sel if np.isfinite(e.open_speed)])
    top = [e.max_speed for e in sel if np.isfinite(e.max_speed)]
    rho = [e.rho for e in sel if np.isfinite(e.rho)]
    return {"success_rate": _f(k / n), "episodes": n, "ci95": ci95(k, n),
            "collision_rate": _f(sum(e.rollout.collided for e in sel) / n),
            "rho": _single(rho),
            "mean_speed": _mean([e.rollout.mean_speed for e in sel]),
            "max_speed": _f(max(top)) if top else None,
            "open_speed": open_v, "open_speed_ratio": _f(open_v / v) if open_v is not None else None}


def speed_sweep(episodes: list[Episode]) -> dict:
    """planner → {speed limit (str, m/s): {"success_rate", "episodes", "ci95", …}} (see the module docstring)."""
    out: dict[str, dict] = {}
    planners = list(dict.fromkeys(e.rollout.planner for e in episodes if e.sweep))
    for p in planners:
        sw = [e for e in episodes if e.sweep and e.rollout.planner == p]
        keys = {(e.rollout.world, e.rollout.seed) for e in sw}
        speeds = sorted({e.speed_limit for e in sw} | {e.speed_limit for e in episodes if not e.sweep and e.rollout.planner == p})
        row = {}
        for v in speeds:
            sel = [e for e in sw if e.speed_limit == v] or [e for e in episodes if not e.sweep and e.rollout.planner == p
                                                             and e.speed_limit == v and (e.rollout.world, e.rollout.seed) in keys]
            if sel:
                row[f"{v:g}"] = _point(sel, float(v))
        out[p] = row
    return out


def closed_loop_metrics(episodes: list[Episode], leave_tol: float) -> dict:
    main = [e for e in episodes if not e.sweep]
    planners = list(dict.fromkeys(e.rollout.planner for e in main))
    return {p: planner_metrics([e for e in main if e.rollout.planner == p], leave_tol) for p in planners}


def all_metrics(pred: Predictions, episodes: list[Episode], leave_tol: float, latency_calibration: dict | None = None) -> dict:
    """The whole metrics.json."""
    cl = closed_loop_metrics(episodes, leave_tol)
    ratio = None
    if "classical" in cl and "learned" in cl:
        a, b = cl["classical"]["latency_ms"]["mean"], cl["learned"]["latency_ms"]["mean"]
        ratio = _f(a / b) if a is not None and b else None
    return {"ablation": ablation_metrics(pred), "closed_loop": cl, "speed_sweep": speed_sweep(episodes),
            "latency_ratio_classical_over_learned": ratio, "latency_calibration": dict(latency_calibration or {})}
