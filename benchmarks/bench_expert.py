"""Benchmark of record-experts: trajectories per second per core and the time share of each phase.

Runs the expert on the default preset's settings (50 m × 50 m worlds, horizon 8 m, 0.2 m grid)
in this process (one core), after a warm-up that loads the compiled kernels, and prints:
throughput, per-phase time share (grid, search, corridor, optimisation, verification), and the
outcome of the attempted steps by failure reason.

    python benchmarks/bench_expert.py [--preset default] [--worlds 4] [--episodes 4] [--set k=v ...]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections import Counter
from pathlib import Path

from e2eplan.config import load_params
from e2eplan.expert import stage
from e2eplan.expert.planner import PHASES
from e2eplan.world import stage as world_stage


def run(preset: str, worlds: int, episodes: int, overrides: list[str]) -> dict:
    params = load_params(preset=preset, overrides=[f"gen_worlds.count={worlds}",
                                                   f"record_experts.episodes_per_world={episodes}", *overrides])
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "worlds.h5"
        world_stage.main(params, path, quiet=True)
        warm = load_params(preset=preset, overrides=["gen_worlds.count=1", "record_experts.episodes_per_world=1",
                                                     "record_experts.max_steps=2", *overrides])
        stage.record(warm, path, quiet=True)  # load the numba caches
        t0 = time.perf_counter()
        results = stage.record(params, path, workers=1, quiet=True)
        wall = time.perf_counter() - t0
    summary = stage.summarize(results)
    timings: Counter = Counter()
    for r in results:
        timings.update(r.timings)
    return {"summary": summary, "wall_s": wall, "timings": dict(timings)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="default")
    ap.add_argument("--worlds", type=int, default=4)
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    a = ap.parse_args()
    out = run(a.preset, a.worlds, a.episodes, a.overrides)
    s, wall, tm = out["summary"], out["wall_s"], out["timings"]
    print(f"record-experts benchmark ({a.preset} settings, {a.worlds} worlds x {a.episodes} episodes, 1 core)")
    print(f"  trajectories recorded : {s['recorded']} of {s['attempted']} steps attempted "
          f"({100.0 * s['recorded'] / max(1, s['attempted']):.1f} %)")
    print(f"  episodes reached      : {s['episodes_reached']} of {s['episodes']}")
    print(f"  wall time             : {wall:.2f} s")
    print(f"  throughput            : {s['recorded'] / wall:.1f} trajectories/s per core "
          f"({s['attempted'] / wall:.1f} steps/s)")
    total = sum(tm.get(p, 0.0) for p in PHASES)
    print("  time share by phase   :")
    for p in PHASES:
        v = tm.get(p, 0.0)
        print(f"    {p:<13s} {100.0 * v / max(total, 1e-12):5.1f} %  ({1e3 * v / max(1, s['attempted']):6.2f} ms/step)")
    print(f"    (other: episode loop, rows, {max(0.0, wall - total):.2f} s)")
    print("  failures by reason    :", s["failures"] or "none")
    for reason, n in sorted(s["failures"].items()):
        print(f"    {reason:<18s} {n:5d}  ({100.0 * n / max(1, s['attempted']):.2f} % of steps)")


if __name__ == "__main__":
    main()
