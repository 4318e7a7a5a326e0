"""Joint training throughput (samples/s) by part, an older revision against the current code.

    python benchmarks/bench_joint.py [--data /work/run_default] [--params FILE] [--baseline REV]
        [--rounds 6] [--steps 8] [--warmup 2] [--batch B] [--fused-adam]

What runs: the real joint step, :meth:`e2eplan.train.loop.Trainer.train_epoch` with the
:class:`~e2eplan.train.loop.Objective` of ``--mode joint`` and the layer built as the train stage
builds it (``train.layer_polish_steps``, ``train.layer_retry_iterations``, the ``common``
limits and ρ), started from the imitation model (``model-imitation-0.h5``, else
``model-imitation.h5``) on the train split of ``dataset.h5``. Each round is one call of
``train_epoch`` with ``samples_per_epoch = steps × batch`` (epoch index = round, so the batches
are the training's own). Data: ``--data`` holds dataset.h5, primitives.h5, worlds.h5 and the
imitation model (the default pipeline's outputs); where one is missing, the tiny preset's
pipeline is run into a scratch folder under /tmp (``--scratch``) and used instead.

Old against new: with ``--baseline REV`` the package ``e2eplan`` of git revision REV is
extracted (``git archive``) under the scratch folder and a second worker process imports it;
the two workers load the same data and model, warm up (numba compilation, ``--warmup`` steps),
then run their rounds alternately (old, new, new, old, ...), so the load of this shared machine
hits both alike. Both train from the same state with the same seed and batches: their per-step
losses are compared (they differ only by round-off when the results are unchanged).

``--fused-adam`` adds a third worker, the current code with ``AdamW(fused=True)`` in place of the
loop's AdamW (a change to e2eplan/train/loop.py this script only measures; its parameters then
differ from the loop's by float32 round-off).

Per step (p50 over the timed steps): ``step`` the whole step (batch, forward, backward, clip,
Adam); ``network`` the PlannerNet forward; ``layer`` the CubeTrajectoryLayer forward, split into
``solve`` (the L-BFGS solve), ``polish`` (Newton polish, both rounds), ``retry`` (the second
round's L-BFGS), ``implicit_fwd`` (building the implicit output: ∇ₓJ with its graph) and
``layer_rest`` (cost, dense check, packing); ``implicit_bwd`` the backward through the implicit
output (from the gradient reaching x_out to the cube centres' and half sides' gradients);
``rest`` = step − network − layer − implicit_bwd (the network's backward, the losses, Adam).
Samples/s = timed samples / timed wall time. ``uptime`` is printed before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PARTS = ("step", "network", "layer", "solve", "polish", "retry", "implicit_fwd", "layer_rest",
         "implicit_bwd", "rest")
FILES = ("dataset.h5", "primitives.h5", "worlds.h5")
MODELS = ("model-imitation-0.h5", "model-imitation.h5")


# --------------------------------------------------------------------------- data


def _model_in(folder: Path) -> Path | None:
    return next((folder / m for m in MODELS if (folder / m).exists()), None)


def tiny_data(scratch: Path) -> tuple[Path, Path]:
    """The tiny preset's pipeline up to the imitation model in ``scratch/tiny`` (kept between
    runs) → (folder, None: the workers then load the tiny preset)."""
    d = scratch / "tiny"
    d.mkdir(parents=True, exist_ok=True)
    steps = [
        ("worlds.h5", ["gen-worlds", "--out", "worlds.h5"]),
        ("experts.h5", ["record-experts", "--worlds", "worlds.h5", "--out", "experts.h5", "--workers", "2"]),
        ("primitives.h5", ["build-primitives", "--experts", "experts.h5", "--out", "primitives.h5"]),
        ("dataset.h5", ["render-dataset", "--worlds", "worlds.h5", "--experts", "experts.h5",
                        "--primitives", "primitives.h5", "--out", "dataset.h5", "--workers", "2"]),
        ("model-imitation.h5", ["train", "--dataset", "dataset.h5", "--primitives", "primitives.h5",
                                "--worlds", "worlds.h5", "--mode", "imitation", "--out",
                                "model-imitation.h5", "--quiet"]),
    ]
    for out, cmd in steps:
        if not (d / out).exists():
            print(f"tiny data: e2eplan {cmd[0]}", flush=True)
            subprocess.run(["e2eplan", *cmd, "--preset", "tiny"], cwd=d, check=True)
    return d, None


# --------------------------------------------------------------------------- worker


class Timers:
    """Per-step part times (s), filled by the hooks of :func:`instrument`."""

    def __init__(self) -> None:
        self.reset()
        self.in_polish = 0

    def reset(self) -> None:
        self.t = {p: 0.0 for p in PARTS}
        self.bwd_start = None
        self.bwd_end = None

    def add(self, part: str, dt: float) -> None:
        self.t[part] += dt


def instrument(net, layer, timers: Timers) -> None:
    """Time the parts by hooks and wrappers that leave every value as it is."""
    import torch

    import e2eplan.opt.layer as layer_mod
    import e2eplan.opt.planner as planner_mod

    clock = time.perf_counter
    starts = {}

    def pre(name):
        def hook(module, args, kwargs=None):
            starts[name] = clock()
        return hook

    def post(name):
        def hook(module, args, out):
            timers.add(name, clock() - starts[name])
        return hook

    net.register_forward_pre_hook(pre("network"))
    net.register_forward_hook(post("network"))
    layer.register_forward_pre_hook(pre("layer"))
    layer.register_forward_hook(post("layer"))

    def timed(fn, part):
        def wrapper(*a, **k):
            t0 = clock()
            try:
                return fn(*a, **k)
            finally:
                timers.add(part, clock() - t0)
        return wrapper

    cls = type(layer)
    solve, polish = cls._solve, cls._polish_numba
    cls._solve = timed(solve, "solve")

    def polish_wrapper(self, *a, **k):
        timers.in_polish += 1
        t0 = clock()
        try:
            return polish(self, *a, **k)
        finally:
            timers.in_polish -= 1
            timers.add("polish", clock() - t0)
    cls._polish_numba = polish_wrapper

    plan = planner_mod.plan_in_cubes_batch

    def plan_wrapper(*a, **k):
        t0 = clock()
        try:
            return plan(*a, **k)
        finally:
            if timers.in_polish:
                timers.add("retry", clock() - t0)
    planner_mod.plan_in_cubes_batch = plan_wrapper

    def implicit_wrapper(fn, params_at):
        """Time the implicit output's construction; hooks stamp its backward's start (the
        gradient reaching x_out) and end (the parameters' gradients)."""
        def wrapper(*a, **k):
            t0 = clock()
            out = fn(*a, **k)
            timers.add("implicit_fwd", clock() - t0)
            if out.requires_grad:
                def start(g):
                    timers.bwd_start = clock()
                out.register_hook(start)
                for p in a[params_at]:
                    if p.requires_grad:
                        def end(g):
                            timers.bwd_end = clock()
                        p.register_hook(end)
            return out
        return wrapper

    # implicit_output(f, x_star, params, H, ...): the torch path (all revisions);
    # numba_implicit_output(x_value, params, sol, mask): the compiled CPU path (newer ones)
    layer_mod.implicit_output = implicit_wrapper(layer_mod.implicit_output, 2)
    if hasattr(layer_mod, "numba_implicit_output"):
        layer_mod.numba_implicit_output = implicit_wrapper(layer_mod.numba_implicit_output, 1)


def worker(args) -> None:
    """Load data and model, warm up, then run rounds on the commands read from stdin."""
    import dataclasses

    import numpy as np
    import torch

    torch.set_num_threads(args.threads)
    from e2eplan.config import load_params
    from e2eplan.opt.layer import CubeTrajectoryLayer
    from e2eplan.primitives.io import read_primitives
    from e2eplan.train import data as tdata
    from e2eplan.train.checkpoint import load_network
    from e2eplan.train.config import Mode
    from e2eplan.train.loop import Objective, Trainer, distributed_context

    data = Path(args.data)
    params = load_params(params_file=args.params) if args.params else load_params(preset="tiny")
    cfg, common = params.train, params.common
    lib = read_primitives(data / "primitives.h5")
    ds, worlds = tdata.read_inputs([data / "dataset.h5"], data / "worlds.h5")
    torch.manual_seed(cfg.seed)
    net, _ = load_network(_model_in(data))
    mask = tdata.primitive_mask(lib, common.camera, cfg.unseen_policy, cfg.fov_margin_deg, cfg.min_primitive_count)
    net.primitive_mask.copy_(torch.as_tensor(mask))
    net.train()
    nc = net.arch.network
    radius = tdata.region_radius(lib.primitives, nc.max_offset, nc.h_max, common.drone_radius)
    train = tdata.load_split(ds, "train", worlds, radius, mask if cfg.unseen_policy == "drop" else None)
    layer = CubeTrajectoryLayer(pieces=common.pieces, lam=common.lam, limits=common.limits, rho=common.rho,
                                polish_steps=cfg.layer_polish_steps, retry_iterations=cfg.layer_retry_iterations)
    objective = Objective(Mode.JOINT, cfg, common.drone_radius, common.rho, layer, half_bounds=(nc.h_min, nc.h_max))
    trainer = Trainer(net, Mode.JOINT, cfg, objective, distributed_context("cpu"))
    batch = args.batch or trainer.schedule.batch
    timers = Timers()
    instrument(net, layer, timers)
    steps: list[dict] = []
    last = [0.0]

    def on_step(i, n, loss, rate):
        now = time.perf_counter()
        t = dict(timers.t)
        t["step"] = now - last[0]
        if timers.bwd_start is not None and timers.bwd_end is not None:
            t["implicit_bwd"] = max(timers.bwd_end - timers.bwd_start, 0.0)
        t["layer_rest"] = t["layer"] - t["solve"] - t["polish"] - t["implicit_fwd"]
        t["polish"] -= t["retry"]
        t["rest"] = t["step"] - t["network"] - t["layer"] - t["implicit_bwd"]
        steps.append({"loss": loss, "t": t})
        timers.reset()
        last[0] = time.perf_counter()

    def run(epoch: int, n_steps: int) -> dict:
        trainer.schedule = dataclasses.replace(trainer.schedule, batch=batch, samples_per_epoch=n_steps * batch)
        steps.clear()
        timers.reset()
        last[0] = time.perf_counter()
        t0 = time.perf_counter()
        metrics, _ = trainer.train_epoch(train, epoch, on_step)
        return {"wall": time.perf_counter() - t0, "samples": n_steps * batch, "steps": list(steps),
                "converged": metrics.get("converged")}

    # warm-up: compilation and first calls, on epoch index 10_000 (batches no round uses)
    state = {k: v.clone() for k, v in net.state_dict().items()}
    run(10_000, args.warmup)
    net.load_state_dict(state)
    trainer = Trainer(net, Mode.JOINT, cfg, objective, distributed_context("cpu"))  # fresh Adam and schedule
    if args.fused_adam:  # the loop's AdamW and schedule, with torch's fused CPU kernel
        sch = trainer.schedule
        trainer.opt = torch.optim.AdamW(net.parameters(), lr=sch.lr, weight_decay=cfg.weight_decay, fused=True)
        trainer.sched = torch.optim.lr_scheduler.CosineAnnealingLR(trainer.opt, T_max=sch.epochs, eta_min=sch.lr / 20)
    print(json.dumps({"ready": True, "train_samples": len(train), "batch": batch}), flush=True)
    for line in sys.stdin:
        cmd = json.loads(line)
        if cmd.get("stop"):
            break
        print(json.dumps(run(int(cmd["epoch"]), int(cmd["steps"]))), flush=True)


# --------------------------------------------------------------------------- driver


def extract(rev: str, scratch: Path) -> Path:
    """The package e2eplan of git revision ``rev`` under ``scratch/rev-<sha>`` (kept: its numba
    cache stays warm between runs)."""
    sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short=12", rev], check=True,
                         capture_output=True, text=True).stdout.strip()
    dest = scratch / f"rev-{sha}"
    if not (dest / "e2eplan").is_dir():
        dest.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", sha, "e2eplan"], check=True,
                                 capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return dest


class Worker:
    def __init__(self, name: str, pythonpath: Path, args, data: Path, params: str | None,
                 fused_adam: bool = False) -> None:
        self.name = name
        cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--data", str(data),
               "--threads", str(args.threads), "--warmup", str(args.warmup), "--batch", str(args.batch)]
        if fused_adam:
            cmd.append("--fused-adam")
        if params:
            cmd += ["--params", params]
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(pythonpath), os.environ.get("PYTHONPATH", "")])}
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env, cwd=str(pythonpath))
        self.info = self._read()
        self.rounds: list[dict] = []

    def _read(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"worker {self.name} ended (exit {self.proc.wait()})")
        return json.loads(line)

    def round(self, epoch: int, steps: int) -> dict:
        self.proc.stdin.write(json.dumps({"epoch": epoch, "steps": steps}) + "\n")
        self.proc.stdin.flush()
        r = self._read()
        self.rounds.append(r)
        return r

    def close(self) -> None:
        try:
            self.proc.stdin.write(json.dumps({"stop": True}) + "\n")
            self.proc.stdin.close()
        except BrokenPipeError:
            pass
        self.proc.wait()


def summary(w: Worker) -> dict:
    import numpy as np

    steps = [s for r in w.rounds for s in r["steps"]]
    wall = sum(r["wall"] for r in w.rounds)
    samples = sum(r["samples"] for r in w.rounds)
    p50 = {p: 1e3 * float(np.median([s["t"][p] for s in steps])) for p in PARTS}
    mean = {p: 1e3 * float(np.mean([s["t"][p] for s in steps])) for p in PARTS}
    per_round = [r["samples"] / r["wall"] for r in w.rounds]
    conv = [r["converged"] for r in w.rounds if r["converged"] is not None]
    return {"samples_per_s": samples / wall, "per_round": per_round, "p50_ms": p50, "mean_ms": mean,
            "losses": [s["loss"] for s in steps], "converged": float(np.mean(conv)) if conv else None}


def uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "(uptime unavailable)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default="/work/run_default", help="folder with dataset.h5, primitives.h5, worlds.h5 and the imitation model")
    ap.add_argument("--params", default=None, help="params file (default: <data>/params.yaml; the tiny preset for tiny data)")
    ap.add_argument("--baseline", default=None, help="git revision to compare against (its e2eplan package, extracted)")
    ap.add_argument("--rounds", type=int, default=6, help="timed rounds per variant (alternating)")
    ap.add_argument("--steps", type=int, default=8, help="steps per round")
    ap.add_argument("--warmup", type=int, default=2, help="untimed steps after loading (compilation)")
    ap.add_argument("--batch", type=int, default=0, help="batch size (0: train.joint.batch)")
    ap.add_argument("--threads", type=int, default=2, help="torch threads (numba uses NUMBA_NUM_THREADS, default all cores)")
    ap.add_argument("--scratch", default="/tmp/bench_joint", help="scratch folder (tiny data, extracted revisions)")
    ap.add_argument("--json", default=None, help="also write the results here")
    ap.add_argument("--fused-adam", action="store_true",
                    help="add a worker 'new+fused-adam': the current code with AdamW(fused=True) "
                         "instead of the loop's AdamW (what that change to the loop would give)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(args)
        return
    scratch = Path(args.scratch)
    data = Path(args.data)
    params = args.params
    missing = [f for f in FILES if not (data / f).exists()] + ([] if _model_in(data) else ["model-imitation*.h5"])
    if missing:
        print(f"{data}: missing {', '.join(missing)}: using the tiny preset's data under {scratch}", flush=True)
        data, params = tiny_data(scratch)
    elif params is None and (data / "params.yaml").exists():
        params = str(data / "params.yaml")
    print(f"data {data}, params {params or 'preset tiny'}, model {_model_in(data).name}")
    print(f"load before: {uptime()}", flush=True)
    variants = [("new", ROOT)]
    if args.baseline:
        variants.insert(0, (f"old ({args.baseline})", extract(args.baseline, scratch)))
    workers = [Worker(name, path, args, data, params) for name, path in variants]
    if args.fused_adam:
        workers.append(Worker("new+fused-adam", ROOT, args, data, params, fused_adam=True))
    try:
        for w in workers:
            print(f"{w.name}: ready, {w.info['train_samples']} train samples, batch {w.info['batch']}", flush=True)
        for r in range(args.rounds):
            order = workers if r % 2 == 0 else workers[::-1]
            for w in order:
                res = w.round(r, args.steps)
                print(f"round {r} {w.name:>14s}: {res['samples'] / res['wall']:6.1f} samples/s", flush=True)
    finally:
        for w in workers:
            w.close()
    print(f"load after: {uptime()}")
    results = {w.name: summary(w) for w in workers}
    head = "".join(f"{p:>13s}" for p in PARTS)
    print(f"\nper step, ms (p50 over {args.rounds * args.steps} steps; mean in brackets)")
    print(f"{'':16s}{head}")
    for name, s in results.items():
        print(f"{name:16s}" + "".join(f"{s['p50_ms'][p]:13.1f}" for p in PARTS))
        print(f"{'':16s}" + "".join(f"{'(' + format(s['mean_ms'][p], '.1f') + ')':>13s}" for p in PARTS))
    for name, s in results.items():
        rounds = " ".join(f"{v:.0f}" for v in s["per_round"])
        print(f"{name}: {s['samples_per_s']:.1f} samples/s (rounds: {rounds}); converged share {s['converged']}")
    import numpy as np

    ref = workers[0]
    for w in workers[1:]:
        a, b = (np.asarray(results[v.name]["losses"]) for v in (ref, w))
        rel = np.abs(a - b) / np.maximum(np.abs(a), 1e-12)
        p50 = results[ref.name]["p50_ms"]["step"] / results[w.name]["p50_ms"]["step"]
        print(f"{w.name} against {ref.name}: {results[w.name]['samples_per_s'] / results[ref.name]['samples_per_s']:.2f}x "
              f"samples/s, {p50:.2f}x by the p50 step; per-step losses: max relative difference {rel.max():.2e} over "
              f"{len(a)} steps (first steps {a[:3].round(6).tolist()} and {b[:3].round(6).tolist()})")
    if args.json:
        Path(args.json).write_text(json.dumps({"load_after": uptime(), **results}, indent=1))


if __name__ == "__main__":
    main()
