"""Picture of a primitive library: every primitive from above (x-y) and from the side (x-z), coloured by count."""

from __future__ import annotations

import os

import numpy as np

from e2eplan.primitives.io import read_primitives


def draw_library(ax_top, ax_side, primitives: np.ndarray, counts: np.ndarray, horizon: float):
    """Draw chains (K, Nλ, 3) (planning frame, from the origin) on two axes; returns the colour mappable."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import Normalize

    cmap = plt.get_cmap("viridis")
    norm = Normalize(vmin=0, vmax=max(1, int(counts.max()) if counts.size else 1))
    origin = np.zeros((1, 3))
    for i in np.argsort(counts, kind="stable"):  # the most used drawn last, on top
        chain = np.concatenate([origin, primitives[i]])
        colour = cmap(norm(counts[i]))
        width = 0.6 + 1.4 * norm(counts[i])
        ax_top.plot(chain[:, 0], chain[:, 1], color=colour, lw=width, alpha=0.85)
        ax_side.plot(chain[:, 0], chain[:, 2], color=colour, lw=width, alpha=0.85)
    theta = np.linspace(-np.pi, np.pi, 361)
    ax_top.plot(horizon * np.cos(theta), horizon * np.sin(theta), ls=":", color="0.6", lw=0.8)
    for ax, ylabel in ((ax_top, "y left (m)"), (ax_side, "z up (m)")):
        ax.plot(0, 0, marker="o", color="k", ms=4, zorder=5)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x forward (m)")
        ax.set_ylabel(ylabel)
        ax.grid(True, lw=0.3, color="0.85")
    ax_top.set_title("from above (x-y)")
    ax_side.set_title("from the side (x-z)")
    return plt.cm.ScalarMappable(norm=norm, cmap=cmap)


def save_library_png(primitives_path: str | os.PathLike, png: str | os.PathLike) -> None:
    """Write a PNG of the library in ``primitives_path``: top and side views, colour = train count."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lib = read_primitives(primitives_path)
    fig, (ax_top, ax_side) = plt.subplots(1, 2, figsize=(11, 5), dpi=110)
    mappable = draw_library(ax_top, ax_side, lib.primitives, lib.counts, lib.horizon)
    fig.colorbar(mappable, ax=[ax_top, ax_side], shrink=0.8, label="train trajectories per primitive")
    mean_rms = float(lib.distance[lib.split == 0].mean()) if np.any(lib.split == 0) else float("nan")
    fig.suptitle(
        f"{lib.k} primitives (planning frame, end at D = {lib.horizon:g} m), "
        f"inertia {lib.inertia:.3g} m², mean RMS distance {mean_rms:.3f} m"
    )
    fig.savefig(png)
    plt.close(fig)
