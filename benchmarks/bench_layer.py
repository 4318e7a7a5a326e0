"""Forward/backward time and memory of CubeTrajectoryLayer: implicit vs unrolled gradients.

    python benchmarks/bench_layer.py [--batches 64 256] [--unroll-iterations 80] [--threads 1]

For each batch size and backward mode, in a fresh subprocess: forward time (solve + polish, or
the unrolled Newton iterations), backward time of a loss on (q, T), the process's peak RSS growth over the
forward and backward passes (after a warm-up; torch.func, which the unroll uses, refuses
saved-tensor hooks, so the graph cannot be counted tensor by tensor), and the share of converged samples.
Problems: noisy S-bend corridors of 20 cubes (N = 4, λ = 5), float64.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time


def _one(batch: int, mode: str, unroll_iterations: int, threads: int) -> dict:
    import resource

    import torch

    torch.set_num_threads(threads)
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests", "layer"))
    from layer_cases import bent_corridor

    from e2eplan.opt.layer import CubeTrajectoryLayer

    head, centers, half = bent_corridor(batch, seed=11)
    layer = CubeTrajectoryLayer(backward=mode, unroll_iterations=unroll_iterations)
    # warm up on the same batch (numba compilation or cache load of the path this batch size
    # takes — serial up to 7 problems, parallel beyond — and torch kernels)
    layer(head, None, centers.clone().requires_grad_(True), half)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    c = centers.clone().requires_grad_(True)
    h = half.clone().requires_grad_(True)
    t0 = time.perf_counter()
    q, T, info = layer(head, None, c, h)
    loss = (q**2).sum() + T.sum()
    t1 = time.perf_counter()
    loss.backward()
    t2 = time.perf_counter()
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {
        "batch": batch,
        "mode": mode,
        "iterations": unroll_iterations,
        "forward_s": t1 - t0,
        "backward_s": t2 - t1,
        "peak_rss_growth_MB": (rss1 - rss0) / 1024,
        "converged": float(info.converged.double().mean()),
        "grad_finite": bool(torch.isfinite(c.grad).all()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batches", type=int, nargs="+", default=[64, 256])
    ap.add_argument("--unroll-iterations", type=int, default=80)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--modes", nargs="+", default=["implicit", "unroll"], choices=["implicit", "unroll"])
    ap.add_argument("--memory-budget-gb", type=float, default=8.0,
                    help="cap the unroll's iterations so that its graph stays below this (≈1.3 MB per sample-iteration)")
    ap.add_argument("--child", nargs=2, metavar=("BATCH", "MODE"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(_one(int(args.child[0]), args.child[1], args.unroll_iterations, args.threads)))
        return
    rows = []
    for batch in args.batches:
        iters = min(args.unroll_iterations, int(args.memory_budget_gb * 1024 / (1.3 * batch)))
        if iters < args.unroll_iterations:
            print(f"B={batch}: unroll capped at {iters} iterations to stay within {args.memory_budget_gb} GB "
                  f"(time and memory grow linearly with iterations, so the ratios below are lower bounds)")
        for mode in args.modes:
            cmd = [sys.executable, __file__, "--child", str(batch), mode, "--unroll-iterations",
                   str(iters), "--threads", str(args.threads)]
            env = {**os.environ, "NUMBA_NUM_THREADS": str(args.threads)}
            out = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True).stdout
            rows.append(json.loads(out.strip().splitlines()[-1]))
            r = rows[-1]
            print(f"B={batch:4d} {mode:8s} forward {r['forward_s']:7.2f} s  backward {r['backward_s']:7.3f} s  "
                  f"peak RSS +{r['peak_rss_growth_MB']:8.1f} MB  "
                  f"converged {r['converged']:.0%}", flush=True)
    print()
    for batch in args.batches if set(args.modes) == {"implicit", "unroll"} else ():
        imp = next(r for r in rows if r["batch"] == batch and r["mode"] == "implicit")
        unr = next(r for r in rows if r["batch"] == batch and r["mode"] == "unroll")
        print(f"B={batch}: backward implicit is {unr['backward_s'] / max(imp['backward_s'], 1e-9):.1f}x faster "
              f"and its peak memory growth is {unr['peak_rss_growth_MB'] / max(imp['peak_rss_growth_MB'], 1.0):.1f}x smaller than unrolled "
              f"({unr['iterations']} Newton iterations); forward+backward {(unr['forward_s'] + unr['backward_s']) / (imp['forward_s'] + imp['backward_s']):.1f}x")


if __name__ == "__main__":
    main()
