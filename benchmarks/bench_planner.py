"""Planner latency at batch 1 on one core (torch and ONNX Runtime), and training throughput of both modes.

    python benchmarks/bench_planner.py --model model.h5 --primitives primitives.h5 \
        --dataset dataset.h5 --worlds worlds.h5 [--plans 300] [--steps 6] \
        [--backend torch|onnxruntime|both] [--onnx-options] [--no-throughput] [--top-k K --fallback-k F]

Latency (a subprocess with torch, numba, BLAS and ONNX Runtime on 1 thread): ``LearnedPlanner.plan``
on the dataset's test depth images (``--split``, default test) with their states, after a warm-up, each image planned by every
``--backend`` in turn (so both see the same machine load); p50 / p90 of every part of
``latency_ms`` (preprocess, network: encoder, logits, top-k corridors; optimisation:
``plan_in_cubes_batch`` of the k corridors; gate; selection; total: depth in → trajectory out),
for top-1, top-3, the bench's setting (``--top-k`` corridors, ``--fallback-k`` more when none flies) and
the unoptimised spline baseline; the total's p95, mean and std too.

Network only (same subprocess): ``PlannerNet.top_k`` under ``torch.inference_mode`` against
``OrtNetwork.top_k`` (the exported graph, one thread, all graph optimisations) at batch 1, k = 3,
on the same images, interleaved. ``--onnx-options`` adds ONNX Runtime variants: the graph
optimisation levels, no thread spinning, I/O binding with preallocated inputs, and int8 dynamic
quantisation (``onnxruntime.quantization.quantize_dynamic``: speed, the largest |difference| of
centres and half sides from the float32 network and how often its top-3 differs).

Throughput (a subprocess with the default threads, 2 on this machine; ``--no-throughput`` skips
it): training steps of the default schedule's batch on train samples, after one warm-up step;
samples/s of imitation and of joint mode (the layer's solve, Newton polish and implicit backward
included), and for joint the share of the step spent in the layer's forward.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time


PARTS = ("preprocess", "network", "optimisation", "gate", "selection", "total")
"""The parts of ``LearnedPlanner.plan``'s ``latency_ms``."""


def _backends(args) -> list[str]:
    return ["torch", "onnxruntime"] if args.backend == "both" else [args.backend]


def _stats(values) -> dict:
    import numpy as np

    v = np.asarray(values, dtype=np.float64)
    return {"p50": float(np.percentile(v, 50)), "p90": float(np.percentile(v, 90)), "p95": float(np.percentile(v, 95)),
            "mean": float(v.mean()), "std": float(v.std())}


def _latency(args) -> dict:
    import numpy as np
    import torch

    torch.set_num_threads(1)
    from e2eplan.model.planner import LearnedPlanner
    from e2eplan.render.dataset_io import read_dataset

    ds = read_dataset(args.dataset)
    from e2eplan.world.io import SPLITS

    rows = np.flatnonzero(ds.split == SPLITS.index(args.split))[: args.plans]
    out = {"plans": len(rows), "backends": _backends(args)}
    for name, k, opt, fallback in (("top1", 1, True, 0), ("top3", 3, True, 0), ("bench", args.top_k, True, args.fallback_k),
                                   ("spline", 1, False, 0)):
        planners = {b: LearnedPlanner.from_files(args.model, args.primitives, top_k=k, optimize=opt, backend=b) for b in _backends(args)}
        for planner in planners.values():
            planner.fallback_k = int(fallback)
        for planner in planners.values():
            for r in rows[:5]:  # warm-up: numba cache load, torch kernels, ORT's first run
                planner.plan(ds.depth_m(r), ds.velocity[r], ds.acceleration[r], ds.goal[r])
        lat = {b: {key: [] for key in PARTS} for b in planners}
        ok = {b: 0 for b in planners}
        for r in rows:
            for b, planner in planners.items():  # every backend on the same image, one after the other
                res = planner.plan(ds.depth_m(r), ds.velocity[r], ds.acceleration[r], ds.goal[r])
                ok[b] += res.ok
                for key in PARTS:
                    lat[b][key].append(res.latency_ms[key])
        out[name] = {b: {**{key: _stats(v) for key, v in lat[b].items()}, "ok": ok[b] / len(rows)} for b in planners}
    out["network_only"] = _network_only(args, ds, rows)
    return out


def _network_only(args, ds, rows) -> dict:
    """The network step alone at batch 1, k = 3: torch against ONNX Runtime (and with
    ``--onnx-options`` its variants), interleaved on the same images → name → p50 / p90 ms (and
    for int8 its differences from float32)."""
    import time

    import numpy as np
    import torch

    from e2eplan.model.io import load_trained
    from e2eplan.model.onnx import OrtNetwork, export_bytes

    net, _, _ = load_trained(args.model)
    net.eval()
    k = 3
    x = [(ds.depth_m(r)[None].astype(np.float32), *(np.asarray(a[r], np.float32)[None] for a in (ds.velocity, ds.acceleration, ds.goal)))
         for r in rows[: min(len(rows), 100)]]

    def run_torch(inp):
        with torch.inference_mode():
            return [t.numpy() for t in net.top_k(*(torch.from_numpy(a) for a in inp), k)]

    variants = {}
    if "torch" in _backends(args):
        variants["torch"] = run_torch
    if "onnxruntime" not in _backends(args):
        return _time_variants(variants, x, time)
    graph = export_bytes(net)
    ort_net = OrtNetwork(graph)
    variants["onnxruntime"] = lambda inp: ort_net.top_k(*inp, k)
    extra: dict = {}
    if args.onnx_options:
        import onnxruntime as ort

        for level in ("disable", "basic", "extended"):
            o = OrtNetwork(graph, optimization=level)
            variants[f"ort-{level}"] = (lambda o: lambda inp: o.top_k(*inp, k))(o)
        from e2eplan.model.onnx import session_options

        so = session_options()
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
        nospin = ort.InferenceSession(graph, so, providers=["CPUExecutionProvider"])
        variants["ort-no-spinning"] = lambda inp: _raw_run(nospin, inp, k)
        variants["ort-iobinding"] = _iobinding(ort_net.session, x[0], k)
        for name, ops in (("int8", None), ("int8-gemm", ("Gemm", "MatMul"))):  # everything, or the fully connected layers only
            q = _quantized(graph, ops)
            qsession = ort.InferenceSession(q, session_options(), providers=["CPUExecutionProvider"])
            variants[f"ort-{name}-dynamic"] = (lambda s: lambda inp: _raw_run(s, inp, k))(qsession)
            diff_c = diff_h = 0.0
            same = 0
            for inp in x:
                want, got = run_torch(inp), _raw_run(qsession, inp, k)
                same += bool(np.array_equal(want[0], got[0]))
                diff_c, diff_h = max(diff_c, float(np.abs(want[1] - got[1]).max())), max(diff_h, float(np.abs(want[2] - got[2]).max()))
            extra[name] = {"max_abs_centers_m": diff_c, "max_abs_half_m": diff_h, "same_top3": same / len(x),
                           "bytes": len(q), "fp32_bytes": len(graph)}
    timed = _time_variants(variants, x, time)
    cold = _time_variants(variants, x, time, cold=True)
    return {**timed, **{f"{n} (cold cache)": v for n, v in cold.items()}, **extra}


def _raw_run(session, inp, k):
    import numpy as np

    return session.run(["primitive", "centers", "half"], {"depth": inp[0], "velocity": inp[1], "acceleration": inp[2], "goal": inp[3],
                                                           "k": np.array([k], np.int64)})


def _iobinding(session, first, k):
    """ONNX Runtime with I/O binding: inputs bound once to preallocated buffers, copied into per call."""
    import numpy as np
    import onnxruntime as ort

    bufs = [np.zeros_like(a) for a in first]
    binding = session.io_binding()
    for name, buf in zip(("depth", "velocity", "acceleration", "goal"), bufs):
        binding.bind_ortvalue_input(name, ort.OrtValue.ortvalue_from_numpy(buf))
    kbuf = np.array([k], np.int64)
    binding.bind_ortvalue_input("k", ort.OrtValue.ortvalue_from_numpy(kbuf))

    def run(inp):
        for buf, a in zip(bufs, inp):
            np.copyto(buf, a)
        for name in ("primitive", "centers", "half"):
            binding.bind_output(name)
        session.run_with_iobinding(binding)
        return binding.copy_outputs_to_cpu()

    return run


def _quantized(graph: bytes, ops=None) -> bytes:
    """The graph with int8 dynamic quantisation of its weights: of the ``ops`` node types (None:
    MatMul / Gemm / Conv, per tensor), else per output channel."""
    import logging
    import tempfile
    from pathlib import Path

    from onnxruntime.quantization import QuantType, quantize_dynamic

    logging.getLogger().setLevel(logging.ERROR)  # its "run pre-processing first" notice
    with tempfile.TemporaryDirectory() as d:
        Path(d, "fp32.onnx").write_bytes(graph)
        kw = {} if ops is None else {"op_types_to_quantize": list(ops), "per_channel": True}
        quantize_dynamic(Path(d, "fp32.onnx"), Path(d, "int8.onnx"), weight_type=QuantType.QInt8, **kw)
        return Path(d, "int8.onnx").read_bytes()


def _time_variants(variants, x, time, cold: bool = False) -> dict:
    """Warm-up, then 5 rounds over the images, every variant on each image in a seeded random order
    (none always runs right after another's cache misses) → name → p50 / p90 ms. ``cold``: a
    32 MB buffer is read before each call, so the weights come from memory as they do in the
    planner, whose solver, gate and the simulator run between two network calls."""
    import numpy as np

    junk = np.ones(4_000_000) if cold else None

    for f in variants.values():
        for inp in x[:5]:
            f(inp)
    names = list(variants)
    rng = np.random.default_rng(0)
    times = {n: [] for n in names}
    for _ in range(5):
        for inp in x:
            for i in rng.permutation(len(names)):
                if junk is not None:
                    junk.sum()
                t0 = time.perf_counter()
                variants[names[i]](inp)
                times[names[i]].append(1e3 * (time.perf_counter() - t0))
    return {n: _stats(v) for n, v in times.items()}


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
    ap.add_argument("--split", choices=("train", "val", "test"), default="test", help="which images (never tune on test: use val while tuning)")
    ap.add_argument("--steps", type=int, default=6)
    from e2eplan.config import load_params

    bench = load_params(preset="default").bench  # the one source of the bench's setting
    ap.add_argument("--top-k", type=int, default=bench.top_k, help=f"the 'bench' row's top_k (default: the default preset's bench.top_k, {bench.top_k})")
    ap.add_argument("--fallback-k", type=int, default=bench.fallback_k,
                    help=f"the 'bench' row's fallback_k (default: the default preset's bench.fallback_k, {bench.fallback_k})")
    ap.add_argument("--backend", choices=("torch", "onnxruntime", "both"), default="both",
                    help="the planner's network runtime(s) to time (default both, on the same images)")
    ap.add_argument("--onnx-options", action="store_true", help="also time ONNX Runtime variants (optimisation levels, int8)")
    ap.add_argument("--no-throughput", action="store_true", help="latency only (no training steps)")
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
    parts = (("latency", one),) + (() if args.no_throughput else (("throughput", dict(os.environ)),))
    for part, env in parts:
        proc = subprocess.run([sys.executable, __file__, *sys.argv[1:], "--part", part], env=env, capture_output=True, text=True)
        if proc.returncode:
            sys.exit(f"bench_planner: the {part} subprocess failed (exit code {proc.returncode}): {proc.stderr.strip()[-2000:]}")
        results[part] = json.loads(proc.stdout.strip().splitlines()[-1])
    lat = results["latency"]
    print(f"planner latency, batch 1, one core, {lat['plans']} {args.split} images (ms, p50 / p90):")
    print(f"  (bench = the bench's setting: top-{args.top_k}, fallback {args.fallback_k}, the depth gate; every row has the gate)")
    for name in ("top1", "top3", "bench", "spline"):
        for b, r in lat[name].items():
            parts_ = "   ".join(f"{key} {r[key]['p50']:.2f} / {r[key]['p90']:.2f}" for key in PARTS)
            t = r["total"]
            print(f"  {name:6s} {b:11s}  {parts_}   (total p95 {t['p95']:.2f}, mean {t['mean']:.2f} ± {t['std']:.2f})   ok {100 * r['ok']:.1f} %")
    print("network only, batch 1, k = 3, one thread (ms, p50 / p90):")
    print("  (cold cache: a 32 MB read before each call, as the planner's solver, gate and the simulator do between two calls)")
    quant = ("int8", "int8-gemm")
    for n, r in lat["network_only"].items():
        if n not in quant:
            print(f"  {n:30s} {r['p50']:.3f} / {r['p90']:.3f}")
    for n in quant:
        if n in lat["network_only"]:
            q = lat["network_only"][n]
            print(f"  {n} dynamic quantisation: centres within {q['max_abs_centers_m']:.3g} m, half sides within {q['max_abs_half_m']:.3g} m "
                  f"of float32; the same top-3 on {100 * q['same_top3']:.0f} % of the images; {q['bytes']:,} bytes (float32 {q['fp32_bytes']:,})")
    if "throughput" in results:
        thr = results["throughput"]
        print(f"training throughput ({thr['threads']} threads):")
        print(f"  imitation  {thr['imitation']['samples_per_s']:.1f} samples/s (batch {thr['imitation']['batch']})")
        j = thr["joint"]
        print(f"  joint      {j['samples_per_s']:.1f} samples/s (batch {j['batch']}; the layer's forward is {100 * j['layer_forward_share']:.0f} % of a step)")
    print(json.dumps(results))


if __name__ == "__main__":
    main()
