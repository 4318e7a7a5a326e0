"""The classical planner's latency by part, old map code against the current one, on the same images.

1. **Record**: classical flights (the current code) on the worlds of one split (default val, as the
   bench's latency calibration flies them), seeds 0, 1, … round robin, until at least ``--calls``
   plan calls; every ``plan`` and ``observe`` call's inputs (depth image, state, goal) are kept.
2. **Replay** the same sequence into two fresh planners in lock step — ``old``: the
   :class:`~e2eplan.sim.planners.classical.ClassicalPlanner` with the ``VoxelMap`` of git revision
   ``--old-rev`` (loaded from ``git show``) and, with ``--old-search-rev``, the expert's compiled
   kernels (A*, shortening, boxes: ``e2eplan/expert/_kernels.py``) of that revision, ``new``: the
   current one — alternating which goes first
   at each call, so that load on the machine hits both alike. Per part (``latency_ms``: map, search,
   corridor, optimisation, verification, total — the figure the bench calibrates, depth in →
   trajectory out) p50 / p90 / mean, and the observe calls' map update (not in the latency, but CPU
   time per frame). Both run on one thread (NUMBA_NUM_THREADS, OMP/MKL/OpenBLAS = 1, torch 1 thread,
   as ``e2eplan.bench.calibrate`` times a planner), after two untimed warm-up calls.
   The maps are compared after every call (log-odds, inflation counts, blocked cells) and so are
   the plans (ok, reason, objective).
3. Optionally (``--episodes N``) N closed-loop episodes on the ``--fly-split`` worlds (default
   test) at ``common.limits.v_max`` with each implementation, each at its own replayed total p50 as
   ``sim.latency = fixed`` (what the bench flies after calibrating): success, contacts, flight time.

    python benchmarks/bench_classical.py [--worlds worlds.h5] [--preset default] [--calls 300]
        [--split val] [--old-rev 7a31dde] [--old-search-rev REV] [--episodes 8] [--fly-split test]
        [--set k=v ...]
"""

from __future__ import annotations

import os

for _v in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import importlib.util  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
MAP_PATH = "e2eplan/sim/planners/voxel_map.py"
KERNELS_PATH = "e2eplan/expert/_kernels.py"
OLD_REV = "7a31dde"
"""The last revision with the map kernel that called a compiled helper per voxel stepped."""
WARM_CALLS = 2


def old_module(rev: str, repo_path: str, tmp: Path):
    """The module at ``repo_path`` as it was at git revision ``rev`` (loaded from a file in ``tmp``)."""
    try:
        text = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{repo_path}"], check=True, capture_output=True,
                              text=True).stdout
    except (OSError, subprocess.CalledProcessError) as e:
        raise SystemExit(f"cannot read {repo_path} at revision {rev} (needs a git checkout): {e}") from None
    name = Path(repo_path).stem.lstrip("_") + "_old"
    path = tmp / f"{name}.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # numba's cache finds the module by name
    spec.loader.exec_module(mod)
    return mod


def classical_planner(params, map_module=None, kernels_module=None):
    """The classical planner of ``params``; with ``map_module``, its map class is that module's; with
    ``kernels_module``, its ``plan`` calls run on that module's expert kernels (A*, shortening, boxes)."""
    import e2eplan.expert
    from e2eplan.expert import _kernels  # noqa: F401 (the attribute swapped below)
    from e2eplan.sim import stage

    planner = stage.planner_from_params("classical", params)
    if kernels_module is not None:
        inner_plan = planner.plan

        def plan(depth, state, goal):
            current = e2eplan.expert._kernels
            e2eplan.expert._kernels = kernels_module
            try:
                return inner_plan(depth, state, goal)
            finally:
                e2eplan.expert._kernels = current

        planner.plan = plan
    if map_module is not None:
        inner_reset = planner.reset

        def reset(world_size):
            inner_reset(world_size)
            c, m = planner.config, planner.map
            planner.map = map_module.VoxelMap(world_size, c.resolution, planner.settings.drone_radius, c.margin,
                                              planner.camera, max_range=c.max_range, pixel_stride=c.pixel_stride,
                                              log_odds=(m.l_hit, m.l_miss, m.l_min, m.l_max))

        planner.reset = reset
    return planner


@dataclass
class Recorder:
    """A planner wrapper that keeps every call's inputs (the loop calls it like the planner)."""

    inner: object
    calls: list = field(default_factory=list)

    @property
    def name(self):
        return self.inner.name

    @property
    def parts(self):
        return self.inner.parts

    def reset(self, world_size):
        self.calls.append(("reset", np.array(world_size, dtype=np.float64)))
        self.inner.reset(world_size)

    def observe(self, depth, state):
        self.calls.append(("observe", np.array(depth), state))
        self.inner.observe(depth, state)

    def plan(self, depth, state, goal):
        self.calls.append(("plan", np.array(depth), state, np.array(goal, dtype=np.float64)))
        return self.inner.plan(depth, state, goal)

    def safe_until(self, trajectory, t_from):
        return self.inner.safe_until(trajectory, t_from)

    def trajectory_safe(self, trajectory, t_from):
        return self.inner.trajectory_safe(trajectory, t_from)


def record(params, worlds: str, names: list[str], n_calls: int, max_episodes: int = 64) -> tuple[list, list[str]]:
    from e2eplan.sim import stage
    from e2eplan.sim.loop import fly, fly_settings

    calls: list = []
    flown = []
    for e in range(max_episodes):
        w, seed = names[e % len(names)], e // len(names)
        rec = Recorder(classical_planner(params))
        r = fly(stage.find_world(worlds, w).world, rec, seed, fly_settings(params), world_name=w)
        calls += rec.calls
        flown.append(f"{w}#{seed} ({r.end_reason})")
        if sum(c[0] == "plan" for c in calls) >= n_calls:
            break
    return calls, flown


def maps_equal(a, b) -> bool:
    return (np.array_equal(a.logodds, b.logodds) and np.array_equal(a.count, b.count)
            and np.array_equal(a.blocked, b.blocked))


def replay(calls: list, planners: dict) -> dict:
    """Replay ``calls`` into every planner in lock step → per planner {part: (calls,) ms}, observe ms,
    and the agreement counts."""
    names = list(planners)
    lat = {n: {} for n in names}
    obs = {n: [] for n in names}
    same_plans = same_maps = n_plan = 0
    k = 0
    for call in calls:
        if call[0] == "reset":
            for p in planners.values():
                p.reset(call[1])
            continue
        order = names if k % 2 == 0 else names[::-1]
        k += 1
        if call[0] == "observe":
            for n in order:
                t = time.perf_counter()
                planners[n].observe(call[1], call[2])
                obs[n].append(1e3 * (time.perf_counter() - t))
        else:
            outs = {}
            for n in order:
                outs[n] = planners[n].plan(call[1], call[2], call[3])
            n_plan += 1
            if n_plan > WARM_CALLS:
                for n, o in outs.items():
                    for part, ms in o.latency_ms.items():
                        lat[n].setdefault(part, []).append(ms)
            o0, o1 = (outs[n] for n in names)
            same_plans += (o0.ok == o1.ok and o0.reason == o1.reason
                           and (o0.objective == o1.objective or (np.isnan(o0.objective) and np.isnan(o1.objective))))
        m0, m1 = (planners[n].map for n in names)
        same_maps += maps_equal(m0, m1)
    return {"latency": {n: {p: np.array(v) for p, v in d.items()} for n, d in lat.items()},
            "observe": {n: np.array(v) for n, v in obs.items()}, "plans": n_plan, "same_plans": same_plans,
            "calls": k, "same_maps": same_maps}


def fly_episodes(params, worlds: str, names: list[str], n: int, impls: dict, latency_ms: dict) -> dict:
    from e2eplan.sim import stage
    from e2eplan.sim.loop import fly, fly_settings

    out = {}
    for label, modules in impls.items():
        rolls = []
        for e in range(n):
            w, seed = names[e % len(names)], e // len(names)
            r = fly(stage.find_world(worlds, w).world, classical_planner(params, *modules), seed, fly_settings(params),
                    world_name=w, latency="fixed", latency_ms=float(latency_ms[label]))
            rolls.append(r)
            print(f"  {label}: {w} seed {seed}: {r.end_reason:9s} {r.flight_time:5.1f} s, {r.mean_speed:.2f} m/s, "
                  f"min clearance {r.min_clearance:.2f} m, {int(r.plan_ok.sum())}/{r.plan_ok.size} plans ok",
                  flush=True)
        out[label] = rolls
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=Path, default=None, help="worlds.h5 (default: generate the preset's)")
    ap.add_argument("--preset", default="default")
    ap.add_argument("--split", default="val", help="worlds the recorded flights fly (calibration: val)")
    ap.add_argument("--calls", type=int, default=300, help="least number of plan calls replayed")
    ap.add_argument("--old-rev", default=OLD_REV, help="git revision of the old voxel_map.py")
    ap.add_argument("--old-search-rev", default=None,
                    help="git revision of the old planner's expert kernels (A*, shortening, boxes); default: the current")
    ap.add_argument("--episodes", type=int, default=0, help="closed-loop episodes per implementation (0: none)")
    ap.add_argument("--fly-split", default="test")
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    help="params override (default here: sim.latency=fixed, sim.latency_ms=10 for the recording)")
    a = ap.parse_args()

    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    from e2eplan.config import load_params
    from e2eplan.world.io import read_worlds

    params = load_params(preset=a.preset, overrides=["sim.latency=fixed", "sim.latency_ms=10"] + a.overrides)
    search = f", search kernels {a.old_search_rev}" if a.old_search_rev else ""
    print(f"classical planner, old (map {a.old_rev}{search}) vs current code ({a.preset} settings, one thread, "
          f"load {os.getloadavg()[0]:.2f})")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        old = old_module(a.old_rev, MAP_PATH, tmp)
        old_kernels = old_module(a.old_search_rev, KERNELS_PATH, tmp) if a.old_search_rev else None
        worlds = a.worlds
        if worlds is None:
            from e2eplan.world import stage as world_stage

            worlds = world_stage.main(params, tmp / "worlds.h5", quiet=True)
        worlds = os.fspath(worlds)
        records = read_worlds(worlds)
        names = [r.name for r in records if r.split == a.split]
        if not names:
            raise SystemExit(f"{worlds}: no {a.split} worlds")
        t0 = time.perf_counter()
        calls, flown = record(params, worlds, names, a.calls)
        print(f"recorded {sum(c[0] == 'plan' for c in calls)} plan and {sum(c[0] == 'observe' for c in calls)} "
              f"observe calls on {', '.join(flown)} ({time.perf_counter() - t0:.0f} s)")
        # warm-up (numba compilation / cache load of both) on a throwaway pair
        warm = {"old": classical_planner(params, old, old_kernels), "new": classical_planner(params)}
        replay(calls[:next(i for i, c in enumerate(calls) if c[0] == "plan") + 2], warm)
        res = replay(calls, {"old": classical_planner(params, old, old_kernels), "new": classical_planner(params)})
        lat = res["latency"]
        n = lat["new"]["total"].size
        print(f"replayed {res['plans']} plan calls ({n} timed) and {len(res['observe']['new'])} observe calls; "
              f"maps identical after {res['same_maps']} / {res['calls']} calls, "
              f"plans identical (ok, reason, objective) {res['same_plans']} / {res['plans']}")
        print("  latency per plan call (ms)     old p50    p90   mean |  new p50    p90   mean | p50 ratio")
        rows = [(part, lat["old"][part], lat["new"][part]) for part in lat["new"]]
        rows.append(("observe (map only)", res["observe"]["old"], res["observe"]["new"]))
        for label, o, w in rows:
            po, pw = np.percentile(o, 50), np.percentile(w, 50)
            print(f"    {label:26s} {po:7.2f} {np.percentile(o, 90):6.2f} {o.mean():6.2f} | "
                  f"{pw:7.2f} {np.percentile(w, 90):6.2f} {w.mean():6.2f} | {po / max(pw, 1e-9):5.1f}x")
        if a.episodes > 0:
            fly_names = [r.name for r in records if r.split == a.fly_split]
            p50 = {k: float(np.percentile(lat[k]["total"], 50)) for k in ("old", "new")}
            print(f"closed loop: {a.episodes} episodes per implementation on the {a.fly_split} worlds at "
                  f"{params.common.limits.v_max:g} m/s, sim.latency=fixed at each one's p50 "
                  f"(old {p50['old']:.2f} ms, new {p50['new']:.2f} ms)")
            eps = fly_episodes(params, worlds, fly_names, a.episodes, {"old": (old, old_kernels), "new": (None, None)}, p50)
            for label, rolls in eps.items():
                reached = sum(r.reached for r in rolls)
                ft = [r.flight_time for r in rolls if r.reached]
                print(f"  {label}: reached {reached} / {len(rolls)}, contacts {sum(r.collided for r in rolls)}, "
                      f"flight time (reached) {np.mean(ft) if ft else float('nan'):.1f} s, "
                      f"min clearance {min(r.min_clearance for r in rolls):.2f} m")


if __name__ == "__main__":
    sys.exit(main())
