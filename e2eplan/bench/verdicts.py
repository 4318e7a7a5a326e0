"""Plain sentences for report.md, every number from metrics.json: where the measured results agree
with the paper and where not (:func:`verdicts`), and where the learned planner still loses
(:func:`losses`: which cause of failure dominates, where the intervals separate, which sweep
points do not bind)."""

from __future__ import annotations

CAUSE_TEXT = {"unsafe_cubes": "network's cubes unsafe", "left_cubes": "trajectory left its cubes",
              "unsafe_plan": "planned trajectory unsafe (classical)", "tracking": "tracking error",
              "gate": "gate rejected every candidate (braking)", "brake": "braking after a failed replan",
              "kept": "flying a kept trajectory", "late": "no plan yet, or late"}
"""A few words per contact or near-miss cause (:data:`e2eplan.bench.io.CAUSES`)."""
END_CAUSE_TEXT = {"stuck_gate": "stuck: the gate rejected the candidates", "stuck_braking": "stuck braking (replans failed)",
                  "circling": "circling near the goal", "stopped": "stopped (hovering)", "slow": "too slow (still closing in)",
                  "lost": "moving without closing in", "other": "other"}
"""A few words per timeout or stall cause (:data:`e2eplan.bench.io.END_CAUSES`)."""


def _pct(x) -> str:
    return "–" if x is None else f"{100 * x:.1f} %"


def _ci(c: dict, key: str) -> str:
    ci = (c.get("ci95") or {}).get(key)
    return "–" if not ci else f"{100 * ci[0]:.0f}–{100 * ci[1]:.0f} %"


def _kn(c: dict, key: str) -> str:
    kn = (c.get("counts") or {}).get(key)
    return f"{kn['k']}/{kn['n']}" if kn else "–"


def _banded(x: float, cuts: tuple[float, ...], sentences: tuple[str, ...]) -> str:
    """``sentences[k]``, k the number of ``cuts`` (ascending) at or below ``x``: below the first cut the
    first sentence, at or above the last the last."""
    return sentences[sum(x >= c for c in cuts)]


def failure_text(label: str) -> str:
    return CAUSE_TEXT.get(label) or END_CAUSE_TEXT.get(label) or label


def verdicts(m: dict) -> list[str]:
    """Plain sentences: where the measured results agree with the paper and where they do not."""
    out = []
    ab = m["ablation"]
    i, j = ab["imitation"], ab["joint"]
    if i["safety_ratio"] is not None and j["safety_ratio"] is not None:
        sj, si = _pct(j["safety_ratio"]), _pct(i["safety_ratio"])
        out.append(_banded(j["safety_ratio"] - i["safety_ratio"], (0.0, 0.005), (
            f"Ablation: the joint model's cubes are **less** often all safe than the imitation model's "
            f"({sj} vs {si}); the paper has the opposite (85.2 % vs 82.1 %).",
            f"Ablation: joint training does **not** make the cubes safer ({sj} vs {si}; paper +3.1 points).",
            f"Ablation: the joint model's cubes are safe more often ({sj} vs {si}; paper 85.2 % vs 82.1 %).")))
    if i["converged"] is not None and j["converged"] is not None and j["converged"] < i["converged"]:
        out.append(f"Ablation: the joint model's corridors are **less often solvable** (optimisation converged and "
                   f"feasible on {_pct(j['converged'])} of the test samples vs {_pct(i['converged'])} for the imitation model).")
    if i["energy_common"] is None or j["energy_common"] is None:
        out.append("Ablation: no test sample was solved by both models, so their energies cannot be compared.")
    else:
        drop = 1.0 - j["energy_common"] / i["energy_common"] if i["energy_common"] else 0.0
        ej, ei = f"{j['energy_common']:.3f}", f"{i['energy_common']:.3f}"
        out.append(_banded(drop, (0.01,), (
            f"Ablation: on the samples both models solved, joint training does **not** lower the energy "
            f"({ej} vs {ei}); the paper's lowers it by 27 %.",
            f"Ablation: joint training lowers the energy on the common samples by {100 * drop:.0f} % ({ej} vs {ei}; paper: 27 %).")))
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


def losses(m: dict, *, learned: str = "learned", baseline: str = "classical") -> list[str]:
    """Where ``learned`` still loses against ``baseline``: success with its interval, the dominant
    failure cause, contacts, the sweep points where it is behind and those that do not bind."""
    cl, sw = m["closed_loop"], m.get("speed_sweep") or {}
    if learned not in cl:
        return []
    a = cl[learned]
    out = []
    if a["episodes"] == 0:
        return [f"{learned}: no episodes."]
    if baseline in cl and cl[baseline]["episodes"]:
        b = cl[baseline]
        sa, sb = a["success_rate"], b["success_rate"]
        ia, ib = (a.get("ci95") or {}).get("success_rate"), (b.get("ci95") or {}).get("success_rate")
        sep = ia and ib and (ia[1] < ib[0] or ib[1] < ia[0])
        rel = "below" if sa < sb else "above" if sa > sb else "level with"
        out.append(f"{learned} reaches the goal in {_kn(a, 'success_rate')} episodes ({_pct(sa)}, 95 % CI {_ci(a, 'success_rate')}), "
                   f"{rel} {baseline} with {_kn(b, 'success_rate')} ({_pct(sb)}, {_ci(b, 'success_rate')})"
                   + ("; the intervals do not overlap." if sep else "; the intervals overlap, so this many episodes cannot "
                      "separate them." if sa != sb else "."))
    fails = a.get("failures") or {}
    n_fail = sum(fails.values())
    if n_fail:
        top, k = next(iter(fails.items()))
        rest = ", ".join(f"{failure_text(c)} {n}" for c, n in list(fails.items())[1:])
        out.append(f"Of its {n_fail} failed episodes, the dominant cause is **{failure_text(top)}** ({k} of {n_fail})"
                   + (f"; then {rest}" if rest else "") + ".")
    elif a["success_rate"] == 1.0:
        out.append(f"{learned} reached the goal in every episode.")
    col = a.get("collision_rate")
    if col is not None:
        out.append(f"Contacts: {_kn(a, 'collision_rate')} episodes ({_pct(col)}, 95 % CI {_ci(a, 'collision_rate')}; "
                   f"goal ≤ 5 %); gate rejections {_pct(a.get('gate_rejection_rate'))} and brakes "
                   f"{_pct(a.get('brake_rate'))} of its replans.")
    behind, unbound = [], []
    for v, pa in (sw.get(learned) or {}).items():
        pb = (sw.get(baseline) or {}).get(v)
        if pb and pa["success_rate"] is not None and pb["success_rate"] is not None and pa["success_rate"] < pb["success_rate"]:
            behind.append(f"{v} m/s ({_pct(pa['success_rate'])} vs {_pct(pb['success_rate'])})")
    for v, pb in (sw.get(baseline) or {}).items():
        r = pb.get("open_speed_ratio")
        if r is not None and r < 0.6:
            unbound.append(f"{v} m/s ({100 * r:.0f} % of the limit)")
    if behind:
        out.append(f"Speed sweep: behind {baseline} at " + ", ".join(behind) + ".")
    if unbound:
        out.append(f"Speed sweep: {baseline} stays below 60 % of the limit on open stretches at " + ", ".join(unbound)
                   + ", so those points do not measure flight at their limit; recalibrate bench.sweep_rho.")
    return out
