"""report.md: both tables beside the paper's figures, the ratios, and plain statements of where
the learned planner loses (every number comes from metrics.json)."""

from __future__ import annotations

import math
import os
from pathlib import Path

from e2eplan.bench.io import CAUSES, Episode

PAPER_ABLATION = {"imitation": (0.821, 7.262), "joint": (0.852, 5.285)}
"""Paper Table 1: (safety ratio, average energy) w/o Opt. and w/ Opt."""
PAPER_OBJECTIVE = {"learned": (59.90, 8.71), "classical": (61.65, 11.73)}
"""Paper Table 2: objective (mean, std), the learned planner and EGO-Planner."""
PAPER_LATENCY_MS = {"learned": (3.49, 0.73), "classical": (24.33, 16.58)}
"""Paper Table 2: processing latency (ms, mean, std); the learned one on a GPU."""
LABELS = {"imitation": "w/o Opt. (imitation)", "joint": "w/ Opt. (joint)"}
CAUSE_TEXT = {"unsafe_cubes": "network's cubes unsafe", "left_cubes": "trajectory left its cubes",
              "unsafe_plan": "planned trajectory unsafe (classical)", "tracking": "tracking error",
              "late": "plan failed or late"}


def _pct(x) -> str:
    return "–" if x is None else f"{100 * x:.1f} %"


def _num(x, fmt: str = ".3f") -> str:
    return "–" if x is None else format(x, fmt)


def _pm(d: dict | None, fmt: str = ".2f") -> str:
    if not d or d.get("mean") is None:
        return "–"
    return f"{d['mean']:{fmt}} ± {d['std']:{fmt}}" if d.get("std") is not None else f"{d['mean']:{fmt}}"


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a share k/n."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


def verdicts(m: dict) -> list[str]:
    """Plain sentences: where the measured results agree with the paper and where they do not."""
    out = []
    ab = m["ablation"]
    i, j = ab["imitation"], ab["joint"]
    if i["safety_ratio"] is not None and j["safety_ratio"] is not None:
        gain = j["safety_ratio"] - i["safety_ratio"]
        if gain < 0:
            out.append(f"Ablation: the joint model's cubes are **less** often all safe than the imitation model's "
                       f"({_pct(j['safety_ratio'])} vs {_pct(i['safety_ratio'])}); the paper has the opposite (85.2 % vs 82.1 %).")
        elif gain < 0.005:
            out.append(f"Ablation: joint training does **not** make the cubes safer ({_pct(j['safety_ratio'])} vs "
                       f"{_pct(i['safety_ratio'])}; paper +3.1 points).")
        else:
            out.append(f"Ablation: the joint model's cubes are safe more often ({_pct(j['safety_ratio'])} vs "
                       f"{_pct(i['safety_ratio'])}; paper 85.2 % vs 82.1 %).")
    if i["converged"] is not None and j["converged"] is not None and j["converged"] < i["converged"]:
        out.append(f"Ablation: the joint model's corridors are **less often solvable** (optimisation converged and "
                   f"feasible on {_pct(j['converged'])} of the test samples vs {_pct(i['converged'])} for the imitation model).")
    if i["energy_common"] is None or j["energy_common"] is None:
        out.append("Ablation: no test sample was solved by both models, so their energies cannot be compared.")
    else:
        drop = 1.0 - j["energy_common"] / i["energy_common"] if i["energy_common"] else 0.0
        if drop < 0.01:
            out.append(f"Ablation: on the samples both models solved, joint training does **not** lower the energy "
                       f"({j['energy_common']:.3f} vs {i['energy_common']:.3f}); the paper's lowers it by 27 %.")
        else:
            out.append(f"Ablation: joint training lowers the energy on the common samples by {100 * drop:.0f} % "
                       f"({j['energy_common']:.3f} vs {i['energy_common']:.3f}; paper: 27 %).")
    cl = m["closed_loop"]
    if "learned" in cl and "classical" in cl:
        a, b = cl["learned"], cl["classical"]
        if a["success_rate"] is not None and b["success_rate"] is not None:
            if a["success_rate"] < b["success_rate"]:
                out.append(f"Closed loop: the learned planner **succeeds less often** than the classical one "
                           f"({_pct(a['success_rate'])} vs {_pct(b['success_rate'])}).")
            elif a["success_rate"] > b["success_rate"]:
                out.append(f"Closed loop: the learned planner succeeds more often than the classical one "
                           f"({_pct(a['success_rate'])} vs {_pct(b['success_rate'])}).")
            else:
                out.append(f"Closed loop: both succeed equally often ({_pct(a['success_rate'])}).")
        oa, ob = a["objective"]["mean"], b["objective"]["mean"]
        if oa is not None and ob is not None:
            word = "**higher** (worse)" if oa > ob else "lower"
            out.append(f"Closed loop: the learned planner's replanned trajectories have a {word} objective than the "
                       f"classical one's ({oa:.2f} vs {ob:.2f}; paper 59.90 vs 61.65). They solve different problems "
                       f"(network cubes vs a corridor in a map), so this compares what each pipeline flies.")
        r = m.get("latency_ratio_classical_over_learned")
        if r is not None:
            if r < 1:
                out.append(f"Latency: the learned planner is **slower** than the classical one here (ratio {r:.2f}).")
            else:
                out.append(f"Latency: the classical planner takes {r:.1f}× as long as the learned one per replan "
                           f"(paper {24.33 / 3.49:.1f}×, with the network on a GPU).")
    if "learned" in cl and "learned-noopt" in cl:
        a, b = cl["learned"], cl["learned-noopt"]
        if a["success_rate"] is not None and b["success_rate"] is not None and a["success_rate"] < b["success_rate"]:
            out.append(f"Closed loop: the joint model **succeeds less often** than the imitation model "
                       f"({_pct(a['success_rate'])} vs {_pct(b['success_rate'])}).")
    return out


def write_report(path: str | os.PathLike, m: dict, episodes: list[Episode], params, run: dict) -> Path:
    b = params.bench
    ab, cl = m["ablation"], m["closed_loop"]
    L: list[str] = ["# e2eplan benchmark", ""]
    n_main = sum(not e.sweep for e in episodes)
    L += [f"Test worlds: {', '.join(run['test_worlds']) or '–'}; {b.episodes_per_world} seeded episodes per world and planner "
          f"(the same start, goal and camera noise for every planner), speed limit {params.common.limits.v_max:g} m/s, "
          f"top-{b.top_k} corridors per learned replan; {n_main} main episodes, {len(episodes) - n_main} sweep episodes. "
          f"Run with {run['workers']} worker process(es){' on ' + run['scheduler'] if run.get('scheduler') else ''}; "
          f"ablation {run['ablation_s']:.0f} s, closed loop {run['closed_loop_s']:.0f} s"
          + (f", load average {run['load']:.1f} at the end" if run.get("load") is not None else "") + ".", ""]
    L += ["## Where the learned planner loses or differs from the paper", ""]
    L += [f"- {s}" for s in verdicts(m)] or ["- (nothing to compare)"]
    L += [""]

    # ---------------------------------------------------------------- table 1
    L += [f"## Table 1: ablation on the test split ({ab['joint']['samples']} samples)", "",
          "| model | safety ratio | energy | converged | energy, common samples | paper safety | paper energy |",
          "|---|---|---|---|---|---|---|"]
    for mname in ("imitation", "joint"):
        a = ab[mname]
        ps, pe = PAPER_ABLATION[mname]
        L.append(f"| {LABELS[mname]} | {_pct(a['safety_ratio'])} | {_num(a['energy'])} | {_pct(a['converged'])} | "
                 f"{_num(a['energy_common'])} ({a['common_samples']}) | {100 * ps:.1f} % | {pe:.3f} |")
    ei, ej = ab["imitation"]["energy_common"], ab["joint"]["energy_common"]
    ratio = f"{ej / ei:.3f}" if ei and ej is not None else "–"
    L += ["", f"Energy ratio w/ Opt. / w/o Opt. (common samples): measured {ratio}, paper {5.285 / 7.262:.3f}. "
          "Energy is ∫‖jerk‖² dt (m²/s⁵) of the trajectory optimised in the chosen cubes, averaged over the samples "
          "whose optimisation converged; the paper does not state its energy's units or horizon, so compare the "
          "ratio, not the absolute value. Safety: all Nλ cubes clear of the obstacles inflated by the drone radius "
          f"({params.common.drone_radius:g} m), ground and ceiling included.", ""]

    # ---------------------------------------------------------------- table 2
    L += ["## Table 2: closed loop", "",
          "| planner | episodes | success (95 % CI) | contacts | near misses | flight time (s) | mean speed (m/s) | "
          "min clearance (m) | objective | latency (ms) | p50 | p95 | paper objective | paper latency (ms) |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for p, c in cl.items():
        n = c["episodes"]
        k = round((c["success_rate"] or 0.0) * n)
        lo, hi = wilson(k, n)
        po = PAPER_OBJECTIVE.get(p)
        pl = PAPER_LATENCY_MS.get(p)
        L.append(f"| {p} | {n} | {_pct(c['success_rate'])} ({100 * lo:.0f}–{100 * hi:.0f} %) | {c['events']['contact']} | "
                 f"{c['events']['near_miss']} | {_num(c['flight_time_s'], '.1f')} | {_num(c['mean_speed'], '.2f')} | "
                 f"{_num(c['min_clearance_m']['min'], '.2f')} | {_pm(c['objective'])} | {_pm(c['latency_ms'])} | "
                 f"{_num(c['latency_ms']['p50'], '.2f')} | {_num(c['latency_ms']['p95'], '.2f')} | "
                 f"{f'{po[0]:.2f} ± {po[1]:.2f}' if po else '–'} | {f'{pl[0]:.2f} ± {pl[1]:.2f}' if pl else '–'} |")
    r = m.get("latency_ratio_classical_over_learned")
    L += ["", f"Latency ratio classical / learned (mean, this run): {_num(r, '.2f')}; paper (EGO-Planner / theirs) "
          f"{24.33 / 3.49:.2f}. Paper's classical column is EGO-Planner, ours the expert's search + corridor + MINCO "
          "on a voxel map fused from the same depth images; the paper's learned latency used a GPU, ours one CPU "
          "thread per episode. Simulated time stands still during a planning call, so latency does not change the "
          "flight; latencies measured with several episodes in parallel include the contention. Flight time and mean "
          "speed average the successful episodes; min clearance is the least over all episodes (body centre to "
          "obstacle surface; a contact is below the body radius "
          f"{params.sim.quadrotor.body_radius:g} m).", ""]

    L += ["### Latency by part (ms: mean / p50 / p95)", "", "| planner | part | mean | p50 | p95 |", "|---|---|---|---|---|"]
    for p, c in cl.items():
        for part, s in c["latency_parts_ms"].items():
            L.append(f"| {p} | {part} | {_num(s['mean'], '.2f')} | {_num(s['p50'], '.2f')} | {_num(s['p95'], '.2f')} |")
    L += [""]

    L += ["### Where contacts and near misses come from", "",
          "Share of each planner's contacts and near misses (minimum clearance below "
          f"{params.common.drone_radius if b.near_miss < 0 else b.near_miss:g} m without contact) by the part that failed "
          "(see e2eplan/bench/closed_loop.py for the rules).", "",
          "| planner | events | " + " | ".join(CAUSE_TEXT[c] for c in CAUSES) + " | replans leaving cubes > "
          f"{100 * b.leave_tol:g} cm |", "|---|---|" + "---|" * (len(CAUSES) + 1)]
    for p, c in cl.items():
        ev = c["events"]["contact"] + c["events"]["near_miss"]
        L.append(f"| {p} | {ev} | " + " | ".join(_pct(c["causes"][k]) for k in CAUSES) + " | "
                 + (_pct(c.get("replans_leaving_cubes")) if "replans_leaving_cubes" in c else "–") + " |")
    L += [""]

    sw = m.get("speed_sweep") or {}
    if sw:
        speeds = sorted({v for row in sw.values() for v in row}, key=float)
        L += ["### Success against the speed limit", "", "| planner | " + " | ".join(f"{v} m/s" for v in speeds) + " |",
              "|---|" + "---|" * len(speeds)]
        for p, row in sw.items():
            L.append(f"| {p} | " + " | ".join(f"{_pct(row[v]['success_rate'])} ({row[v]['episodes']})" if v in row else "–"
                                                for v in speeds) + " |")
        L += ["", "In parentheses: episodes per point. The learned planners fly the model trained at "
              f"{params.common.limits.v_max:g} m/s with only the optimiser's speed limit changed.", ""]
    L += ["Plots: paths.png (flown paths over the first test world), latency.png, speed.png. "
          "Raw results: predictions.h5 (Table 1), rollouts.h5 (every episode); metrics.json is recomputed from them.", ""]
    path = Path(path)
    tmp = path.with_name("." + path.name + ".tmp")
    tmp.write_text("\n".join(L))
    os.replace(tmp, path)
    return path
