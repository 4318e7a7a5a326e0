"""The benchmark's pictures (PNG): flown paths over the world map, latency histograms, success
against the speed limit."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from e2eplan.bench.io import Episode

COLORS = {"learned": "tab:blue", "learned-noopt": "tab:orange", "classical": "tab:green"}
"""One colour per planner across the plots."""


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _main(episodes: list[Episode]) -> list[Episode]:
    return [e for e in episodes if not e.sweep]


def save_paths_png(episodes: list[Episode], worlds: dict, png: str | os.PathLike, *, per_planner: int = 4,
                   drone_radius: float = 0.0) -> Path:
    """One panel per planner: the first ``per_planner`` main episodes of the first test world over its
    top view; green reached, red contact (a cross where it happened), grey otherwise."""
    from e2eplan.world.plot import draw_world_topdown

    plt = _plt()
    main = _main(episodes)
    planners = list(dict.fromkeys(e.rollout.planner for e in main)) or ["none"]
    world_name = main[0].rollout.world if main else None
    fig, axes = plt.subplots(1, len(planners), figsize=(5.0 * len(planners), 5.2), dpi=100, squeeze=False)
    for ax, p in zip(axes[0], planners):
        if world_name is not None:
            draw_world_topdown(ax, worlds[world_name], drone_radius=drone_radius)
        eps = [e for e in main if e.rollout.planner == p and e.rollout.world == world_name][:per_planner]
        for e in eps:
            r = e.rollout
            color = "tab:green" if r.reached else "tab:red" if r.collided else "0.35"
            if r.position.shape[0]:
                ax.plot(r.position[:, 0], r.position[:, 1], "-", color=color, lw=1.6, zorder=5)
                if r.collided:
                    ax.plot(*r.position[-1, :2], "x", color="red", ms=9, mew=2, zorder=7)
            ax.plot(*r.start[:2], "o", color="k", ms=4, zorder=6)
            ax.plot(*r.goal[:2], "*", color="k", ms=8, zorder=6)
        n_ok = sum(e.rollout.reached for e in eps)
        ax.set_title(f"{p}: {n_ok}/{len(eps)} reached ({world_name})", fontsize=9)
    fig.suptitle("flown paths (green reached, red contact, grey stalled or timed out)", fontsize=10)
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)
    return Path(png)


def save_latency_png(episodes: list[Episode], png: str | os.PathLike) -> Path:
    """Left: histogram of each planner's per-replan latency (log scale), a dashed line at the fixed
    latency it flew with; middle: the learned planners' gate part alone; right: the mean per part."""
    plt = _plt()
    main = _main(episodes)
    planners = list(dict.fromkeys(e.rollout.planner for e in main))
    fig, (ax, axg, ax2) = plt.subplots(1, 3, figsize=(15, 4.2), dpi=100)
    lat = {p: np.concatenate([e.rollout.plan_latency_ms for e in main if e.rollout.planner == p]) for p in planners}
    pos = [v[v > 0] for v in lat.values() if v.size]
    if pos and np.concatenate(pos).size:
        allv = np.concatenate(pos)
        bins = np.geomspace(max(allv.min(), 1e-2), allv.max() * 1.01 + 1e-9, 40)
        for p, v in lat.items():
            if v.size:
                ax.hist(v[v > 0], bins=bins, alpha=0.55, color=COLORS.get(p), label=f"{p} (p50 {np.percentile(v, 50):.1f} ms)")
                fixed = [e.latency_fixed_ms for e in main if e.rollout.planner == p and e.latency == "fixed"]
                if fixed:
                    ax.axvline(max(fixed[0], 1e-2), color=COLORS.get(p), ls="--", lw=1.2)
        ax.set_xscale("log")
        ax.legend(fontsize=8)
    ax.set_xlabel("latency per replan, depth in → trajectory out (ms; dashed: fixed latency in the loop)")
    ax.set_ylabel("replans")
    drawn = False
    for p in planners:
        g = [e.rollout.plan_parts_ms["gate"] for e in main if e.rollout.planner == p and "gate" in e.rollout.plan_parts_ms]
        v = np.concatenate(g) if g else np.zeros(0)
        if v.size:
            axg.hist(v, bins=30, alpha=0.55, color=COLORS.get(p), label=f"{p} (p50 {np.percentile(v, 50):.2f} ms)")
            drawn = True
    if drawn:
        axg.legend(fontsize=8)
    else:
        axg.text(0.5, 0.5, "no gate part in this run", ha="center", va="center", transform=axg.transAxes)
    axg.set_xlabel("gate part of each learned replan (ms)")
    for i, p in enumerate(planners):
        eps = [e for e in main if e.rollout.planner == p]
        parts = sorted({k for e in eps for k in e.rollout.plan_parts_ms})
        bottom = 0.0
        for n, k in enumerate(parts):
            m = float(np.mean(np.concatenate([e.rollout.plan_parts_ms[k] for e in eps if k in e.rollout.plan_parts_ms])))
            ax2.bar(i, m, bottom=bottom, color=plt.cm.tab20(n % 20), edgecolor="k", lw=0.3)
            if m > 0.04 * max(float(lat[p].mean()) if lat[p].size else 1.0, 1e-9):
                ax2.text(i, bottom + m / 2, f"{k} {m:.1f}", ha="center", va="center", fontsize=7)
            bottom += m
    ax2.set_xticks(range(len(planners)), planners)
    ax2.set_ylabel("mean latency by part (ms)")
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)
    return Path(png)


def save_speed_png(sweep: dict, png: str | os.PathLike) -> Path:
    """Left: success rate against the speed limit with Wilson 95 % bars, one line per planner;
    right: the flown speeds (open stretches solid, largest dotted) against the limit, beside the
    limit and 60 % of it (``metrics['speed_sweep']``)."""
    plt = _plt()
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4), dpi=100)
    for p, row in sweep.items():
        v = sorted(row, key=float)
        if not v:
            continue
        x = np.array([float(s) for s in v])
        y = np.array([100 * (row[s]["success_rate"] or 0.0) for s in v])
        ci = np.array([row[s].get("ci95") or [row[s]["success_rate"] or 0.0] * 2 for s in v], dtype=float) * 100
        ax.errorbar(x, y, yerr=[y - ci[:, 0], ci[:, 1] - y], fmt="o-", capsize=4, color=COLORS.get(p),
                    label=f"{p} ({row[v[0]]['episodes']} episodes each)")
        op = np.array([np.nan if row[s].get("open_speed") is None else row[s]["open_speed"] for s in v], dtype=float)
        top = np.array([np.nan if row[s].get("max_speed") is None else row[s]["max_speed"] for s in v], dtype=float)
        ax2.plot(x, op, "o-", color=COLORS.get(p), label=f"{p}: open stretches")
        ax2.plot(x, top, "^:", color=COLORS.get(p), label=f"{p}: largest")
    ax.set_xlabel("speed limit (m/s)")
    ax.set_ylabel("success rate (%, Wilson 95 % interval)")
    ax.set_ylim(-5, 105)
    ax.grid(alpha=0.3)
    lim = sorted({float(s) for row in sweep.values() for s in row})
    if lim:
        ax2.plot(lim, lim, "k-", lw=0.8, label="limit")
        ax2.plot(lim, [0.6 * v for v in lim], "k--", lw=0.8, label="60 % of the limit")
    ax2.set_xlabel("speed limit (m/s)")
    ax2.set_ylabel("flown speed (m/s)")
    ax2.grid(alpha=0.3)
    if sweep:
        ax.legend(fontsize=8)
        ax2.legend(fontsize=7)
    ax.set_title("success against the speed limit", fontsize=10)
    ax2.set_title("does the limit bind?", fontsize=10)
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)
    return Path(png)


def save_plots(episodes: list[Episode], worlds_path, out: Path, params, sweep: dict) -> list[Path]:
    from e2eplan.world.io import read_worlds

    worlds = {r.name: r.world for r in read_worlds(worlds_path)}
    return [save_paths_png(episodes, worlds, out / "paths.png", per_planner=params.bench.paths_per_plot,
                           drone_radius=params.common.drone_radius),
            save_latency_png(episodes, out / "latency.png"),
            save_speed_png(sweep, out / "speed.png")]
