"""Top view of one world with its recorded expert trajectories (``inspect experts.h5 --png``)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from e2eplan.expert.io import read_experts
from e2eplan.traj.poly import piece_fractions, sample_pieces
from e2eplan.world.io import read_worlds
from e2eplan.world.plot import draw_world_topdown


def save_experts_png(experts_path: str | os.PathLike, worlds_path: str | os.PathLike, png: str | os.PathLike,
                     *, world: int | None = None) -> Path:
    """Draw every trajectory recorded in one world (default: the one with most rows) over its top view.

    Each episode gets a colour; the part of each replanned trajectory flown before the next
    replan (the replanning interval) is solid, the rest dashed; the Nλ constraint points are dots.
    Each episode's start is a circle, its goal (the local goal of its last replan, which is the
    episode's goal when it was reached) a star.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table, attrs = read_experts(experts_path)
    records = read_worlds(worlds_path)
    if world is None:
        world = int(np.bincount(table.world, minlength=len(records)).argmax()) if len(table) else 0
    rec = records[world]
    rows = np.flatnonzero(table.world == world)
    fig, ax = plt.subplots(figsize=(7, 7), dpi=110)
    draw_world_topdown(ax, rec.world, drone_radius=float(attrs.get("drone_radius", 0.0)))
    cmap = plt.get_cmap("tab20")
    interval = float(attrs.get("replan_interval", 1.0))
    s = piece_fractions(24, include_start=True)
    for k, ep in enumerate(np.unique(table.episode[rows])):
        colour = cmap(k % 20)
        for r in rows[table.episode[rows] == ep]:
            pts = sample_pieces(table.coeffs[r], table.durations[r], s).reshape(-1, 3)
            if table.step[r] < 0:  # a perturbed start's trajectory: never flown
                ax.plot(pts[:, 0], pts[:, 1], ":", color=colour, lw=0.5, alpha=0.5, zorder=3)
                continue
            t = (np.cumsum(table.durations[r]) - table.durations[r])[:, None] + table.durations[r][:, None] * s[None]
            flown = t.reshape(-1) <= interval
            ax.plot(pts[flown, 0], pts[flown, 1], "-", color=colour, lw=1.6, zorder=4)
            ax.plot(pts[~flown, 0], pts[~flown, 1], "--", color=colour, lw=0.6, alpha=0.6, zorder=4)
            ax.plot(table.points[r, :, 0], table.points[r, :, 1], ".", color=colour, ms=1.5, zorder=4)
        mine = rows[(table.episode[rows] == ep) & (table.step[rows] >= 0)]
        first, last = mine[np.argmin(table.step[mine])], mine[np.argmax(table.step[mine])]
        start, goal = table.start_state[first, 0], table.goal[last]
        ax.plot([start[0]], [start[1]], "o", mfc="white", mec=colour, mew=1.6, ms=7, zorder=6,
                label="start" if k == 0 else None)
        ax.plot([goal[0]], [goal[1]], "*", color=colour, mec="black", mew=0.5, ms=11, zorder=6,
                label="goal (last replan's local goal)" if k == 0 else None)
    ax.set_title(f"{rec.name} ({rec.split}): {len(rows)} expert trajectories, "
                 f"{len(np.unique(table.episode[rows]))} episodes\nsolid: flown before the next replan; dashed: the rest; "
                 f"dotted: from perturbed starts")
    if len(rows):
        ax.legend(loc="upper right", fontsize=8, framealpha=0.85)
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)
    return Path(png)
