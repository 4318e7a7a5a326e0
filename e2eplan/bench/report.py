"""report.md: both tables beside the paper's figures with Wilson 95 % intervals, the latency in the
loop, the causes of every failure, the speed sweep with its speeds, and plain statements of where
the learned planner loses (every number comes from metrics.json; sentences in
:mod:`e2eplan.bench.verdicts`)."""

from __future__ import annotations

import os
from pathlib import Path

from e2eplan.bench.io import CAUSES, END_CAUSES, Episode
from e2eplan.bench.metrics import wilson  # noqa: F401  (re-exported: the report's intervals)
from e2eplan.bench.verdicts import CAUSE_TEXT, END_CAUSE_TEXT, losses, verdicts

LATENCY_TEXT = {
    "none": "Simulated time stands still during a planning call (sim.latency = none), so latency does not change the flight.",
    "fixed": "Latency is in the loop (sim.latency = fixed): each plan takes over its planner's calibrated fixed latency "
             "after its call began, planned from the state the current reference predicts for that moment, while the "
             "vehicle tracks the current reference.",
    "measured": "Latency is in the loop (sim.latency = measured): each plan takes over its call's wall-clock time after "
                "the call began, so the rollouts depend on this machine and its load.",
}
"""How the run's ``bench.latency`` entered the flight."""
PAPER_ABLATION = {"imitation": (0.821, 7.262), "joint": (0.852, 5.285)}
"""Paper Table 1: (safety ratio, average energy) w/o Opt. and w/ Opt."""
PAPER_OBJECTIVE = {"learned": (59.90, 8.71), "classical": (61.65, 11.73)}
"""Paper Table 2: objective (mean, std), the learned planner and EGO-Planner."""
PAPER_LATENCY_MS = {"learned": (3.49, 0.73), "classical": (24.33, 16.58)}
"""Paper Table 2: processing latency (ms, mean, std); the learned one on a GPU."""
LABELS = {"imitation": "w/o Opt. (imitation)", "joint": "w/ Opt. (joint)"}


def _pct(x) -> str:
    return "–" if x is None else f"{100 * x:.1f} %"


def _num(x, fmt: str = ".3f") -> str:
    return "–" if x is None else format(x, fmt)


def _pm(d: dict | None, fmt: str = ".2f") -> str:
    if not d or d.get("mean") is None:
        return "–"
    return f"{d['mean']:{fmt}} ± {d['std']:{fmt}}" if d.get("std") is not None else f"{d['mean']:{fmt}}"


def _interval(ci) -> str:
    """'3–30 %' of a [lo, hi] share interval ('–' when None)."""
    return "–" if not ci else f"{100 * ci[0]:.0f}–{100 * ci[1]:.0f} %"


def _ci(c: dict, key: str) -> str:
    return _interval((c.get("ci95") or {}).get(key))


def _rate(c: dict, key: str) -> str:
    """'12.5 % (3–30 %)': a rate with its Wilson interval."""
    return f"{_pct(c.get(key))} ({_ci(c, key)})"


def write_report(path: str | os.PathLike, m: dict, episodes: list[Episode], params, run: dict) -> Path:
    b = params.bench
    ab, cl = m["ablation"], m["closed_loop"]
    L: list[str] = ["# e2eplan benchmark", ""]
    n_main = sum(not e.sweep for e in episodes)
    L += [f"Test worlds: {', '.join(run['test_worlds']) or '–'}; {b.episodes_per_world} seeded episodes per world and planner "
          f"(the same start, goal and camera noise for every planner), speed limit {params.common.limits.v_max:g} m/s, "
          f"top-{b.top_k} corridors per learned replan; {n_main} main episodes, {len(episodes) - n_main} sweep episodes. "
          f"Run with {run['workers']} worker process(es){' on ' + run['scheduler'] if run.get('scheduler') else ''}; "
          f"ablation {run['ablation_s']:.0f} s, latency calibration {run.get('calibration_s', 0.0):.0f} s, "
          f"closed loop {run['closed_loop_s']:.0f} s"
          + (f", load average {run['load']:.1f} at the end" if run.get("load") is not None else "") + ".", ""]
    L += ["## Where the learned planner still loses", ""]
    L += [" ".join(losses(m)) or "(no learned planner in this run)", ""]
    L += ["## Where the results differ from the paper", ""]
    L += [f"- {s}" for s in verdicts(m)] or ["- (nothing to compare)"]
    L += [""]

    # ---------------------------------------------------------------- table 1
    L += [f"## Table 1: ablation on the test split ({ab['joint']['samples']} samples)", "",
          "| model | safety ratio (95 % CI) | energy | converged (95 % CI) | energy, common samples | paper safety | paper energy |",
          "|---|---|---|---|---|---|---|"]
    for mname in ("imitation", "joint"):
        a = ab[mname]
        ps, pe = PAPER_ABLATION[mname]
        L.append(f"| {LABELS[mname]} | {_rate(a, 'safety_ratio')} | {_num(a['energy'])} | {_rate(a, 'converged')} | "
                 f"{_num(a['energy_common'])} ({a['common_samples']}) | {100 * ps:.1f} % | {pe:.3f} |")
    ei, ej = ab["imitation"]["energy_common"], ab["joint"]["energy_common"]
    ratio = f"{ej / ei:.3f}" if ei and ej is not None else "–"
    L += ["", f"Energy ratio w/ Opt. / w/o Opt. (common samples): measured {ratio}, paper {5.285 / 7.262:.3f}. "
          "Energy is ∫‖jerk‖² dt (m²/s⁵) of the trajectory optimised in the chosen cubes, averaged over the samples "
          "whose optimisation converged; the paper does not state its energy's units or horizon, so compare the "
          "ratio, not the absolute value. Safety: all Nλ cubes valid (finite, half side at least the network's floor "
          f"h_min) and clear of the obstacles inflated by the drone radius ({params.common.drone_radius:g} m), ground "
          "and ceiling included. The ablation plans each test image once, without the run-time gate.", ""]
    if all(g in ab for g in ("imitation_gate", "joint_gate")):
        L += ["With the run-time depth gate choosing among the same top-k corridors (a run-time part, not the "
              "table's definition; converged here also requires a candidate that passed the gate):", "",
              "| model + gate | safety ratio (95 % CI) | energy | converged (95 % CI) | energy, common samples |",
              "|---|---|---|---|---|"]
        for mname in ("imitation", "joint"):
            a = ab[mname + "_gate"]
            L.append(f"| {LABELS[mname]} | {_rate(a, 'safety_ratio')} | {_num(a['energy'])} | {_rate(a, 'converged')} | "
                     f"{_num(a['energy_common'])} ({a['common_samples']}) |")
        L += [""]

    # ---------------------------------------------------------------- table 2
    L += ["## Table 2: closed loop", "",
          "| planner | episodes | success (95 % CI) | contact (95 % CI) | near miss (95 % CI) | timeout (95 % CI) | "
          "stall (95 % CI) | flight time (s) | mean speed (m/s) | min clearance (m) | objective | latency (ms) | p50 | p95 | "
          "latency in the loop (ms) | paper objective | paper latency (ms) |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for p, c in cl.items():
        po = PAPER_OBJECTIVE.get(p)
        pl = PAPER_LATENCY_MS.get(p)
        loop = c.get("latency_mode") or "–"
        if loop == "fixed":
            loop = f"fixed {_num(c.get('latency_fixed_ms'), '.2f')}"
        L.append(f"| {p} | {c['episodes']} | {_rate(c, 'success_rate')} | {_rate(c, 'collision_rate')} | "
                 f"{_rate(c, 'near_miss_rate')} | {_rate(c, 'timeout_rate')} | {_rate(c, 'stall_rate')} | "
                 f"{_num(c['flight_time_s'], '.1f')} | {_num(c['mean_speed'], '.2f')} | "
                 f"{_num(c['min_clearance_m']['min'], '.2f')} | {_pm(c['objective'])} | {_pm(c['latency_ms'])} | "
                 f"{_num(c['latency_ms']['p50'], '.2f')} | {_num(c['latency_ms']['p95'], '.2f')} | {loop} | "
                 f"{f'{po[0]:.2f} ± {po[1]:.2f}' if po else '–'} | {f'{pl[0]:.2f} ± {pl[1]:.2f}' if pl else '–'} |")
    r = m.get("latency_ratio_classical_over_learned")
    L += ["", f"Latency ratio classical / learned (mean, this run): {_num(r, '.2f')}; paper (EGO-Planner / theirs) "
          f"{24.33 / 3.49:.2f}. Paper's classical column is EGO-Planner, ours the expert's search + corridor + MINCO "
          "on a voxel map fused from the same depth images; the paper's learned latency used a GPU, ours one CPU "
          "thread per episode. "
          + LATENCY_TEXT.get(b.latency, "") + " Latencies measured with several episodes in parallel include the "
          "contention. Flight time and mean speed average the successful episodes; min clearance is the least over "
          "all episodes (body centre to obstacle surface; a contact is below the body radius "
          f"{params.sim.quadrotor.body_radius:g} m). Intervals: Wilson 95 %.", ""]
    cal = m.get("latency_calibration") or {}
    if cal:
        L += ["### Latency calibration (the fixed latency each planner flies with)", "",
              "| planner | fixed latency = p50 (ms) | mean (ms) | p95 (ms) | calls | measured on |", "|---|---|---|---|---|---|"]
        for p, c in cal.items():
            L.append(f"| {p} | {_num(c.get('latency_fixed_ms'), '.2f')} | {_num(c.get('mean_ms'), '.2f')} | "
                     f"{_num(c.get('p95_ms'), '.2f')} | {c.get('calls', '–')} | {c.get('source', '–')} |")
        L += ["", "Timed in the bench's process on one torch thread after two warm-up calls (e2eplan/bench/calibrate.py): "
              "the learned planners on test-split images (their cost hardly depends on the scene), the classical planner "
              "along flights on the val worlds (its cost depends on the map it has built and the search it needs). "
              "One figure per planner serves every point of the speed sweep. In flight (the episodes' own wall-clock "
              "latencies, with " + f"{run['workers']} episode(s) in parallel) the p50 was "
              + ", ".join(f"{p} {_num(cl[p]['latency_ms']['p50'], '.2f')} ms ({_num(cl[p].get('latency_flight_over_fixed'), '.2f')}× "
                          "the fixed figure)" for p in cal if p in cl) + ".", ""]

    L += ["### Latency by part (ms: mean / p50 / p95)", "", "| planner | part | mean | p50 | p95 |", "|---|---|---|---|---|"]
    for p, c in cl.items():
        for part, s in c["latency_parts_ms"].items():
            L.append(f"| {p} | {part} | {_num(s['mean'], '.2f')} | {_num(s['p50'], '.2f')} | {_num(s['p95'], '.2f')} |")
    L += [""]

    L += ["### Where contacts and near misses come from", "",
          "Share of each planner's contacts and near misses (minimum clearance below "
          f"{params.common.drone_radius if b.near_miss < 0 else b.near_miss:g} m without contact) by the part that failed "
          "(rules in e2eplan/bench/attribution.py); counts in parentheses.", "",
          "| planner | events | " + " | ".join(CAUSE_TEXT[c] for c in CAUSES) + " | replans leaving cubes > "
          f"{100 * b.leave_tol:g} cm |", "|---|---|" + "---|" * (len(CAUSES) + 1)]
    for p, c in cl.items():
        ev = c["events"]["contact"] + c["events"]["near_miss"]
        L.append(f"| {p} | {ev} | " + " | ".join(f"{_pct(c['causes'][k])} ({c['causes_count'][k]})" if ev else "–"
                                               for k in CAUSES) + " | "
                 + (_pct(c.get("replans_leaving_cubes")) if "replans_leaving_cubes" in c else "–") + " |")
    L += ["", "### Why timeouts and stalls did not arrive", "",
          "Each episode that ran out of time or stalled, by what it was doing in its last "
          f"{params.sim.stall_time:g} s (rules in e2eplan/bench/attribution.py).", "",
          "| planner | timeouts + stalls | " + " | ".join(END_CAUSE_TEXT[c] for c in END_CAUSES) + " | replans: new / keep / brake | "
          "failed replans by reason |", "|---|---|" + "---|" * (len(END_CAUSES) + 2)]
    for p, c in cl.items():
        ends = sum(c["end_causes_count"].values())
        acts = c.get("plan_actions") or {}
        why = ", ".join(f"{k or '?'} {v}" for k, v in (c.get("plan_reasons") or {}).items()) or "–"
        L.append(f"| {p} | {ends} | " + " | ".join(str(c["end_causes_count"][k]) for k in END_CAUSES) + " | "
                 f"{acts.get('new', 0)} / {acts.get('keep', 0)} / {acts.get('brake', 0)} | {why} |")
    L += [""]

    sw = m.get("speed_sweep") or {}
    if sw:
        L += ["### Success against the speed limit", "",
              "Each point flies its own objective (time weight ρ, both planners the same) so that the limit binds: the "
              "classical planner should reach at least 60 % of the limit on open stretches (clearance above "
              f"{b.open_clearance:g} m, away from start and goal). Speeds are m/s; mean = path length / flight time "
              "averaged over the point's episodes, open = mean speed on open stretches, max = the largest logged speed.", "",
              "| planner | limit (m/s) | ρ | episodes | success (95 % CI) | contact | mean speed | open speed (share of limit) | max speed |",
              "|---|---|---|---|---|---|---|---|---|"]
        for p, row in sw.items():
            for v in sorted(row, key=float):
                c = row[v]
                share = f" ({100 * c['open_speed_ratio']:.0f} %)" if c.get("open_speed_ratio") is not None else ""
                L.append(f"| {p} | {v} | {_num(c.get('rho'), '.4g')} | {c['episodes']} | {_pct(c['success_rate'])} "
                         f"({_interval(c.get('ci95'))}) | {_pct(c.get('collision_rate'))} | "
                         f"{_num(c.get('mean_speed'), '.2f')} | {_num(c.get('open_speed'), '.2f')}{share} | {_num(c.get('max_speed'), '.2f')} |")
        L += ["", "The learned planners fly the model trained at "
              f"{params.common.limits.v_max:g} m/s with the optimiser's speed limit and ρ changed.", ""]
    L += ["Plots: paths.png (flown paths over the first test world), latency.png, speed.png. "
          "Raw results: predictions.h5 (Table 1), rollouts.h5 (every episode); metrics.json is recomputed from them.", ""]
    path = Path(path)
    tmp = path.with_name("." + path.name + ".tmp")
    tmp.write_text("\n".join(L))
    os.replace(tmp, path)
    return path
