"""Planner latency at batch 1 on one core, and training throughput of both modes.

    python benchmarks/bench_planner.py --model model.h5 --primitives primitives.h5 \
        --dataset dataset.h5 --worlds worlds.h5 [--plans 300] [--steps 6]

Latency (a subprocess with torch, numba and BLAS on 1 thread): ``LearnedPlanner.plan`` on val
depth images of the dataset with their states, after a warm-up; p50 / p90 of the network
(encoder, logits, top-k corridors), the optimisation (``plan_in_cubes_batch`` of the k corridors)
and the total (depth in → trajectory out), for top-1, top-3 and the unoptimised spline baseline.

Throughput (a subprocess with the default threads, 2 on this machine): training steps of the
default schedule's batch on train samples, after one warm-up step; samples/s of imitation and of
joint mode (the layer's solve, Newton polish and implicit backward included), and for joint the
share of the step spent in the layer's forward.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time


def _latency(args) -> dict:
    import numpy as np
    import torch

    torch.set_num_threads(1)
    from e2eplan.model.planner import LearnedPlanner
    from e2eplan.render.dataset_io import read_dataset

    ds = read_dataset(args.dataset)
    rows = np.flatnonzero(ds.split == 1)[: args.plans]
    out = {}
    for name, k, opt in (("top1", 1, True), ("top3", 3, True), ("spline", 1, False)):
        planner = LearnedPlanner.from_files(args.model, args.primitives, top_k=k, optimize=opt)
        for r in rows[:5]:  # warm-up: numba cache load, torch kernels
            planner.plan(ds.depth_m(r), ds.velocity[r], ds.acceleration[r], ds.goal[r])
        lat = {key: [] for key in ("network", "optimisation", "total")}
        ok = 0
        for r in rows:
            res = planner.plan(ds.depth_m(r), ds.velocity[r], ds.acceleration[r], ds.goal[r])
            ok += res.ok
            for key in lat:
                lat[key].append(res.latency_ms[key])
        out[name] = {key: {"p50": float(np.percentile(v, 50)), "p90": float(np.percentile(v, 90))} for key, v in lat.items()}
        out[name]["ok"] = ok / len(rows)
    out["plans"] = len(rows)
    return out


def _throughput(args) -> dict:
    import numpy as np
    import torch

    from e2eplan.config import load_params
    from e2eplan.opt.layer import CubeTrajectoryLayer
    from e2eplan.primitives.io import read_primitives
    from e2eplan.train import data as tdata
    from e2eplan.train.checkpoint import load_network
    from e2eplan.train.config import Mode
    from e2eplan.train.loop import DistContext, Objective, Trainer

    p = load_params(preset="default")
    lib = read_primitives(args.primitives)
    ds, worlds = tdata.read_inputs(args.dataset, args.worlds)
    radius = tdata.region_radius(lib.primitives, p.train.network.max_offset, p.train.network.h_max, p.common.drone_radius)
    train = tdata.load_split(ds, "train", worlds, radius)
    ctx = DistContext(0, 1, torch.device("cpu"))
    out = {"threads": torch.get_num_threads()}
    for mode in (Mode.IMITATION, Mode.JOINT):
        net, _ = load_network(args.model)
        net.train()
        layer = CubeTrajectoryLayer(pieces=p.common.pieces, lam=p.common.lam, limits=p.common.limits, rho=p.common.rho,
                                    polish_steps=p.train.layer_polish_steps,
                                    retry_iterations=p.train.layer_retry_iterations) if mode is Mode.JOINT else None
        objective = Objective(mode, p.train, p.common.drone_radius, p.common.rho, layer,
                              half_bounds=(net.arch.network.h_min, net.arch.network.h_max))
        trainer = Trainer(net, mode, p.train, objective, ctx)
        B = trainer.schedule.batch
        rng = np.random.default_rng(0)
        steps = args.steps if mode is Mode.IMITATION else max(2, args.steps // 3)
        layer_s, total_s = 0.0, 0.0
        for i in range(steps + 1):
            rows = rng.choice(len(train), B, replace=False)
            t0 = time.perf_counter()
            batch = train.batch(rows)
            if layer is not None:  # time the layer's forward inside the step
                t_layer = [0.0]
                orig = layer.forward

                def timed(*a, _orig=orig, _t=t_layer):
                    s = time.perf_counter()
                    r = _orig(*a)
                    _t[0] += time.perf_counter() - s
                    return r

                layer.forward = timed
            parts = objective(trainer.model, batch)
            trainer.opt.zero_grad()
            parts.total.backward()
            trainer.opt.step()
            if layer is not None:
                layer.forward = orig
            if i:  # the first step is a warm-up
                total_s += time.perf_counter() - t0
                layer_s += t_layer[0] if layer is not None else 0.0
        out[mode.value] = {"batch": B, "steps": steps, "samples_per_s": steps * B / total_s}
        if layer is not None:
            out[mode.value]["layer_forward_share"] = layer_s / total_s
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", required=True)
    ap.add_argument("--primitives", required=True)
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--worlds", required=True)
    ap.add_argument("--plans", type=int, default=300)
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--part", choices=("latency", "throughput"), default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.part == "latency":
        print(json.dumps(_latency(args)))
        return
    if args.part == "throughput":
        print(json.dumps(_throughput(args)))
        return
    results = {}
    one = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
    for part, env in (("latency", one), ("throughput", dict(os.environ))):
        proc = subprocess.run([sys.executable, __file__, *sys.argv[1:], "--part", part], env=env, capture_output=True, text=True)
        if proc.returncode:
            sys.exit(proc.stderr)
        results[part] = json.loads(proc.stdout.strip().splitlines()[-1])
    lat = results["latency"]
    print(f"planner latency, batch 1, one core, {lat['plans']} val images (ms, p50 / p90):")
    for name in ("top1", "top3", "spline"):
        r = lat[name]
        print(f"  {name:6s}  network {r['network']['p50']:.2f} / {r['network']['p90']:.2f}   optimisation {r['optimisation']['p50']:.2f} / "
              f"{r['optimisation']['p90']:.2f}   total {r['total']['p50']:.2f} / {r['total']['p90']:.2f}   ok {100 * r['ok']:.1f} %")
    thr = results["throughput"]
    print(f"training throughput ({thr['threads']} threads):")
    print(f"  imitation  {thr['imitation']['samples_per_s']:.1f} samples/s (batch {thr['imitation']['batch']})")
    j = thr["joint"]
    print(f"  joint      {j['samples_per_s']:.1f} samples/s (batch {j['batch']}; the layer's forward is {100 * j['layer_forward_share']:.0f} % of a step)")
    print(json.dumps(results))


if __name__ == "__main__":
    main()
