"""Benchmark of closed-loop flight: simulation speed, tracking errors, and the classical planner's
success and latency per replan by part.

1. physics + control alone (no camera, no planner): hover for 5 s and the 4 m/s MINCO reference of
   the tests (tests/sim/sim_cases.py) tracked by the PyBullet quadrotor — simulated s per wall s,
   and the tracking errors (RMS, max);
2. whole classical episodes (camera, map, search, corridor, MINCO, physics, control) on the worlds
   of one split, a few seeds each — success, collisions, flight time, speed, objective, simulated s
   per wall s of an episode, and the latency of each replan by part (map update, search, corridor,
   optimisation, verification, total) as p50 / p95.

Episodes are independent processes' work (``--workers N``: a spawn pool, one PyBullet client and
one renderer per episode), the pattern the bench stage uses. A warm-up episode loads the numba
caches first.

    python benchmarks/bench_sim.py [--worlds worlds.h5] [--split test] [--seeds 3] [--workers 1]
                                   [--preset default] [--png docs/flight.png] [--set k=v ...]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests" / "sim"))


def tracking(preset: str, overrides: list[str]) -> dict:
    from sim_cases import minco_reference

    from e2eplan.config import load_params
    from e2eplan.sim.loop import hover_trajectory, track

    sim = load_params(preset=preset, overrides=overrides).sim
    out = {}
    for name, ref in (("hover", hover_trajectory(np.array([5.0, 5.0, 2.0]), 0.0, 5.0)), ("minco_4ms", minco_reference(4.0))):
        track(hover_trajectory(np.zeros(3) + 1, 0.0, 0.1), sim)  # warm-up
        r = track(ref, sim)
        out[name] = {"rms_m": float(np.sqrt(np.mean(r.error ** 2))), "max_m": float(r.error.max()),
                     "sim_s": float(r.time[-1] - r.time[0]), "wall_s": r.wall_s}
    return out


def episode(job: tuple) -> dict:
    """One classical episode (module-level: picklable for the spawn pool)."""
    preset, overrides, worlds, name, seed = job
    from e2eplan.config import load_params
    from e2eplan.sim import stage
    from e2eplan.sim.loop import fly, fly_settings

    params = load_params(preset=preset, overrides=overrides)
    rec = stage.find_world(worlds, name)
    t0 = time.perf_counter()
    r = fly(rec.world, stage.planner_from_params("classical", params), seed, fly_settings(params), world_name=name)
    wall = time.perf_counter() - t0
    return {"world": name, "seed": seed, "rollout": r, "wall_s": wall}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=Path, default=None, help="worlds.h5 (default: generate the preset's)")
    ap.add_argument("--split", default="test")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--preset", default="default")
    ap.add_argument("--png", type=Path, default=None, help="draw the first reached episode here")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    a = ap.parse_args()
    print(f"closed-loop benchmark ({a.preset} settings, load {os.getloadavg()[0]:.2f})")

    tr = tracking(a.preset, a.overrides)
    print("physics + control alone (240 Hz physics and control, PyBullet DIRECT):")
    for name, t in tr.items():
        print(f"  {name:10s}: tracking RMS {1e3 * t['rms_m']:.2f} mm, max {1e3 * t['max_m']:.2f} mm; "
              f"{t['sim_s'] / t['wall_s']:.1f} simulated s per wall s")

    from e2eplan.config import load_params
    from e2eplan.world.io import read_worlds

    with tempfile.TemporaryDirectory() as tmp:
        worlds = a.worlds
        if worlds is None:
            from e2eplan.world import stage as world_stage

            worlds = world_stage.main(load_params(preset=a.preset, overrides=a.overrides), Path(tmp) / "worlds.h5", quiet=True)
        names = [r.name for r in read_worlds(worlds) if r.split == a.split]
        jobs = [(a.preset, a.overrides, str(worlds), n, s) for n in names for s in range(a.seeds)]
        episode((a.preset, a.overrides + ["sim.time_limit=2"], str(worlds), names[0], 0))  # warm-up: numba caches
        t0 = time.perf_counter()
        if a.workers > 1:
            with ProcessPoolExecutor(a.workers, mp_context=get_context("spawn")) as pool:
                results = list(pool.map(episode, jobs))
        else:
            results = [episode(j) for j in jobs]
        wall = time.perf_counter() - t0
        rolls = [r["rollout"] for r in results]
        print(f"classical episodes: {len(rolls)} ({len(names)} {a.split} worlds x {a.seeds} seeds), "
              f"{wall:.1f} s wall with {a.workers} worker(s)")
        for r, res in zip(rolls, results):
            print(f"  {r.world} seed {r.seed}: {r.end_reason:9s} {r.flight_time:5.1f} s, {r.mean_speed:.2f} m/s, "
                  f"min clearance {r.min_clearance:.2f} m, {int(r.plan_ok.sum())}/{r.plan_ok.size} plans ok, "
                  f"{r.flight_time / res['wall_s']:.2f} sim s / wall s")
        reached = np.array([r.reached for r in rolls])
        collided = np.array([r.collided for r in rolls])
        print(f"  success {reached.mean():.1%}, collisions {collided.mean():.1%}, "
              f"flight time (reached) {np.mean([r.flight_time for r in rolls if r.reached]) if reached.any() else float('nan'):.1f} s, "
              f"mean speed {np.mean([r.mean_speed for r in rolls]):.2f} m/s")
        ok = np.concatenate([r.plan_ok for r in rolls])
        obj = np.concatenate([r.plan_objective for r in rolls])[ok]
        print(f"  replans {ok.size}, ok {ok.mean():.1%}; objective (energy + rho*sum T) {obj.mean():.2f} +- {obj.std():.2f}")
        sim_s = sum(r.flight_time for r in rolls)
        ep_wall = sum(res["wall_s"] for res in results)
        print(f"  whole episode: {sim_s / ep_wall:.2f} simulated s per wall s (per process)")
        parts = list(rolls[0].plan_parts_ms)
        print("  latency per replan (ms)     p50      p95     mean")
        for part in parts + ["total"]:
            v = np.concatenate([r.plan_latency_ms if part == "total" else r.plan_parts_ms[part] for r in rolls])
            print(f"    {part:22s} {np.percentile(v, 50):8.2f} {np.percentile(v, 95):8.2f} {v.mean():8.2f}")
        loop = {k: sum(r.wall_s.get(k, 0.0) for r in rolls) for k in rolls[0].wall_s}
        print("  wall time of the episodes by part: " + ", ".join(f"{k} {v / ep_wall:.0%}" for k, v in loop.items()))
        if a.png is not None:
            from e2eplan.sim.plot import save_rollout_png

            first = next((r for r in rolls if r.reached), rolls[0])
            rec = next(r for r in read_worlds(worlds) if r.name == first.world)
            save_rollout_png(first, rec.world, a.png, drone_radius=load_params(preset=a.preset).common.drone_radius)
            print(f"  wrote {a.png}")


if __name__ == "__main__":
    main()
