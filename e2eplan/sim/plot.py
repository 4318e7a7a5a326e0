"""Picture of one flown episode: the path over the world's top view, and height and speed over time."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from e2eplan.geometry import World
from e2eplan.sim.loop import Rollout
from e2eplan.traj.poly import piece_fractions, sample_pieces
from e2eplan.world.plot import draw_world_topdown


def save_rollout_png(rollout: Rollout, world: World, png: str | os.PathLike, *, drone_radius: float = 0.0) -> Path:
    """Top view: the flown path coloured by speed, every successful plan (thin grey), start, goal
    and the end (a red cross at a contact); right: height and speed against time, replans marked
    (green ok, red failed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    r = rollout
    fig = plt.figure(figsize=(11, 6.2), dpi=110)
    ax = fig.add_axes([0.05, 0.08, 0.55, 0.84])
    draw_world_topdown(ax, world, drone_radius=drone_radius)
    s = piece_fractions(16, include_start=True)
    for c, T, ok in zip(r.plan_coeffs, r.plan_durations, r.plan_ok):
        if ok and T.shape[0] and np.all(T > 0):
            pts = sample_pieces(c, T, s).reshape(-1, 3)
            ax.plot(pts[:, 0], pts[:, 1], "-", color="0.55", lw=0.5, alpha=0.6, zorder=4)
    speed = np.linalg.norm(r.velocity, axis=1) if r.velocity.size else np.zeros(0)
    if r.position.shape[0] > 1:
        seg = np.stack([r.position[:-1, :2], r.position[1:, :2]], axis=1)
        lc = LineCollection(seg, cmap="viridis", linewidths=2.0, zorder=5)
        lc.set_array(0.5 * (speed[:-1] + speed[1:]))
        ax.add_collection(lc)
        fig.colorbar(lc, ax=ax, fraction=0.035, pad=0.01, label="speed (m/s)")
    ax.plot(*r.start[:2], "o", color="tab:green", ms=7, zorder=6, label="start")
    ax.plot(*r.goal[:2], "*", color="tab:red", ms=11, zorder=6, label="goal")
    if r.position.shape[0]:
        end = r.position[-1]
        ax.plot(end[0], end[1], "x" if r.collided else "s", color="red" if r.collided else "k", ms=8, zorder=7,
                label="contact" if r.collided else "end")
    ax.legend(loc="upper right", fontsize=7)
    ax.set_title(f"{r.world} · {r.planner} · seed {r.seed}: {r.end_reason}, {r.flight_time:.1f} s, "
                 f"mean {r.mean_speed:.2f} m/s, min clearance {r.min_clearance:.2f} m", fontsize=9)
    ax_h = fig.add_axes([0.71, 0.56, 0.27, 0.36])
    ax_v = fig.add_axes([0.71, 0.1, 0.27, 0.36], sharex=ax_h)
    if r.time.size:
        ax_h.plot(r.time, r.position[:, 2], color="tab:blue", lw=1.2)
        ax_v.plot(r.time, speed, color="tab:purple", lw=1.2)
    for t, ok in zip(r.plan_time, r.plan_ok):
        ax_v.axvline(t, color="tab:green" if ok else "tab:red", lw=0.4, alpha=0.35 if ok else 0.9)
    ax_h.set_ylabel("height (m)")
    ax_h.set_ylim(0, float(world.size[2]))
    ax_v.set_ylabel("speed (m/s)")
    ax_v.set_xlabel("time (s); lines: replans (green ok, red failed)")
    ok = r.plan_ok
    lat = r.plan_latency_ms
    if lat.size:
        ax_h.set_title(f"{ok.sum()}/{ok.size} plans ok; latency p50 {np.percentile(lat, 50):.1f} ms, "
                       f"p95 {np.percentile(lat, 95):.1f} ms", fontsize=8)
    fig.savefig(png)
    plt.close(fig)
    return Path(png)
