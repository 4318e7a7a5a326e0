"""The bench stage end to end on a tiny synthetic pipeline: metrics.json recomputed here from
predictions.h5 and rollouts.h5 (by h5py, not by the package's readers), the report, the plots,
worker-count independence, and the bad inputs (one line, exit 1, nothing written)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest

from e2eplan.errors import ArtifactError
from e2eplan.geometry import signed_distance
from e2eplan.world.io import read_worlds
from tests.bench.bench_cases import bench_params


def _strings(ds):
    return [s.decode() if isinstance(s, bytes) else str(s) for s in ds[()]]


def test_ablation_table_recomputed_from_predictions(bench_run):
    m = json.loads((bench_run / "metrics.json").read_text())
    with h5py.File(bench_run / "predictions.h5") as f:
        assert f.attrs["schema"] == "e2eplan/predictions"
        S = f["sample"].shape[0]
        assert 0 < S <= 12
        for model in ("imitation", "joint", "imitation_gate", "joint_gate"):
            g = f[model]
            safe, conv, energy = g["safe"][()], g["converged"][()], g["energy"][()]
            got = m["ablation"][model]
            assert got["samples"] == S
            assert got["safety_ratio"] == pytest.approx(safe.mean())
            if conv.any():
                assert got["energy"] == pytest.approx(energy[conv].mean())
            else:
                assert got["energy"] is None
            assert g["cube_center"].shape == (S, 20, 3) and g["coeffs"].shape == (S, 4, 6, 3)
        # the gate only removes candidates: a gated plan is ok only where some candidate converged
        for model in ("imitation", "joint"):
            assert not np.any(f[model + "_gate"]["converged"][()] & ~f[model]["converged"][()] & (f[model]["primitive"][()] < 0))
    assert "With the run-time depth gate" in (bench_run / "report.md").read_text()


def test_safe_flags_hold_on_dense_points(bench_data, bench_run):
    """A cube flagged safe keeps every one of its 5³ grid points farther than the drone radius from
    every obstacle (the world frame, through the stored planning frame); a sample flagged unsafe has
    a cube whose centre is within the radius plus its half diagonal of one."""
    worlds = [r.world for r in read_worlds(bench_data["worlds"])]
    radius = bench_params().common.drone_radius
    g = np.linspace(-1.0, 1.0, 5)
    grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    checked = 0
    with h5py.File(bench_run / "predictions.h5") as f:
        pos, yaw, world = f["position"][()], f["yaw"][()], f["world"][()]
        for model in ("imitation", "joint"):
            c, h, safe = f[model]["cube_center"][()], f[model]["cube_half"][()], f[model]["safe"][()]
            for s in np.flatnonzero(safe):
                cs, sn = np.cos(yaw[s]), np.sin(yaw[s])
                R = np.array([[cs, -sn, 0.0], [sn, cs, 0.0], [0.0, 0.0, 1.0]])
                pts = (c[s][:, None, :] + h[s][:, None, None] * grid[None]).reshape(-1, 3) @ R.T + pos[s]
                assert signed_distance(worlds[world[s]], pts, bounds=True).min() > radius - 1e-9
                checked += 1
            for s in np.flatnonzero(~safe):  # unsafe: some cube centre within radius + its half diagonal (1-Lipschitz)
                cs, sn = np.cos(yaw[s]), np.sin(yaw[s])
                R = np.array([[cs, -sn, 0.0], [sn, cs, 0.0], [0.0, 0.0, 1.0]])
                sd = signed_distance(worlds[world[s]], c[s] @ R.T + pos[s], bounds=True)
                assert np.any(sd <= radius + np.sqrt(3.0) * h[s] + 1e-3)
                checked += 1
    assert checked == 2 * pos.shape[0]


def test_closed_loop_table_recomputed_from_rollouts(bench_run):
    m = json.loads((bench_run / "metrics.json").read_text())
    cl = m["closed_loop"]
    with h5py.File(bench_run / "rollouts.h5") as f:
        assert f.attrs["schema"] == "e2eplan/rollouts"
        planners, sweep = _strings(f["planner"]), f["sweep"][()]
        groups = [f["episodes"][k] for k in sorted(f["episodes"])]
        assert len(groups) == len(planners)
        assert set(planners) == {"learned", "learned-noopt", "classical"}
        # the same seeded episodes for every planner: same start and goal
        starts = {p: [tuple(g.attrs["start"]) for g, q, s in zip(groups, planners, sweep) if q == p and not s] for p in set(planners)}
        assert starts["learned"] == starts["classical"] == starts["learned-noopt"]
        for p in set(planners):
            eps = [g for g, q, s in zip(groups, planners, sweep) if q == p and not s]
            lat = np.concatenate([g["plans/latency_ms"][()] for g in eps])
            ok = np.concatenate([g["plans/ok"][()] for g in eps])
            obj = np.concatenate([g["plans/objective"][()] for g in eps])
            got = cl[p]
            assert got["episodes"] == len(eps)
            assert got["success_rate"] == pytest.approx(np.mean([g.attrs["reached"] for g in eps]))
            assert got["collision_rate"] == pytest.approx(np.mean([g.attrs["collided"] for g in eps]))
            assert got["latency_ms"]["mean"] == pytest.approx(lat.mean())
            assert got["latency_ms"]["std"] == pytest.approx(lat.std())
            assert got["latency_ms"]["p50"] == pytest.approx(np.percentile(lat, 50))
            assert got["latency_ms"]["p95"] == pytest.approx(np.percentile(lat, 95))
            if ok.any():
                assert got["objective"]["mean"] == pytest.approx(obj[ok].mean())
            assert got["min_clearance_m"]["min"] == pytest.approx(min(g.attrs["min_clearance"] for g in eps))
            parts = {"classical": {"map", "search", "corridor", "optimisation", "verification"}}.get(
                p, {"preprocess", "network", "optimisation", "selection", "frames"})
            assert parts <= set(got["latency_parts_ms"]) <= parts | {"gate"}
            events = [g.attrs["cause"] for g in eps if g.attrs["event"]]
            for cause, share in got["causes"].items():
                assert share == (pytest.approx(events.count(cause) / len(events)) if events else None)
        a, b = cl["classical"]["latency_ms"]["mean"], cl["learned"]["latency_ms"]["mean"]
        assert m["latency_ratio_classical_over_learned"] == pytest.approx(a / b)
        # the sweep: 2 m/s from its own episodes, 4 m/s (the main limit) from the main ones of the same seeds
        for p in ("learned", "classical"):
            row = m["speed_sweep"][p]
            assert set(row) == {"2", "4"}
            at2 = [g.attrs["reached"] for g, q, s in zip(groups, planners, sweep) if q == p and s and g.attrs["speed_limit"] == 2.0]
            assert row["2"]["episodes"] == len(at2) == 1
            assert row["2"]["success_rate"] == pytest.approx(np.mean(at2))
        assert "replans_leaving_cubes" in cl["learned"] and "replans_leaving_cubes" not in cl["classical"]


def test_intervals_latency_in_the_loop_and_causes_recomputed_from_rollouts(bench_run):
    """Every rate's Wilson interval from the episodes' counts; each planner flew with its calibrated
    fixed latency (recorded per episode and in the calibration record); every contact has a cause
    and every timeout or stall an end cause, and the failures add up; the sweep's ρ per point."""
    from e2eplan.bench.io import CAUSES, END_CAUSES
    from e2eplan.bench.metrics import wilson

    m = json.loads((bench_run / "metrics.json").read_text())
    cal = m["latency_calibration"]
    with h5py.File(bench_run / "rollouts.h5") as f:
        assert json.loads(f.attrs["latency_calibration"]) == cal
        planners, sweep = _strings(f["planner"]), f["sweep"][()]
        groups = [f["episodes"][k] for k in sorted(f["episodes"])]
        for p, c in m["closed_loop"].items():
            eps = [g for g, q, s in zip(groups, planners, sweep) if q == p and not s]
            n = len(eps)
            ends = [str(g.attrs["end_reason"]) for g in eps]
            for key, k in (("success_rate", sum(bool(g.attrs["reached"]) for g in eps)),
                           ("collision_rate", sum(bool(g.attrs["collided"]) for g in eps)),
                           ("timeout_rate", ends.count("timeout")), ("stall_rate", ends.count("stalled"))):
                assert c["counts"][key] == {"k": k, "n": n}
                assert c["ci95"][key] == pytest.approx(list(wilson(k, n)))
            assert cal[p]["calls"] == 8 and cal[p]["latency_fixed_ms"] > 0
            assert c["latency_mode"] == "fixed" and c["latency_fixed_ms"] == pytest.approx(cal[p]["latency_fixed_ms"])
            for g in [g for g, q in zip(groups, planners) if q == p]:  # the sweep's episodes too
                assert g.attrs["latency"] == "fixed" and g.attrs["latency_fixed_ms"] == pytest.approx(cal[p]["latency_fixed_ms"])
                if g.attrs["end_reason"] in ("timeout", "stalled"):
                    assert g.attrs["end_cause"] in END_CAUSES
                else:
                    assert g.attrs["end_cause"] == ""
                if g.attrs["collided"]:
                    assert g.attrs["cause"] in CAUSES
            assert sum(c["failures"].values()) == n - c["counts"]["success_rate"]["k"]
        assert "classical flights on" in cal["classical"]["source"] and "test-split images" in cal["learned"]["source"]
    for p in ("learned", "classical"):
        assert m["speed_sweep"][p]["2"]["rho"] == pytest.approx(10.0 * (2.0 / 4.0) ** 6)
        assert m["speed_sweep"][p]["4"]["rho"] == pytest.approx(10.0)


def test_report_and_plots(bench_run):
    m = json.loads((bench_run / "metrics.json").read_text())
    text = (bench_run / "report.md").read_text()
    for figure in ("82.1 %", "7.262", "85.2 %", "5.285", "59.90 ± 8.71", "3.49 ± 0.73", "61.65 ± 11.73", "24.33 ± 16.58"):
        assert figure in text
    assert f"{100 * m['ablation']['joint']['safety_ratio']:.1f} %" in text
    assert "## Table 1" in text and "## Table 2" in text and "Success against the speed limit" in text
    learned = m["closed_loop"]["learned"]
    lo, hi = learned["ci95"]["success_rate"]
    k, n = learned["counts"]["success_rate"]["k"], learned["counts"]["success_rate"]["n"]
    loses = text.split("## Where the learned planner still loses", 1)[1].split("##", 1)[0]
    assert f"{k}/{n} episodes" in loses and f"95 % CI {100 * lo:.0f}–{100 * hi:.0f} %" in loses
    assert ("dominant cause" in loses) == (k < n)
    assert f"fixed {learned['latency_fixed_ms']:.2f}" in text  # the latency it flew with, in Table 2
    assert "Latency calibration" in text and "Why timeouts and stalls did not arrive" in text
    for png in ("paths.png", "latency.png", "speed.png"):
        import matplotlib.image

        img = matplotlib.image.imread(bench_run / png)
        assert img.shape[0] > 200 and img.shape[1] > 300 and img[..., :3].std() > 0.01  # drawn, not blank


@pytest.mark.slow
def test_same_rollouts_for_any_worker_count(bench_data, bench_run):
    """The session's benchmark ran with one worker; its main learned and classical episodes flown
    again by two worker processes are identical (latencies aside)."""
    from e2eplan.bench.closed_loop import EpisodeTask, run_episode_task
    from e2eplan.bench.io import read_rollouts
    from e2eplan.parallel import run_shards

    d = bench_data
    p = bench_params()
    one = [e for e in read_rollouts(bench_run / "rollouts.h5") if not e.sweep and e.rollout.planner in ("learned", "classical")]
    tasks = [EpisodeTask(str(d["worlds"]), e.rollout.world, e.rollout.planner, str(d["model"]), e.rollout.seed, e.speed_limit, False, p,
                         e.rho, e.latency, e.latency_fixed_ms) for e in one]
    two = run_shards(run_episode_task, tasks, workers=2, quiet=True)
    assert len(one) == 2
    for a, b in zip(one, two):
        assert a.rollout.planner == b.rollout.planner and a.rollout.seed == b.rollout.seed
        np.testing.assert_array_equal(a.rollout.position, b.rollout.position)
        np.testing.assert_array_equal(a.rollout.plan_ok, b.rollout.plan_ok)
        np.testing.assert_array_equal(a.rollout.plan_coeffs, b.rollout.plan_coeffs)
        assert (a.event, a.cause, a.rollout.end_reason) == (b.event, b.cause, b.rollout.end_reason)
        assert set(a.calls) == set(b.calls)
        for k in a.calls:
            np.testing.assert_array_equal(a.calls[k], b.calls[k])


# ------------------------------------------------------------------------------ bad inputs


def _wrong_model(bench_data, tmp_path, *, k: int | None = None, n_points: int | None = None, mode: str = "joint"):
    """A model like the joint one but with another K or Nλ (random weights, the same writer)."""
    import dataclasses

    from e2eplan.model.config import Architecture
    from e2eplan.model.network import PlannerNet
    from e2eplan.train.checkpoint import load_network, write_model

    net, _ = load_network(bench_data["model"])
    arch = dataclasses.replace(net.arch, k=k or net.arch.k, n_points=n_points or net.arch.n_points)
    arch = Architecture.from_dict(arch.to_dict())
    prims = np.zeros((arch.k, arch.n_points, 3))
    prims[..., 0] = np.linspace(1.0, 8.0, arch.n_points)
    out = tmp_path / f"model-{arch.k}-{arch.n_points}.h5"
    from e2eplan.config import stage_config

    write_model(out, PlannerNet(arch, prims), mode=mode, history=[], best_epoch=0, final={},
                config=stage_config(bench_params(f"common.pieces={arch.n_points // 5}"), "common", "train"), inputs={})
    return out


@pytest.mark.parametrize("case", ["k", "n_points", "no_test", "baseline_joint", "model_imitation"])
def test_bad_inputs_refused_before_writing(bench_data, tmp_path, case):
    from e2eplan.bench.stage import main

    d = dict(bench_data)
    if case == "k":
        d["model"] = _wrong_model(bench_data, tmp_path, k=5)
        want = "K of the --model"
    elif case == "n_points":
        d["baseline"] = _wrong_model(bench_data, tmp_path, n_points=10, mode="imitation")
        want = "Nλ of the --baseline"
    elif case == "no_test":
        ds = tmp_path / "dataset.h5"
        shutil.copy(d["dataset"], ds)
        with h5py.File(ds, "r+") as f:
            s = f["split"][()]
            f["split"][...] = np.where(s == 2, 1, s)
        d["dataset"] = ds
        want = "no test samples"
    elif case == "baseline_joint":
        d["baseline"] = d["model"]
        want = "--baseline must be a model trained in imitation mode"
    else:
        d["model"] = d["baseline"]
        want = "--model must be a model trained in joint mode"
    out = tmp_path / "out"
    with pytest.raises(ArtifactError, match=want.replace("(", r"\(")):
        main(bench_params(), d["worlds"], d["dataset"], d["primitives"], d["model"], d["baseline"], out, quiet=True)
    assert not out.exists()


def _bench_cli(d, out, baseline=None):
    """``e2eplan bench`` on the bench_data files in a subprocess (baseline: the imitation model
    unless given) → the CompletedProcess."""
    env = {**os.environ, "DVC_NO_ANALYTICS": "1", "OMP_NUM_THREADS": "1"}
    baseline = d["baseline"] if baseline is None else baseline
    return subprocess.run([sys.executable, "-m", "e2eplan.cli", "bench", "--worlds", str(d["worlds"]),
                           "--dataset", str(d["dataset"]), "--primitives", str(d["primitives"]),
                           "--model", str(d["model"]), "--baseline", str(baseline), "--out", str(out), "-q"],
                          capture_output=True, text=True, env=env, timeout=120)


def test_cli_bad_baseline_one_line_exit_1(bench_data, tmp_path):
    out = tmp_path / "out"
    proc = _bench_cli(bench_data, out, baseline=bench_data["model"])
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "imitation mode" in lines[0] and "Traceback" not in proc.stderr
    assert not out.exists()


def test_cli_out_that_is_a_file_one_line_exit_2_before_any_work(bench_data, tmp_path):
    out = tmp_path / "bench"
    out.write_text("not a folder")
    proc = _bench_cli(bench_data, out)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "not a directory" in lines[0] and "Traceback" not in proc.stderr
    assert out.read_text() == "not a folder"


def test_output_folder_check_creates_nothing_and_refuses_an_unwritable_parent(tmp_path):
    from e2eplan.artifacts import check_output_dir

    target = tmp_path / "a" / "b"
    assert check_output_dir(target) == target and not (tmp_path / "a").exists()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(ArtifactError, match="cannot write there"):
        check_output_dir(blocker / "bench")  # the nearest existing ancestor is a file
