"""PNG preview of a depth dataset: a few depth images above top views of their worlds with the camera's field of view."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from e2eplan.errors import ArtifactError
from e2eplan.frames import quaternion_to_rotation
from e2eplan.render.dataset_io import depth_to_metres, open_dataset, dataset_camera


def preview_rows(samples: int, n: int) -> np.ndarray:
    """Up to ``n`` sample indices spread evenly over ``samples`` (first and last included)."""
    if samples <= 0 or n <= 0:
        return np.zeros(0, dtype=np.int64)
    return np.unique(np.round(np.linspace(0, samples - 1, min(n, samples))).astype(np.int64))


def camera_heading(quaternion_xyzw: np.ndarray) -> float:
    """Yaw (rad) of the optical axis (body x) projected on the ground plane."""
    x_b = quaternion_to_rotation(np.asarray(quaternion_xyzw, dtype=np.float64))[:, 0]
    return float(np.arctan2(x_b[1], x_b[0]))


def _worlds_path_of(f, dataset_path: Path) -> Path:
    try:
        rec = json.loads(f.attrs.get("inputs", "{}")).get("worlds", {})
    except (TypeError, ValueError):
        rec = {}
    path = rec.get("path")
    if not path:
        raise ArtifactError(f"{dataset_path}: records no worlds input; pass the worlds file")
    p = Path(path)
    if not p.is_absolute() and not p.exists():
        p = dataset_path.parent / p
    return p


def save_depth_preview(
    dataset_path: str | os.PathLike, worlds_path: str | os.PathLike | None, png: str | os.PathLike, n: int = 4
) -> Path:
    """Write a PNG of ``n`` depth images (top row) and each one's world seen from above with the
    camera position and its horizontal field of view (bottom row).

    ``worlds_path`` None uses the worlds file recorded in the dataset's ``inputs``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Wedge

    from e2eplan.world.io import read_worlds
    from e2eplan.world.plot import draw_world_topdown

    dataset_path, png = Path(dataset_path), Path(png)
    with open_dataset(dataset_path) as f:
        cam = dataset_camera(f)
        rows = preview_rows(int(f["depth"].shape[0]), int(n))
        if rows.size == 0:
            raise ArtifactError(f"{dataset_path}: no samples to preview")
        depth = depth_to_metres(f["depth"][rows], float(f["depth"].attrs.get("depth_scale", 0.001)))
        position, quaternion = f["position"][rows], f["quaternion"][rows]
        world, split, expert = f["world"][rows], f["split"][rows], f["expert"][rows]
        worlds_path = Path(worlds_path) if worlds_path is not None else _worlds_path_of(f, dataset_path)
        renderer = str(f.attrs.get("renderer", "?"))
    records = read_worlds(worlds_path)
    if int(world.max()) >= len(records):
        raise ArtifactError(f"{worlds_path}: has {len(records)} worlds, the dataset refers to world {int(world.max())}")

    k = len(rows)
    fig, axes = plt.subplots(2, k, figsize=(3.2 * k + 0.8, 5.6), dpi=110, squeeze=False, layout="constrained",
                             gridspec_kw={"height_ratios": [cam.height / cam.width, 1.0]})
    split_names = ("train", "val", "test")
    im = None
    for j in range(k):
        ax = axes[0, j]
        im = ax.imshow(depth[j], cmap="turbo", vmin=cam.near, vmax=cam.far, interpolation="nearest")
        rec = records[int(world[j])]
        ax.set_title(f"sample {int(rows[j])} · {rec.name}\n({split_names[int(split[j])]}, expert row {int(expert[j])})", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
        ax = axes[1, j]
        draw_world_topdown(ax, rec.world)
        x, y = float(position[j, 0]), float(position[j, 1])
        heading = np.degrees(camera_heading(quaternion[j]))
        half = cam.hfov_deg / 2.0
        ax.add_patch(Wedge((x, y), cam.far, heading - half, heading + half, color="tab:blue", alpha=0.18, zorder=4))
        ax.plot([x], [y], marker="o", color="tab:blue", ms=4, zorder=5)
        ax.set_title(f"camera at ({x:.1f}, {y:.1f}, {float(position[j, 2]):.1f}) m", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.xaxis.label.set_size(7)
        ax.yaxis.label.set_size(7)
    cbar = fig.colorbar(im, ax=list(axes[0]), shrink=0.95, pad=0.01)
    cbar.set_label(f"z-depth (m), far = {cam.far:g} = no return", fontsize=8)
    fig.suptitle(f"{dataset_path.name}: {renderer} depth {cam.width}x{cam.height}, hfov {cam.hfov_deg:g}°; "
                 "blue: camera field of view", fontsize=9)
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png)
    plt.close(fig)
    return png
