"""Depth-gate latency, numpy reference against the compiled path, on one thread.

    python benchmarks/bench_gate.py --dataset dataset.h5 --model model.h5 --primitives primitives.h5 \
        [--split val] [--images 200] [--repeats 5] [--ks 1 6 16] [--top-k 16]

The candidates are real: ``LearnedPlanner.from_files(model, primitives, top_k=--top-k)`` plans each
of the first ``--images`` depth images of ``--split`` (with its state) and every batch it hands its
gate is recorded (coeffs (k, N, 6, 3), durations, pose). Then, per image, interleaved, each path's
``set_image`` on that image and its ``check`` of the first k candidates of the image's first batch
(k of ``--ks``; batches smaller than k are tiled), each call ``--repeats`` times → p50 / p90 in
µs. ``screen`` is ``sample_status`` of 15 corridors' centres (the planner's fallback screening).
Every compiled verdict is compared with the numpy one (a mismatch stops the run).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"  # one core (before numpy, torch or numba load)


def _record(args):
    """→ (depth images float32 (n, H, W), first gate batch per image [(coeffs, T, R, t)], the gate)."""
    import numpy as np
    import torch

    torch.set_num_threads(1)
    from e2eplan.model.planner import LearnedPlanner, check_depth
    from e2eplan.render.dataset_io import read_dataset
    from e2eplan.world.io import SPLITS

    planner = LearnedPlanner.from_files(args.model, args.primitives, top_k=args.top_k)
    gate = planner.gate
    calls: list = []
    check = gate.check

    def recording(coeffs, durations, R, t, *a, **kw):
        calls.append((np.array(coeffs), np.array(durations), np.array(R), np.array(t)))
        return check(coeffs, durations, R, t, *a, **kw)

    gate.check = recording
    ds = read_dataset(args.dataset)
    rows = np.flatnonzero(ds.split == SPLITS.index(args.split))[: args.images]
    images, batches = [], []
    shape = (planner.net.arch.height, planner.net.arch.width)
    for r in rows:
        calls.clear()
        planner.plan(ds.depth_m(r), ds.velocity[r], ds.acceleration[r], ds.goal[r])
        if calls:
            images.append(check_depth(ds.depth_m(r), shape))
            batches.append(calls[0])
    del gate.check
    return images, batches, gate


def _tile(batch, k: int):
    import numpy as np

    c, T, R, t = batch
    idx = np.arange(k) % c.shape[0]
    return np.ascontiguousarray(c[idx]), np.ascontiguousarray(T[idx]), R, t


def _timed(fn, repeats: int, out: list) -> None:
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        fn()
        out.append((time.perf_counter_ns() - t0) / 1e3)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--model", required=True)
    ap.add_argument("--primitives", required=True)
    ap.add_argument("--split", default="val", choices=("train", "val", "test"))
    ap.add_argument("--images", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--ks", type=int, nargs="+", default=[1, 6, 16])
    ap.add_argument("--top-k", type=int, default=16)
    ap.add_argument("--json", default="", help="also write the figures here")
    args = ap.parse_args(argv)

    import numpy as np

    from e2eplan.model.gate import DepthGate

    images, batches, planner_gate = _record(args)
    gates = {name: DepthGate(planner_gate.camera, planner_gate.settings, compiled=name == "compiled") for name in ("numpy", "compiled")}
    rng = np.random.default_rng(0)
    screen = [rng.normal(size=(15, 5, 3)) * [1.0, 0.5, 2.0] + [0.0, 0.0, 3.0] for _ in images]
    for g in gates.values():  # warm-up: numba's cache load or compile, numpy's first calls
        for d, b in list(zip(images, batches))[:10]:
            g.set_image(d)
            for k in args.ks:
                g.check(*_tile(b, k))
    lat = {name: {part: [] for part in ["set_image", *[f"check k={k}" for k in args.ks], "screen"]} for name in gates}
    sizes = []
    for d, b, pts in zip(images, batches, screen):
        results = {}
        for name, g in gates.items():
            _timed(lambda: g.set_image(d), args.repeats, lat[name]["set_image"])
            for k in args.ks:
                inp = _tile(b, k)
                _timed(lambda: g.check(*inp), args.repeats, lat[name][f"check k={k}"])
                res = g.check(*inp)
                results[name, k] = (res.safe, res.safe_until, res.unknown, g.last_samples()[2])
            _timed(lambda: g.sample_status(pts), args.repeats, lat[name]["screen"])
            results[name, "screen"] = (g.sample_status(pts),)
        for key in [*args.ks, "screen"]:
            for x, y in zip(results["numpy", key], results["compiled", key]):
                if not np.array_equal(x, y):
                    sys.exit(f"bench_gate: compiled and numpy differ at k = {key}")
        sizes.append(b[1].shape)
    out = {"images": len(images), "repeats": args.repeats, "pieces": int(sizes[0][1]) if sizes else 0,
           "batch_k_median": float(np.median([s[0] for s in sizes])) if sizes else 0.0,
           "samples_per_trajectory_dt": planner_gate.settings.dt,
           "us": {name: {part: {"p50": float(np.percentile(v, 50)), "p90": float(np.percentile(v, 90))} for part, v in parts.items()}
                  for name, parts in lat.items()}}
    print(f"{out['images']} {args.split} images x {args.repeats} repeats, one thread; planner batches: k median "
          f"{out['batch_k_median']:.0f}, {out['pieces']} pieces (tiled to each k); times in us")
    print(f"{'part':<14}" + "".join(f"{name + ' p50':>14}{name + ' p90':>14}" for name in gates) + f"{'speed-up p50':>14}")
    for part in lat["numpy"]:
        n50 = out["us"]["numpy"][part]["p50"]
        row = "".join(f"{out['us'][name][part]['p50']:>14.1f}{out['us'][name][part]['p90']:>14.1f}" for name in gates)
        print(f"{part:<14}{row}{n50 / out['us']['compiled'][part]['p50']:>13.1f}x")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
