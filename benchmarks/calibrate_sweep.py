"""Calibrate the speed sweep's time weights ρ on the VAL worlds (never test): does each limit bind?

The classical planner flies seeded episodes on every val world at each speed limit of the sweep,
for a few candidate ρ per limit, with the bench's latency in the loop (``bench.latency``; for
'fixed', the classical planner's latency is first calibrated here as the bench does, unless
``--latency-ms`` gives it). Per (limit, ρ) it prints the success and the mean speed (path length /
flight time), the mean and median speed on open stretches (clearance above
``bench.open_clearance``, away from start and goal) and the largest speed, and then the smallest
candidate ρ per limit under which the open-stretch speed reaches ``--target`` (60 %) of the limit,
as a ``bench.sweep_rho`` setting.

Candidates: ``--factors`` multiples of the scaling rule ρ(v) = common.rho · (v / v_max)^6 (speed
∝ ρ^{1/6}: ×4 ρ is ×1.26 speed, ×16 is ×1.59; see e2eplan/bench/config.py), or ``--rho`` values
for every limit.

    python benchmarks/calibrate_sweep.py --worlds worlds.h5 [--preset default] [--seeds 2]
        [--factors 1 4 16] [--rho ...] [--speeds 2 4 6 8] [--workers 2] [--latency-ms X] [--set k=v ...]
"""

from __future__ import annotations

import argparse
import math
import sys
import time


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", default="worlds.h5", help="worlds.h5 (its val worlds are flown)")
    ap.add_argument("--preset", default="default")
    ap.add_argument("--params", default=None, help="a params file (instead of the preset's defaults)")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--speeds", type=float, nargs="+", default=None, help="speed limits (default: bench.speed_limits)")
    ap.add_argument("--factors", type=float, nargs="+", default=[1.0, 4.0, 16.0],
                    help="candidate ρ as multiples of the ρ ∝ v^6 rule")
    ap.add_argument("--rho", type=float, nargs="+", default=None, help="candidate ρ for every limit (instead of --factors)")
    ap.add_argument("--seeds", type=int, default=2, help="episodes per val world and candidate")
    ap.add_argument("--target", type=float, default=0.6, help="share of the limit the open-stretch speed must reach")
    ap.add_argument("--latency-ms", type=float, default=None, help="the classical planner's fixed latency (default: calibrate)")
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args(argv)

    import dataclasses

    from e2eplan.bench.calibrate import calibration_worlds, latency_by_flight, sweep_calibration
    from e2eplan.bench.config import sweep_rho_at
    from e2eplan.config import load_params

    params = load_params(preset=None if args.params else args.preset, params_file=args.params, overrides=args.overrides)
    b = params.bench
    speeds = args.speeds or list(b.speed_limits)
    names = calibration_worlds(args.worlds)
    v0, rho0 = float(params.common.limits.v_max), float(params.common.rho)
    rule = dataclasses.replace(b, sweep_rho=())
    if b.latency == "fixed":
        fixed = args.latency_ms
        if fixed is None:
            t0 = time.perf_counter()
            ms, flown = latency_by_flight(params, args.worlds, names, b.latency_calls)
            fixed = float(sorted(ms)[len(ms) // 2]) if ms.size else 0.0
            print(f"classical latency p50 {fixed:.2f} ms over {ms.size} calls ({', '.join(flown)}; {time.perf_counter() - t0:.0f} s)")
        params = dataclasses.replace(params, sim=dataclasses.replace(params.sim, latency_ms=float(fixed)))
    cells = [(v, r) for v in speeds for r in (args.rho or [f * sweep_rho_at(rule, v, rho0, v0) for f in args.factors])]
    print(f"val worlds {', '.join(names)}; {args.seeds} seeds each; latency {b.latency}"
          + (f" {params.sim.latency_ms:.2f} ms" if b.latency == "fixed" else "") + f"; {len(cells)} cells")
    t0 = time.perf_counter()
    rows = sweep_calibration(params, args.worlds, names, cells, args.seeds, workers=args.workers, quiet=False)
    print(f"flown in {time.perf_counter() - t0:.0f} s\n")
    print(f"{'limit':>6} {'rho':>10} {'reached':>8} {'mean':>6} {'open':>6} {'median':>6} {'max':>6} {'open/limit':>10}")
    for c in rows:
        print(f"{c.speed_limit:6.1f} {c.rho:10.4g} {c.reached:>4}/{c.episodes:<3} {c.mean_speed:6.2f} {c.open_speed:6.2f} "
              f"{c.open_median:6.2f} {c.max_speed:6.2f} {100 * c.open_ratio:9.0f}%")
    chosen, short = [], []
    for v in speeds:
        cand = sorted((c for c in rows if c.speed_limit == v), key=lambda c: c.rho)
        ok = [c for c in cand if math.isfinite(c.open_ratio) and c.open_ratio >= args.target]
        pick = ok[0] if ok else max(cand, key=lambda c: (c.open_ratio if math.isfinite(c.open_ratio) else -1, -c.rho))
        chosen.append(pick.rho)
        if not ok:
            short.append(f"{v:g} m/s (best {100 * pick.open_ratio:.0f} % at ρ = {pick.rho:.4g})")
    print("\nsuggested: --set bench.sweep_rho=[" + ",".join(f"{r:.6g}" for r in chosen) + "]"
          + f"  (bench.speed_limits=[{','.join(f'{v:g}' for v in speeds)}])")
    if short:
        print(f"no candidate reached {100 * args.target:.0f} % of the limit at: " + "; ".join(short) + " — try larger --factors")
    return 0


if __name__ == "__main__":
    sys.exit(main())
