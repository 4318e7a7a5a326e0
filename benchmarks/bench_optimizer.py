"""Benchmark of the corridor optimizer (numba L-BFGS path; optional torch Newton path).

Prints, first, the dense feasibility beside the single-solve time for N = 4 and 5 pieces,
ρ = 10 and 1000, for the current objective and for the old one (between-points weight 0, the
constraint points only, and the true limits in the penalty, limit_margin 0; "old" in the table): each solution sampled ``--dense`` (64) times per
piece against the cubes of the constraint points around each sample (the union of the two
cubes, as the dense check) — the shares of problems whose worst cube excess is ≤ 1 cm and ≤ 2 cm,
the worst excess, and the largest relative excess of a dynamic limit (speed, acceleration,
thrust, tilt angle); then the median wall time of one full ``plan_in_cubes`` solve (N = 4,
λ = 5) on one core, with iteration counts and the shares converged / feasible; the time of one
objective + gradient evaluation inside the kernel; solves per second of
``plan_in_cubes_batch`` for batches of 1, 3, 64 and 256 (on one core and on all cores numba is
allowed).

    python benchmarks/bench_optimizer.py [--problems 200] [--limit-samples K] [--memory M]
                                         [--dense 64] [--torch]

The single solves run on one thread (``numba.set_num_threads(1)``, the same as
NUMBA_NUM_THREADS=1 for this code); the batches on 1 and on all threads numba may use. The
machine is often shared: compare figures from one run only.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numba
import numpy as np

from e2eplan.opt import SolverOptions, kernels, plan_in_cubes, plan_in_cubes_batch
from e2eplan.opt.config import Limits

try:
    from e2eplan.opt import problem
except ImportError:  # the code before the shared problem module
    from e2eplan.opt import planner as problem

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "opt"))
from corridors import feasible_corridor  # noqa: E402


def corridor(rng, n_pieces=4, lam=5):
    """A known-feasible corridor around a slow reference trajectory (the tests' generator)."""
    return feasible_corridor(rng, n_pieces, lam)[:4]


def dense_excess(coeffs, T, head, centers, half, limits, samples):
    """Worst cube excess (m, ≥ 0) and worst relative limit excess (≥ 0) of one solution at
    ``samples`` + 1 samples per piece (the dense check's rule for the cubes, exact norms)."""
    from e2eplan.opt import objective

    d = objective.dense_violations(coeffs, T, head, centers, half, limits, samples)
    s = np.arange(samples + 1) / samples
    from e2eplan.traj import poly
    from e2eplan.traj.flatness import GRAVITY

    vel = poly.sample_pieces(coeffs, T, s, 1)
    acc = poly.sample_pieces(coeffs, T, s, 2)
    f = acc + np.array([0.0, 0.0, GRAVITY])
    fn = np.linalg.norm(f, axis=-1)
    tilt = np.degrees(np.arccos(np.clip(f[..., 2] / np.maximum(fn, 1e-12), -1.0, 1.0)))
    rel = max(np.linalg.norm(vel, axis=-1).max() / limits.v_max - 1.0,
              np.linalg.norm(acc, axis=-1).max() / limits.a_max - 1.0,
              fn.max() / limits.thrust_max - 1.0, 1.0 - fn.min() / limits.thrust_min,
              tilt.max() / limits.tilt_max_deg - 1.0, 0.0)
    return d["cube"], rel


def dense_table(args, over) -> None:
    """The dense-feasibility shares and single-solve times, current and old objective."""
    import dataclasses

    limits = Limits()
    variants = [("current", SolverOptions(**over))]
    names = {f.name for f in dataclasses.fields(SolverOptions)}
    if "weight_between" in names:  # the objective before optimizer II: points only, true limits
        old = {"weight_between": 0.0, **({"limit_margin": 0.0} if "limit_margin" in names else {})}
        variants.append(("old", SolverOptions(**{**over, **old})))
    print(f"dense feasibility, {args.dense} samples per piece, {args.problems} corridors each, "
          f"one core; single-solve time in ms")
    print(f"{'N':>2} {'rho':>5} {'objective':>9} | {'<=1cm':>6} {'<=2cm':>6} {'worst cm':>8} "
          f"{'lim<=1%':>7} {'worst lim%':>10} | {'median ms':>9} {'/ old':>6} {'p90 ms':>7} {'conv':>5} "
          f"{'cost':>8}")
    numba.set_num_threads(1)
    for n_pieces in (4, 5):
        rng = np.random.default_rng(1)
        probs = [feasible_corridor(rng, n_pieces, 5)[:4] for _ in range(args.problems)]
        for rho in (10.0, 1000.0):
            # the variants alternate problem by problem, so that a change of the machine's load
            # during the run hits every variant alike (their time ratio is the figure to quote)
            rows = {name: ([], [], [], [], []) for name, _ in variants}
            for _, opts in variants:
                plan_in_cubes(*probs[0], rho=rho, options=opts, pieces=n_pieces)
            for p in probs:
                for name, opts in variants:
                    cube, lim, times, conv, costs = rows[name]
                    t0 = time.perf_counter()
                    r = plan_in_cubes(*p, rho=rho, options=opts, pieces=n_pieces)
                    times.append(time.perf_counter() - t0)
                    conv.append(r.converged)
                    costs.append(r.cost)
                    c, rel = dense_excess(r.coeffs, r.T, p[0], p[2], p[3], limits, args.dense)
                    cube.append(c)
                    lim.append(rel)
            medians = {name: 1e3 * np.median(rows[name][2]) for name, _ in variants}
            for name, _ in variants:
                cube, lim, times, conv, costs = (np.array(a) for a in rows[name])
                times = times * 1e3
                ratio = (f" {medians[name] / medians['old']:5.2f}x" if name != "old" and "old" in rows
                         else "      ")
                print(f"{n_pieces:>2} {rho:>5.0f} {name:>9} | {np.mean(cube <= 0.01):6.3f} "
                      f"{np.mean(cube <= 0.02):6.3f} {100 * cube.max():8.2f} "
                      f"{np.mean(lim <= 0.01):7.3f} {100 * lim.max():10.2f} | "
                      f"{np.median(times):9.3f}{ratio} {np.percentile(times, 90):7.3f} "
                      f"{np.mean(conv):5.3f} {np.median(costs):8.1f}", flush=True)


def eval_time_us(head, tail, centers, half, options, reps=20000):
    """CPU time of one objective + gradient evaluation inside compiled code (no dispatch)."""
    from numba import njit

    hb, tb, cb, hfb, lam = problem.prepare_batch(head[None], tail[None], centers[None],
                                                 half[None], 4)
    q0, T0 = problem.warm_start(hb, tb, cb, 4, options)
    x = problem.pack_x(q0, T0, options)[0]
    prm = problem.pack_params(Limits(), options, 10.0, lam)

    @njit
    def loop(n, x, h, t, c, hf, prm):
        g = np.empty(x.shape[0])
        data = (4, h, t, c, hf, prm, kernels.work_arrays(4))
        s = 0.0
        for _ in range(n):
            f, e = kernels.cost_grad(x, data, g)
            s += f
        return s

    loop(1, x, hb[0], tb[0], cb[0], hfb[0], prm)
    t0 = time.process_time()
    loop(reps, x, hb[0], tb[0], cb[0], hfb[0], prm)
    return (time.process_time() - t0) / reps * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=200)
    ap.add_argument("--limit-samples", type=int, default=None,
                    help="SolverOptions.limit_samples (default: the options' default)")
    ap.add_argument("--memory", type=int, default=None,
                    help="SolverOptions.memory, the L-BFGS pairs (default: the options' default)")
    ap.add_argument("--dense", type=int, default=64,
                    help="samples per piece of the dense-feasibility table")
    ap.add_argument("--torch", action="store_true", help="also time the torch Newton path")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    probs = [corridor(rng) for _ in range(max(args.problems, 256))]
    over = {k: v for k, v in (("limit_samples", args.limit_samples), ("memory", args.memory))
            if v is not None}
    options = SolverOptions(**over)
    print(f"options: limit_samples {options.limit_samples}  memory {options.memory}  "
          f"max_iterations {options.max_iterations}")
    t0 = time.perf_counter()
    plan_in_cubes(*probs[0], options=options)
    print(f"first call (numba compile or cache load): {time.perf_counter() - t0:.2f} s")
    dense_table(args, over)
    t0 = time.perf_counter()
    plan_in_cubes_batch(*(np.stack(a) for a in zip(*probs[:2])), options=options)
    print(f"first batch call (numba compile or cache load): {time.perf_counter() - t0:.2f} s")

    numba.set_num_threads(1)
    times, its, conv, feas, costs = [], [], [], [], []
    for p in probs[:args.problems]:
        t0 = time.perf_counter()
        r = plan_in_cubes(*p, options=options)
        times.append(time.perf_counter() - t0)
        its.append(r.iterations)
        conv.append(r.converged)
        feas.append(r.feasible)
        costs.append(r.cost)
    times = np.array(times) * 1e3
    print(f"single solve, N=4, lam=5, one core, {args.problems} corridors:")
    print(f"  time ms: median {np.median(times):.3f}  p10 {np.percentile(times, 10):.3f}  "
          f"p90 {np.percentile(times, 90):.3f}")
    print(f"  iterations: median {np.median(its):.0f}  p90 {np.percentile(its, 90):.0f}  "
          f"max {np.max(its)}")
    print(f"  converged {np.mean(conv):.3f}  feasible (dense check <= "
          f"{options.feasibility_tol} ) {np.mean(feas):.3f}  median cost {np.median(costs):.2f}")
    t_eval = eval_time_us(*probs[0], options)
    print(f"  one objective+gradient evaluation: {t_eval:.2f} us "
          f"(x ~{np.median(its):.0f} iterations x ~2.0 evaluations per iteration, as last instrumented)")
    zero = SolverOptions(**over, max_iterations=0)
    r0 = plan_in_cubes(*probs[0], options=zero)
    t0 = time.perf_counter()
    for p in probs[:100]:
        plan_in_cubes(*p, options=zero)
    print(f"  Python wrapper + warm start + dense check (0 iterations): "
          f"{(time.perf_counter() - t0) / 100 * 1e3:.3f} ms  (status {r0.status})")

    n_cores = numba.config.NUMBA_NUM_THREADS
    for threads in sorted({1, n_cores}):
        numba.set_num_threads(threads)
        for B in (1, 3, 64, 256):
            batch = [np.stack(a) for a in zip(*probs[:B])]
            reps = max(1, 256 // B)
            plan_in_cubes_batch(*batch, options=options)  # untimed: first-call costs stay out of the figure
            t0 = time.perf_counter()
            for _ in range(reps):
                rb = plan_in_cubes_batch(*batch, options=options)
            dt = (time.perf_counter() - t0) / reps
            print(f"batch B={B:4d} threads={threads}: {B / dt:8.0f} solves/s  "
                  f"iterations median {np.median(rb.iterations):.0f}  "
                  f"converged {rb.converged.mean():.3f}  feasible {rb.feasible.mean():.3f}")

    if args.torch:
        import torch

        for B in (3, 64):
            batch = [np.stack(a) for a in zip(*probs[:B])]
            plan_in_cubes_batch(*batch, backend="torch", options=options)  # untimed first call
            t0 = time.perf_counter()
            rb = plan_in_cubes_batch(*batch, backend="torch", options=options)
            dt = time.perf_counter() - t0
            dev = "cuda" if torch.cuda.is_available() else "cpu"
            print(f"torch Newton B={B} on {dev}: {B / dt:.1f} solves/s, iterations median "
                  f"{np.median(rb.iterations):.0f}, converged {rb.converged.mean():.3f}, "
                  f"feasible {rb.feasible.mean():.3f}")


if __name__ == "__main__":
    main()
