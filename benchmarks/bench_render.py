"""Depth rendering throughput at 160 x 96 on one core, both renderers, and the dataset's bytes per image.

    python benchmarks/bench_render.py [--images 300] [--samples 256] [--seed 0]

Renders ``--images`` poses in a default 50 x 50 x 6 m world (gen-worlds defaults) with each
renderer (PyBullet TinyRenderer; Open3D RaycastingScene with 1 thread), prints images/s (wall
clock, and per CPU-second of this process, which a busy machine disturbs less), the
agreement of the two (median / p90 / p99 absolute difference, share of pixels > 5 cm apart),
and then renders a small dataset of ``--samples`` straight-line experts with the render-dataset
stage to report its bytes per image (depth storage and whole file).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402


def random_poses(rng: np.random.Generator, world, n: int, clearance: float = 0.3) -> list[tuple[np.ndarray, np.ndarray]]:
    """Free-space poses (≥ ``clearance`` from every obstacle) over the area, 1–4 m up, any yaw,
    flatness attitudes of random accelerations."""
    from e2eplan.frames import flatness_quaternion
    from e2eplan.geometry import signed_distance

    size = world.size
    out = []
    while len(out) < n:
        p = np.array([rng.uniform(1, size[0] - 1), rng.uniform(1, size[1] - 1), rng.uniform(1.0, 4.0)])
        if signed_distance(world, p[None])[0] < clearance:
            continue
        a = rng.uniform(-3, 3, 3)
        out.append((p, flatness_quaternion(a, rng.uniform(-np.pi, np.pi))))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, default=300)
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    from e2eplan.config import load_params
    from e2eplan.render.base import RENDERERS, make_renderer
    from e2eplan.world.generate import generate_world

    params = load_params(cwd=Path(tempfile.gettempdir()))
    cam = params.common.camera
    world = generate_world(params.gen_worlds, 0)
    print(f"world: {len(world.columns)} columns, {len(world.rings)} rings, {world.size.tolist()} m; "
          f"camera {cam.width}x{cam.height}, hfov {cam.hfov_deg:g}°")
    poses = random_poses(np.random.default_rng(args.seed), world, args.images)
    import open3d  # noqa: F401  (imports outside the timed scene builds)
    from e2eplan.render.pybullet_renderer import import_pybullet

    import_pybullet()  # without its build-time banner

    images = {}
    for kind in RENDERERS:
        t0 = time.perf_counter()
        r = make_renderer(kind, world, cam, threads=1)
        build = time.perf_counter() - t0
        r.render(*poses[0])
        t0, c0 = time.perf_counter(), time.process_time()
        images[kind] = np.stack([r.render(p, q) for p, q in poses])
        dt, cpu = time.perf_counter() - t0, time.process_time() - c0
        r.close()
        print(f"{kind:9s}: {args.images / dt:7.1f} images/s wall ({dt / args.images * 1e3:.2f} ms each), "
              f"{args.images / cpu:7.1f} images per CPU-second; scene build {build * 1e3:.0f} ms")
    diff = np.abs(images["pybullet"] - images["open3d"])
    med, p90, p99 = np.percentile(diff, [50, 90, 99])
    print(f"agreement over {diff.size} px: median {med * 1e3:.3f} mm, p90 {p90 * 1e3:.2f} mm, p99 {p99 * 1e3:.1f} mm, "
          f"> 5 cm: {np.mean(diff > 0.05) * 100:.3f} % (silhouette edges), max {diff.max():.2f} m")

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the repository root, for the tests' helpers
    from tests.support.render_synthetic import make_primitives, save_experts, straight_experts

    import h5py

    from e2eplan.render.stage import main as render_main
    from e2eplan.world.stage import main as worlds_main

    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        worlds = worlds_main(load_params(cwd=d, overrides=["gen_worlds.count=4"]), d / "worlds.h5", quiet=True)
        per_world = max(1, args.samples // 4)
        experts = save_experts(d / "experts.h5", straight_experts(worlds, rows_per_world=per_world, seed=args.seed), worlds)
        prims = make_primitives(experts, d / "primitives.h5", k=4)
        t0 = time.perf_counter()
        out = render_main(load_params(cwd=d), worlds, experts, prims, d / "dataset.h5", quiet=True)
        dt = time.perf_counter() - t0
        with h5py.File(out) as f:
            S = f["depth"].shape[0]
            storage = f["depth"].id.get_storage_size()
        size = out.stat().st_size
        print(f"dataset: {S} samples in {dt:.1f} s ({S / dt:.0f} images/s incl. I/O), depth {storage / S:,.0f} B/image "
              f"(raw {cam.width * cam.height * 2:,} B), file {size / S:,.0f} B/image")


if __name__ == "__main__":
    main()
