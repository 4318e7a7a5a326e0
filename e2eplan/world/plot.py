"""Top-down drawing of a world (matplotlib), shared by inspect, render and bench plots."""

from __future__ import annotations

import numpy as np

from e2eplan.geometry import World


def draw_world_topdown(ax, world: World, *, drone_radius: float = 0.0) -> None:
    """Draw columns (discs, shaded by height) and rings (their footprint segments) on ``ax``."""
    from matplotlib.patches import Circle, Rectangle

    W, L, ceiling = world.size
    ax.add_patch(Rectangle((0, 0), W, L, fill=False, lw=1.0, ec="0.3"))
    for x, y, r, h in world.columns:
        shade = 0.25 + 0.5 * (1.0 - min(h / ceiling, 1.0))
        ax.add_patch(Circle((x, y), r, color=str(shade), zorder=2))
        if drone_radius > 0:
            ax.add_patch(Circle((x, y), r + drone_radius, fill=False, ec="0.6", lw=0.5, ls=":", zorder=2))
    for x, y, z, yaw, R, r in world.rings:
        e1 = np.array([-np.sin(yaw), np.cos(yaw)]) * (R + r)
        ax.plot([x - e1[0], x + e1[0]], [y - e1[1], y + e1[1]], color="tab:orange", lw=2.5, solid_capstyle="round", zorder=3)
        ax.annotate("", xy=(x + 0.8 * np.cos(yaw), y + 0.8 * np.sin(yaw)), xytext=(x, y),
                    arrowprops=dict(arrowstyle="->", color="tab:orange", lw=0.8), zorder=3)
    ax.set_xlim(-1, W + 1)
    ax.set_ylim(-1, L + 1)
    ax.set_aspect("equal")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")


def save_world_png(world: World, path, *, title: str = "") -> None:
    """Write a top-down PNG preview of one world."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 6), dpi=110)
    draw_world_topdown(ax, world)
    ax.set_title(title or f"{len(world.columns)} columns, {len(world.rings)} rings (orange: ring footprint, arrow: axis)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
