"""Throughput of the geometry module on a random 200-obstacle world (50 x 50 x 6 m), one core.

    python benchmarks/bench_geometry.py [--points 2000000] [--seed 0]

Prints points/s of the signed distance (fast path, numpy reference, torch), rays/s of the ray
cast (a 160 x 96 camera fan and random rays), boxes/s of the box tests, and the time of a 0.2 m
occupancy grid. Targets: >= 1e6 points/s for ``signed_distance``; 15k rays well under 1 s.
"""

from __future__ import annotations

import argparse
import os
import time

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402


def _best(fn, repeat: int = 3) -> float:
    """Best wall time of ``repeat`` calls (s)."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=2_000_000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    import torch

    import e2eplan.geometry as geo
    from e2eplan.geometry.testing import random_world, uniform_points

    torch.set_num_threads(1)
    world = random_world(args.seed, 100, 100)
    rng = np.random.default_rng(args.seed + 1)
    p = uniform_points(rng, world, args.points, margin=0.0)

    t0 = time.perf_counter()
    geo.signed_distance(world, p[:10])  # compile (or load the cached kernel) + index
    first = time.perf_counter() - t0
    t_index = _best(lambda: geo.build_sdf_index(world))
    index = geo.build_sdf_index(world)
    print(f"world: {world.columns.shape[0]} columns, {world.rings.shape[0]} rings, "
          f"size {world.size.tolist()}")
    print(f"first call (kernel load/compile + index): {first:.2f} s; index build "
          f"{t_index * 1e3:.1f} ms, {index.dims.tolist()} cells of {index.cell:.2f} m, "
          f"{index.mean_candidates:.2f} candidates/cell")

    t = _best(lambda: geo.signed_distance(world, p))
    print(f"signed_distance           {args.points / t:12.3e} points/s  ({args.points} points)")
    t = _best(lambda: geo.signed_distance(world, p, bounds=False))
    print(f"signed_distance bounds=F  {args.points / t:12.3e} points/s")
    t = _best(lambda: geo.signed_distance_and_grad(world, p))
    print(f"signed_distance_and_grad  {args.points / t:12.3e} points/s")
    q = p[:100_000]
    t = _best(lambda: geo.signed_distance_reference(world, q), repeat=1)
    print(f"signed_distance_reference {q.shape[0] / t:12.3e} points/s  (numpy brute force)")
    cols, cm, rings, rm, size = geo.pad_worlds([world] * 8)
    pt = torch.as_tensor(uniform_points(rng, world, 8 * 1024).reshape(8, 1024, 3),
                         dtype=torch.float32)
    t = _best(lambda: geo.signed_distance_torch_batched(cols, cm, rings, rm, size, pt))
    print(f"signed_distance_torch_batched {pt.shape[0] * pt.shape[1] / t:8.3e} points/s "
          "(float32, forward, B=8 x 1024)")

    w, h, hfov = 160, 96, np.pi / 2
    f = (w / 2) / np.tan(hfov / 2)
    u, v = np.meshgrid(np.arange(w) + 0.5 - w / 2, np.arange(h) + 0.5 - h / 2)
    dirs = np.stack([np.ones_like(u), -u / f, -v / f], axis=-1).reshape(-1, 3)  # body = world
    origin = np.broadcast_to([1.0, 25.0, 2.0], dirs.shape)
    geo.ray_cast(world, origin[:2], dirs[:2], 20.0)
    t = _best(lambda: geo.ray_cast(world, origin, dirs, 20.0))
    print(f"ray_cast camera {w}x{h}     {dirs.shape[0] / t:12.3e} rays/s  "
          f"({t * 1e3:.1f} ms per image)")
    ro = uniform_points(rng, world, 100_000, margin=0.0)
    rd = rng.normal(size=ro.shape)
    t = _best(lambda: geo.ray_cast(world, ro, rd, 20.0))
    print(f"ray_cast random           {ro.shape[0] / t:12.3e} rays/s")
    t = _best(lambda: geo.ray_cast_reference(world, origin, dirs, 20.0), repeat=1)
    print(f"ray_cast_reference camera {dirs.shape[0] / t:12.3e} rays/s  (numpy)")

    bc = uniform_points(rng, world, 10_000, margin=0.0)
    bh = rng.uniform(0.1, 1.0, 10_000)
    t = _best(lambda: geo.boxes_intersect(world, bc, bh, 0.25))
    flagged = geo.boxes_intersect(world, bc, bh, 0.25).mean()
    print(f"boxes_intersect           {bc.shape[0] / t:12.3e} boxes/s  (cubes 0.1-1 m half, "
          f"inflate 0.25, {flagged:.0%} flagged)")
    t = _best(lambda: geo.box_clearance(world, bc, bh))
    print(f"box_clearance             {bc.shape[0] / t:12.3e} boxes/s")

    t = _best(lambda: geo.occupancy_grid(world, 0.2, 0.25))
    occ, _ = geo.occupancy_grid(world, 0.2, 0.25)
    print(f"occupancy_grid 0.2 m      {t * 1e3:9.1f} ms  ({occ.size} cells, "
          f"{occ.mean():.1%} occupied)")
    t = _best(lambda: geo.occupancy_grid(world, 0.2, 0.25, conservative=True))
    print(f"occupancy_grid conservative {t * 1e3:7.1f} ms")


if __name__ == "__main__":
    main()
