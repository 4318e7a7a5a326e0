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


def _save_figure(fig, png: Path, title: str) -> Path:
    """Title ``fig`` (fontsize 9), write it to ``png`` (its folder made) and close it → ``png``."""
    import matplotlib.pyplot as plt

    fig.suptitle(title, fontsize=9)
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png)
    plt.close(fig)
    return png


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
        label_points = f["label_points"][rows]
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
        p_opt = planning_to_optical(label_points[j], position[j], quaternion[j])
        uv = cam.project(p_opt)[p_opt[:, 2] > cam.near]
        ax.plot(uv[:, 0] - 0.5, uv[:, 1] - 0.5, ".", color="white", mec="black", mew=0.4, ms=5)  # imshow: pixel centres at integers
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
    return _save_figure(fig, png, f"{dataset_path.name}: {renderer} depth {cam.width}x{cam.height}, hfov {cam.hfov_deg:g}°; "
                        "blue: camera field of view; dots: the expert's constraint points (inspect --sample N for one sample with its cubes)")


# --------------------------------------------------------------------------- one sample with its labels


def planning_yaw_of_attitude(quaternion_xyzw: np.ndarray) -> np.ndarray:
    """Heading ψ (...) of the planning frame of flatness attitudes (..., 4).

    :func:`e2eplan.frames.flatness_quaternion` builds y_b = z_b × (cos ψ, sin ψ, 0), so y_b is
    orthogonal to the heading and (cos ψ, sin ψ) ∝ (y_b,y, −y_b,x) exactly, however the body tilts.
    """
    R = quaternion_to_rotation(np.asarray(quaternion_xyzw, dtype=np.float64))
    y_b = R[..., :, 1]
    return np.arctan2(-y_b[..., 0], y_b[..., 1])


CUBE_EDGES = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
"""The 12 edges of a cube whose 8 corners are numbered by the sign bits of (x, y, z)."""


def cube_corners(center: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Corners (..., 8, 3) of axis-aligned cubes with centres (..., 3) and half sides (...)."""
    signs = np.array([[(i >> 2) & 1, (i >> 1) & 1, i & 1] for i in range(8)], dtype=np.float64) * 2.0 - 1.0
    return np.asarray(center)[..., None, :] + np.asarray(half)[..., None, None] * signs


def planning_to_optical(p_plan: np.ndarray, position_world: np.ndarray, quaternion_xyzw: np.ndarray) -> np.ndarray:
    """Points (..., 3) in a sample's planning frame → its camera's optical frame (the pixel projection's input)."""
    from e2eplan.frames import planning_to_world
    from e2eplan.render.camera import optical_to_world

    yaw = float(planning_yaw_of_attitude(quaternion_xyzw))
    shape = np.shape(p_plan)
    p_world = planning_to_world(np.reshape(p_plan, (-1, 3)), np.asarray(position_world, dtype=np.float64), yaw)
    return ((p_world - np.asarray(position_world)) @ optical_to_world(quaternion_xyzw)).reshape(shape)


def depth_points_planning(depth_m: np.ndarray, cam, position_world: np.ndarray, quaternion_xyzw: np.ndarray) -> np.ndarray:
    """The returns (< far) of a depth image (H, W) as points (P, 3) in the sample's planning frame."""
    from e2eplan.frames import world_to_planning
    from e2eplan.render.camera import optical_to_world

    hit = depth_m < cam.far - 1e-3
    p_opt = cam.pixel_rays_optical()[hit] * depth_m[hit][:, None]  # z-depth scales the z = 1 rays
    p_world = p_opt @ optical_to_world(quaternion_xyzw).T + np.asarray(position_world)
    return world_to_planning(p_world, np.asarray(position_world, dtype=np.float64), float(planning_yaw_of_attitude(quaternion_xyzw)))


def save_sample_png(
    dataset_path: str | os.PathLike, worlds_path: str | os.PathLike | None, png: str | os.PathLike, sample: int
) -> Path:
    """One sample and its labels, to check that image and labels agree: the depth image with the
    expert's Nλ constraint points and target cubes projected into it (left), and the planning
    frame seen from above and from the side (x forward, y left, z up) with the depth image's
    returns as grey dots, the cubes, the points, the goal and the camera's field of view."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    dataset_path, png = Path(dataset_path), Path(png)
    with open_dataset(dataset_path) as f:
        S = int(f["depth"].shape[0])
        if not 0 <= sample < S:
            raise ArtifactError(f"{dataset_path}: no sample {sample} (samples 0..{S - 1})")
        cam = dataset_camera(f)
        depth = depth_to_metres(f["depth"][sample], float(f["depth"].attrs.get("depth_scale", 0.001)))
        row = {name: f[name][sample] for name in ("position", "quaternion", "goal", "velocity", "label_points",
                                                  "label_box_center", "label_box_half", "label_primitive",
                                                  "split", "world", "expert")}
    points, centers, half = row["label_points"], row["label_box_center"], row["label_box_half"]
    corners_plan = cube_corners(centers, half)  # (Nλ, 8, 3)
    corners_opt = planning_to_optical(corners_plan, row["position"], row["quaternion"])
    points_opt = planning_to_optical(points, row["position"], row["quaternion"])
    uv_points = cam.project(points_opt)
    cloud = depth_points_planning(depth, cam, row["position"], row["quaternion"])

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6), dpi=110, layout="constrained",
                             gridspec_kw={"width_ratios": [1.35, 1.0, 1.0]})
    ax = axes[0]
    im = ax.imshow(depth, cmap="turbo", vmin=cam.near, vmax=cam.far, interpolation="nearest",
                   extent=(0, cam.width, cam.height, 0))
    colours = plt.get_cmap("viridis")(np.linspace(0.0, 1.0, len(points)))
    for i in range(len(points)):
        z = corners_opt[i, :, 2]
        uv = cam.project(corners_opt[i])
        for a, b in CUBE_EDGES:
            if z[a] > cam.near and z[b] > cam.near:
                ax.plot(uv[[a, b], 0], uv[[a, b], 1], "-", color=colours[i], lw=0.8, alpha=0.8)
    front = points_opt[:, 2] > cam.near
    ax.scatter(uv_points[front, 0], uv_points[front, 1], c=colours[front], s=16, edgecolors="white", linewidths=0.6, zorder=5)
    ax.set_xlim(0, cam.width)
    ax.set_ylim(cam.height, 0)
    ax.set_xticks([])
    ax.set_yticks([])
    split_names = ("train", "val", "test")
    ax.set_title(f"sample {sample} (expert row {int(row['expert'])}, world {int(row['world'])}, "
                 f"{split_names[int(row['split'])]}, primitive {int(row['label_primitive'])})\n"
                 f"constraint points (dots) and cubes projected; colour: order along the trajectory", fontsize=8)
    fig.colorbar(im, ax=ax, shrink=0.8, pad=0.01).set_label("z-depth (m)", fontsize=8)

    reach = max(4.0, float(np.max(np.abs(points[:, :2]))) * 1.25, float(np.linalg.norm(row["goal"][:2])) * 1.1)
    z_world = cloud[:, 2] + float(row["position"][2])  # planning z is world z less the start height
    ceiling = np.inf
    if worlds_path is not None:
        from e2eplan.world.io import read_worlds

        records = read_worlds(worlds_path)
        if int(row["world"]) < len(records):
            ceiling = float(records[int(row["world"])].world.size[2])
    obstacles = (z_world > 0.1) & (z_world < ceiling - 0.1)  # neither ground nor ceiling
    near_cloud = cloud[obstacles & (np.linalg.norm(cloud[:, :2], axis=1) < reach * 1.2)]
    band = float(np.max(np.abs(centers[:, 1])) + np.max(half)) + 0.5  # the side view shows returns beside the cubes only
    half_h, half_v = np.radians(cam.hfov_deg / 2.0), np.radians(cam.vfov_deg / 2.0)
    for ax, (i, j), name, fov in ((axes[1], (0, 1), "top view (x forward, y left)", half_h),
                                   (axes[2], (0, 2), "side view (x forward, z up)", half_v)):
        shown = near_cloud if j == 1 else near_cloud[np.abs(near_cloud[:, 1]) < band]
        ax.scatter(shown[:, i], shown[:, j], s=1.0, c="0.55", linewidths=0, label="depth returns (obstacles)")
        for k in range(len(points)):
            h = float(half[k])
            ax.add_patch(Rectangle((centers[k, i] - h, centers[k, j] - h), 2 * h, 2 * h, fill=False,
                                   ec=colours[k], lw=0.8, alpha=0.8))
        ax.scatter(points[:, i], points[:, j], c=colours, s=14, edgecolors="black", linewidths=0.4, zorder=5,
                   label="constraint points")
        ax.plot([0.0], [0.0], "o", color="tab:blue", ms=5, label="camera")
        ax.plot([row["goal"][i]], [row["goal"][j]], "*", color="tab:red", ms=11, mec="black", mew=0.5, label="goal")
        for sgn in (-1.0, 1.0):
            ax.plot([0.0, reach * np.cos(fov)], [0.0, sgn * reach * np.sin(fov)], ":", color="tab:blue", lw=0.9)
        ax.set_xlim(-0.1 * reach, reach)
        ax.set_ylim(-0.55 * reach, 0.55 * reach)
        ax.set_aspect("equal")
        ax.set_title(f"planning frame, {name}\ndotted: field of view (untilted)" + ("" if j == 1 else f"; returns within |y| < {band:.1f} m"), fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_xlabel("x (m)", fontsize=7)
        ax.set_ylabel(("y" if j == 1 else "z") + " (m)", fontsize=7)
    axes[1].legend(loc="lower right", fontsize=6, markerscale=1.5, framealpha=0.85)
    return _save_figure(fig, png, f"{dataset_path.name}: sample {sample} with its labels; cubes: half side label_box_half about "
                        "label_box_center (planning frame)")
