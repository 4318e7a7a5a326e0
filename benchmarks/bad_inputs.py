"""Catalogue of bad inputs against the command line (issue 22): model files, settings that contradict
the model, bad option values and paths, two writers on one output, and the small things.

    python benchmarks/bad_inputs.py [--work DIR] [--only SUBSTR] [--json OUT]

Builds tiny artifacts once (tiny preset, k = 3, 2 expert episodes per world; two seeded untrained
models as ``e2eplan train`` writes them, one classical flight and a rollouts.h5 of it) in
``--work`` (default /tmp/e2eplan-bad-inputs), then runs every case in a fresh folder holding
copies of them and counts, per case:

- **accepted**: a bad input the command took (exit 0);
- **overwritten**: an input file changed or removed by the run;
- **traceback**: a Python traceback, or a raw exception name in the message (``ValueError:``,
  ``JSONDecodeError``, ``OSError``, the CLI's ``(run with --debug ...)`` fallback);
- **unnamed**: the message does not name the file or the key it is about;
- **exit**: the wrong exit status (2 for a bad value or path, 1 for a bad file);
- **lines**: more than one line on stderr (a banner before the error);
- **leftover**: a refused run left something behind (an empty ``<out>_live/``, a lock, a folder);
- **refused**: a good input refused (``fly --quiet``, ``--set x=1e9``, ``fly --world 0``).

Runs in a few minutes on 2 cores (each case is one CLI process; the accepted ones fly 1 s).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "DVC_NO_ANALYTICS": "1", "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT), "CUDA_VISIBLE_DEVICES": ""}
CLI = [sys.executable, "-m", "e2eplan.cli"]
BASE = ["--preset", "tiny", "--set", "record_experts.episodes_per_world=2", "--set", "build_primitives.k=3"]
FLY = ["fly", *BASE, "--worlds", "worlds.h5", "--world", "world_0002", "--set", "sim.time_limit=1", "--out", "out.h5"]
BENCH_SET = ["bench.episodes_per_world=1", "bench.sweep_episodes_per_world=0", "bench.time_limit=1", "bench.max_test_samples=4"]
BENCH = ["bench", *BASE, *sum((["--set", s] for s in BENCH_SET), []), "--worlds", "worlds.h5", "--dataset", "dataset.h5",
         "--primitives", "primitives.h5", "--model", "model.h5", "--baseline", "model-imitation.h5", "--out", "bench"]
TRAIN = ["train", *BASE, "--set", "train.imitation.epochs=1", "--dataset", "dataset.h5", "--primitives", "primitives.h5",
         "--worlds", "worlds.h5", "-q"]
FILES = ("worlds.h5", "experts.h5", "primitives.h5", "dataset.h5", "model.h5", "model-imitation.h5", "flight.h5", "rollouts.h5")
RAW = re.compile(r"Traceback|\(run with --debug|\b(ValueError|TypeError|KeyError|OSError|JSONDecodeError|AttributeError|"
                 r"FileNotFoundError|RuntimeError|OverflowError|IndexError|NotADirectoryError)\b|invalid literal")
WEIGHT = "weights/encoder.depth.fc.weight"
"""The model's largest weight (the one tampered with)."""


# ----------------------------------------------------------------------------- the tiny artifacts


def build_base(d: Path) -> None:
    """worlds, experts, primitives, dataset, model-imitation.h5 / model.h5 (seeded, untrained),
    flight.h5 (classical, 1 s) and rollouts.h5 (that flight as the bench stores episodes) in ``d``, unless already there."""
    if all((d / n).exists() for n in FILES):
        return
    d.mkdir(parents=True, exist_ok=True)
    import torch

    from e2eplan.config import load_params, stage_config
    from e2eplan.expert import stage as experts
    from e2eplan.model.network import PlannerNet
    from e2eplan.primitives import stage as primitives
    from e2eplan.primitives.io import read_primitives
    from e2eplan.render import stage as render
    from e2eplan.train.checkpoint import write_model
    from e2eplan.train.stage import build_architecture
    from e2eplan.world import stage as worlds

    p = load_params(preset="tiny", overrides=["record_experts.episodes_per_world=2", "build_primitives.k=3"])
    worlds.main(p, d / "worlds.h5", quiet=True)
    experts.main(p, d / "worlds.h5", d / "experts.h5", quiet=True)
    primitives.main(p, d / "experts.h5", d / "primitives.h5", quiet=True)
    render.main(p, d / "worlds.h5", d / "experts.h5", d / "primitives.h5", d / "dataset.h5", quiet=True)
    lib = read_primitives(d / "primitives.h5")
    for mode, seed, name in (("imitation", 0, "model-imitation.h5"), ("joint", 1, "model.h5")):
        torch.manual_seed(seed)
        net = PlannerNet(build_architecture(p, lib.k, lib.n_points), lib.primitives)
        write_model(d / name, net, mode=mode, history=[], best_epoch=0, final={},
                    config={**stage_config(p, "common", "train"), "mode": mode}, inputs={"primitives": d / "primitives.h5"})
    fly = [a.replace("out.h5", str(d / "flight.h5")).replace("worlds.h5", str(d / "worlds.h5")) for a in FLY]
    subprocess.run([*CLI, *fly], env=ENV, check=True, capture_output=True)
    from e2eplan.bench.io import Episode, write_rollouts
    from e2eplan.sim.io import read_rollout

    episode = Episode(rollout=read_rollout(d / "flight.h5"), speed_limit=float(p.common.limits.v_max), sweep=False)
    write_rollouts(d / "rollouts.h5", [episode], body_radius=p.sim.quadrotor.body_radius, config={}, inputs={"worlds": d / "worlds.h5"})


# ----------------------------------------------------------------------------- tampering


def rehash(f: h5py.File) -> None:
    """What a buggy writer would do: store hashes that match the (bad) content."""
    from e2eplan.artifacts import _hashes

    content, objects = _hashes(f)
    f.attrs["content_sha256"] = content
    f.attrs["object_sha256"] = json.dumps(objects, sort_keys=True)


def edit(name: str, fn: Callable[[h5py.File], None], *, again: bool = False) -> Callable[[Path], None]:
    """A preparation that opens ``name`` for writing, applies ``fn`` and (``again``) rehashes."""
    def prepare(d: Path) -> None:
        with h5py.File(d / name, "r+") as f:
            fn(f)
            if again:
                rehash(f)
    return prepare


def set_values(ds: str, value, index=(0, 0)):
    def fn(f):
        f[ds][index] = value
    return fn


def scale(ds: str, factor: float):
    def fn(f):
        f[ds][...] = f[ds][()] * factor
    return fn


def retype(ds: str, dtype):
    def fn(f):
        data = f[ds][()].astype(dtype)
        del f[ds]
        f.create_dataset(ds, data=data)
    return fn


def as_group(ds: str):
    def fn(f):
        del f[ds]
        f.create_group(ds)
    return fn


def set_attr(attr: str, value):
    def fn(f):
        f.attrs[attr] = value
    return fn


def edit_config(key: str, value):
    def fn(f):
        cfg = json.loads(f.attrs["config"])
        cfg["common"][key] = value
        f.attrs["config"] = json.dumps(cfg, sort_keys=True)
    return fn


def flip_bytes(name: str, ds: str, *, gzip: bool = False) -> Callable[[Path], None]:
    """Overwrite bytes inside a dataset's storage on disk (a compressed chunk: unreadable)."""
    def prepare(d: Path) -> None:
        path = d / name
        if gzip:
            with h5py.File(path, "r+") as f:
                data = f[ds][()]
                del f[ds]
                f.create_dataset(ds, data=data, compression="gzip", chunks=data.shape)
        with h5py.File(path, "r") as f:
            h = f[ds]
            offset = h.id.get_offset() if h.chunks is None else h.id.get_chunk_info(0).byte_offset
            size = h.id.get_storage_size() if h.chunks is None else h.id.get_chunk_info(0).size
        with open(path, "r+b") as fh:
            fh.seek(offset + size // 3)
            fh.write(b"\xa5" * max(8, size // 3))
    return prepare


def write_file(name: str, text: str = "x") -> Callable[[Path], None]:
    def prepare(d: Path) -> None:
        (d / name).write_text(text)
    return prepare


# ----------------------------------------------------------------------------- the cases


@dataclass
class Case:
    name: str
    argv: list[str]
    code: int | None = 1
    """Expected exit status (0: a good input that must be taken)."""
    needles: tuple[str, ...] = ()
    """What the message must name (the file, the dataset, the key); ``a|b``: either."""
    prepare: Callable[[Path], None] | None = None
    python: bool = False
    """``argv`` is a Python snippet run with the package (API readers), not CLI arguments."""
    check: Callable[[Path, subprocess.CompletedProcess], list[str]] | None = None
    """Extra flags after the run (e.g. a leftover folder)."""
    flags: list[str] = field(default_factory=list)


MODEL_TAMPER = [
    ("NaN weight", edit("model.h5", set_values(WEIGHT, np.nan)), "weights/encoder.depth.fc.weight"),
    ("inf weight", edit("model.h5", set_values(WEIGHT, np.inf)), "weights/encoder.depth.fc.weight"),
    ("NaN weight, rehashed", edit("model.h5", set_values(WEIGHT, np.nan), again=True), "weights/encoder.depth.fc.weight"),
    ("weights x1.01", edit("model.h5", scale(WEIGHT, 1.01)), "weights/encoder.depth.fc.weight"),
    ("1e30 weights", edit("model.h5", set_values(WEIGHT, 1e30, index=...)), "weights/encoder.depth.fc.weight"),
    ("1e30 weights, rehashed", edit("model.h5", set_values(WEIGHT, 1e30, index=...), again=True), "weights/encoder.depth.fc.weight"),
    ("flipped bytes", flip_bytes("model.h5", WEIGHT), "weights/encoder.depth.fc.weight"),
    ("mode relabelled", lambda d: (shutil.copy(d / "model-imitation.h5", d / "model.h5"), edit("model.h5", set_attr("mode", "joint"))(d)),
     "mode|root attributes"),
    ("mode unknown, rehashed", edit("model.h5", set_attr("mode", "banana"), again=True), "mode"),
    ("float64 weight", edit("model.h5", retype(WEIGHT, np.float64)), "weights/encoder.depth.fc.weight"),
    ("float64 weight, rehashed", edit("model.h5", retype(WEIGHT, np.float64), again=True), "weights/encoder.depth.fc.weight"),
    ("config edited", edit("model.h5", edit_config("rho", 99.0)), "config"),
    ("best_epoch not an int", edit("model.h5", set_attr("best_epoch", "abc"), again=True), "best_epoch"),
    ("history not JSON", edit("model.h5", set_attr("history", "[{"), again=True), "history"),
    ("config not JSON", edit("model.h5", lambda f: (set_attr("config", "{")(f), set_attr("config_sha256", hashlib.sha256(b"{").hexdigest())(f))), "config"),
    ("gzip chunk corrupt", flip_bytes("model.h5", WEIGHT, gzip=True), "weights/encoder.depth.fc.weight"),
    ("weight is a group", edit("model.h5", as_group(WEIGHT), again=True), "weights/encoder.depth.fc.weight"),
]
"""(what, preparation of model.h5, what the message must name besides the file)."""

FROM_FILES = ("import sys\nfrom e2eplan.errors import E2eplanError\nfrom e2eplan.model.planner import LearnedPlanner\n"
              "try:\n    LearnedPlanner.from_files('model.h5', 'primitives.h5')\n"
              "except E2eplanError as e:\n    print('e2eplan: error:', ' '.join(str(e).split()), file=sys.stderr); sys.exit(1)\n")
FLY_JOINT = [*FLY, "--planner", "learned", "--model", "model.h5"]
INIT = [*TRAIN, "--mode", "joint", "--init", "model.h5", "--out", "m2.h5", "--set", "train.joint.epochs=1"]


def model_cases() -> list[Case]:
    out = []
    for what, prep, needle in MODEL_TAMPER:
        out.append(Case(f"fly: {what}", FLY_JOINT, 1, ("model.h5", needle), prep))
        out.append(Case(f"from_files: {what}", [FROM_FILES], 1, ("model.h5", needle), prep, python=True))
        out.append(Case(f"inspect --json: {what}", ["inspect", "model.h5", "--json"], 1, ("model.h5",), prep))
        if what in ("NaN weight", "weights x1.01", "float64 weight, rehashed", "mode relabelled", "gzip chunk corrupt"):
            out.append(Case(f"train --init: {what}", INIT, 1, ("model.h5", needle), prep))
            out.append(Case(f"bench: {what}", BENCH, 1, ("model.h5", needle), prep))
    return out


def no_live_left(d: Path, proc) -> list[str]:
    return [f"left {p.name}/" for p in d.iterdir() if p.is_dir() and p.name.endswith("_live")] + \
           [f"left {p.name}" for p in d.glob("*.lock")]


SETTINGS = [("common.pieces=5", "common.pieces"), ("common.lam=4", "common.lam"), ("common.camera.hfov_deg=60", "common.camera.hfov_deg"),
            ("common.camera.width=80", "common.camera.width"), ("common.camera.height=48", "common.camera.height"),
            ("common.camera.near=0.3", "common.camera.near"), ("common.camera.far=10", "common.camera.far"),
            ("common.horizon=6", "common.horizon"), ("common.rho=3", "common.rho"), ("common.limits.a_max=5", "common.limits.a_max")]


def settings_cases() -> list[Case]:
    out = [Case(f"fly --set {s}", [*FLY_JOINT, "--set", s], 2, (key, "model.h5")) for s, key in SETTINGS]
    out += [Case(f"bench --set {s}", [*BENCH, "--set", s], 2, (key,)) for s, key in SETTINGS[:3]]
    return out


def fly_world(world: str) -> list[str]:
    """The fly arguments with another ``--world``."""
    args = list(FLY)
    args[args.index("--world") + 1] = world
    return args


def value_cases() -> list[Case]:
    big = str(2 ** 64)
    return [
        Case("train --device foo", [*TRAIN, "--out", "m.h5", "--device", "foo"], 2, ("--device", "foo"), check=no_live_left),
        Case("train --device cuda without CUDA", [*TRAIN, "--out", "m.h5", "--device", "cuda"], 2, ("--device", "cuda"), check=no_live_left),
        Case("fly --seed 2**64", [*FLY, "--planner", "classical", "--seed", big], 2, ("--seed",)),
        Case("train --set train.seed=2**64", [*TRAIN, "--out", "m.h5", "--set", f"train.seed={big}"], 2, ("train.seed",), check=no_live_left),
        Case("gen-worlds --set gen_worlds.seed=2**64", ["gen-worlds", *BASE, "--out", "w2.h5", "--set", f"gen_worlds.seed={big}"], 2, ("gen_worlds.seed",)),
        Case("gen-worlds --scheduler notaurl", ["gen-worlds", *BASE, "--out", "w2.h5", "--scheduler", "notaurl"], 2, ("--scheduler", "notaurl")),
        Case("train --live is a file", [*TRAIN, "--out", "m.h5", "--live", "curves.txt"], 2, ("--live", "curves.txt"), write_file("curves.txt"), check=no_live_left),
        Case("train --live is an input", [*TRAIN, "--out", "m.h5", "--live", "dataset.h5"], 2, ("--live", "dataset.h5"), check=no_live_left),
        Case("train --live holds the inputs", [*TRAIN, "--out", "m.h5", "--live", "."], 2, ("--live",), check=no_live_left),
        Case("train --out /proc/x.h5", [*TRAIN, "--out", "/proc/x.h5"], 2, ("/proc/x",)),
        Case("fly --out /proc/x.h5", [*FLY[:-1], "/proc/x.h5", "--planner", "classical"], 2, ("/proc/x",)),
        Case("bench --out /proc/x", [*BENCH[:-1], "/proc/x"], 2, ("/proc/x",)),
        Case("gen-worlds --out /proc/x.h5", ["gen-worlds", *BASE, "--out", "/proc/x.h5"], 2, ("/proc/x",)),
        Case("fly: missing model, one line", [*FLY, "--planner", "learned", "--model", "nope.h5"], 1, ("nope.h5",)),
        Case("fly: bad --world, one line", [*fly_world("world_9999"), "--planner", "classical"], 2, ("world_9999",)),
        Case("train: bad input leaves no _live", [*TRAIN, "--out", "m.h5", "--set", "common.pieces=5"], None, ("primitives.h5|common.pieces",),
             check=no_live_left),
    ]


def good_cases() -> list[Case]:
    return [
        Case("params --set x=1e9 is a number", ["params", "--set", "common.rho=1e3", "--yaml"], 0, ()),
        Case("fly --quiet", [*FLY, "--planner", "classical", "--quiet"], 0, ()),
        Case("fly --world 2 (an index)", [*fly_world("2"), "--planner", "classical"], 0, ()),
    ]


def rollout_cases() -> list[Case]:
    pos = "episodes/00000/position"
    return [
        Case("inspect rollouts.h5: NaN position, rehashed", ["inspect", "rollouts.h5"], 1, ("rollouts.h5", "position"),
             edit("rollouts.h5", set_values(pos, np.nan), again=True)),
        Case("inspect flight.h5: NaN position, rehashed", ["inspect", "flight.h5"], 1, ("flight.h5", "position"),
             edit("flight.h5", set_values("position", np.nan), again=True)),
    ]


def all_cases() -> list[Case]:
    return [*model_cases(), *settings_cases(), *value_cases(), *good_cases(), *rollout_cases()]


# ----------------------------------------------------------------------------- running


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def run_case(case: Case, base: Path, work: Path, timeout: float) -> dict:
    d = work / re.sub(r"[^A-Za-z0-9]+", "_", case.name)
    if d.exists():
        shutil.rmtree(d)
    d.mkdir(parents=True)
    for n in FILES:
        shutil.copy(base / n, d / n)
    if case.prepare is not None:
        case.prepare(d)
    before = {p.name: _digest(p) for p in d.iterdir() if p.is_file()}
    entries = set(p.name for p in d.iterdir())
    cmd = [sys.executable, "-c", case.argv[0]] if case.python else [*CLI, *case.argv]
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, cwd=d, env=ENV, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        proc = subprocess.CompletedProcess(cmd, 0, "", "(timed out: still working)")
    wall = time.perf_counter() - t0
    flags = []
    err = proc.stderr.strip()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    if case.code == 0:
        if proc.returncode != 0:
            flags.append("refused")
    else:
        if proc.returncode == 0:
            flags.append("accepted")
        else:
            if case.code is not None and proc.returncode != case.code:
                flags.append("exit")
            if not all(any(alt in err for alt in n.split("|")) for n in case.needles):
                flags.append("unnamed")
            if len(lines) > 1:
                flags.append("lines")
            new = [p for p in d.iterdir() if p.name not in entries]
            if new:
                flags.append("leftover")
    if RAW.search(proc.stderr + proc.stdout if proc.returncode else proc.stderr):
        flags.append("traceback")
    changed = [n for n, h in before.items() if n in FILES and (not (d / n).exists() or _digest(d / n) != h)]
    if changed:
        flags.append("overwritten")
    if case.check is not None and proc.returncode != 0:
        extra = case.check(d, proc)
        if extra and "leftover" not in flags:
            flags.append("leftover")
    shutil.rmtree(d, ignore_errors=True)
    return {"case": case.name, "rc": proc.returncode, "flags": flags, "wall_s": round(wall, 1),
            "message": lines[-1][:300] if lines else ""}


def lock_case(base: Path, work: Path) -> dict:
    """Two ``train`` runs on one --out: the second must be refused while the first runs, and the
    curves (the --live folder) must not mix."""
    d = work / "two_writers"
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    for n in ("worlds.h5", "primitives.h5", "dataset.h5"):
        shutil.copy(base / n, d / n)
    argv = [*CLI, *TRAIN[:-1], "--set", "train.imitation.epochs=6", "--out", "m.h5", "-q"]
    first = subprocess.Popen(argv, cwd=d, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (d / "m_live" / "metrics.json").exists() and first.poll() is None:
        time.sleep(0.2)
    second = subprocess.run(argv, cwd=d, env=ENV, capture_output=True, text=True, timeout=600)
    first.communicate(timeout=600)
    flags = []
    if second.returncode == 0:
        flags.append("accepted")
    elif second.returncode != 2:
        flags.append("exit")
    if second.returncode and "m.h5" not in second.stderr:
        flags.append("unnamed")
    loss = d / "m_live" / "plots" / "metrics" / "train" / "loss.tsv"
    steps = [ln.split("\t")[0] for ln in loss.read_text().splitlines()[1:]] if loss.exists() else []
    if len(steps) != len(set(steps)) or first.returncode != 0:
        flags.append("overwritten")
    if list(d.glob("*.lock")):
        flags.append("leftover")
    shutil.rmtree(d, ignore_errors=True)
    return {"case": "train twice on one --out", "rc": second.returncode, "flags": flags, "wall_s": 0.0,
            "message": second.stderr.strip().splitlines()[-1][:300] if second.stderr.strip() else ""}


KINDS = ("accepted", "overwritten", "traceback", "unnamed", "exit", "lines", "leftover", "refused")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/e2eplan-bad-inputs"))
    ap.add_argument("--only", default="", help="Run only the cases whose name contains this.")
    ap.add_argument("--json", type=Path, default=None, help="Write every case's result here.")
    ap.add_argument("--timeout", type=float, default=240.0, help="Seconds per case.")
    args = ap.parse_args()
    base = args.work / "base"
    build_base(base)
    results = []
    cases = [c for c in all_cases() if args.only in c.name]
    for case in cases:
        r = run_case(case, base, args.work / "cases", args.timeout)
        results.append(r)
        print(f"{r['wall_s']:6.1f}s  {','.join(r['flags']) or 'ok':30s} {r['case']}  | {r['message'][:140]}", flush=True)
    if args.only in "train twice on one --out":
        r = lock_case(base, args.work)
        results.append(r)
        print(f"{'':7s} {','.join(r['flags']) or 'ok':30s} {r['case']}  | {r['message'][:140]}", flush=True)
    counts = {k: sum(k in r["flags"] for r in results) for k in KINDS}
    print(f"\n{len(results)} cases: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    if args.json is not None:
        args.json.write_text(json.dumps({"counts": counts, "cases": results}, indent=1) + "\n")


if __name__ == "__main__":
    main()
