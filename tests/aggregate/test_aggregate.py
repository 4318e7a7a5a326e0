"""aggregate: a DAgger round's dataset reads back with the dataset reader, its labels are the
expert's verified steps from the visited states in their planning frames, it is the same file for
any worker count, the train stage takes it beside the first dataset, and bad input (val or test
worlds, a model of another library) is refused in one line with nothing written."""

import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from e2eplan.aggregate import stage
from e2eplan.aggregate.visit import StateRecorder, fly_shard
from e2eplan.errors import ArtifactError, ConfigError
from e2eplan.expert.verify import verify_trajectory
from e2eplan.frames import (
    flatness_quaternion,
    normalise_end_distance,
    vectors_world_to_planning,
    world_to_planning,
)
from e2eplan.primitives.io import read_primitives
from e2eplan.render.dataset_io import NO_EXPERT_ROW, read_dataset
from e2eplan.train.data import planning_yaw
from e2eplan.world.io import read_worlds
from tests.aggregate.agg_cases import agg_params, write_model


def _train_world(worlds):
    return next(r for r in read_worlds(worlds) if r.split == "train")


def test_round_reads_back_all_train_with_consistent_labels(agg_round, agg_data):
    ds = read_dataset(agg_round)
    lib = read_primitives(agg_data["primitives"])
    train = _train_world(agg_data["worlds"])
    assert len(ds) > 0
    assert np.all(ds.split == 0) and np.all(ds.world == train.index) and np.all(ds.expert == NO_EXPERT_ROW)
    # the planning yaw the train stage reads from the attitude is a proper heading, and the
    # attitude is the flatness one of the planning-frame acceleration at that yaw
    yaw = planning_yaw(ds.quaternion)
    a_world = np.einsum("sij,sj->si", np.stack([[[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]] for y in yaw]), ds.acceleration)
    assert np.allclose(flatness_quaternion(a_world, yaw), ds.quaternion, atol=1e-9)
    # label primitive: the nearest primitive of the normalised chain, as build-primitives assigns
    feats, _ = normalise_end_distance(ds.label_points, lib.horizon, lib.min_end_distance)
    assert np.array_equal(ds.label_primitive, lib.label(feats))
    # the local goal lies at the horizon (or is the global goal, closer) and the chain ends there
    assert np.all(np.linalg.norm(ds.goal, axis=1) <= agg_params().common.horizon + 1e-6)
    assert np.allclose(ds.label_points[:, -1], ds.goal, atol=0.05)
    with h5py.File(agg_round, "r") as f:
        summary = json.loads(f.attrs["aggregate"])
        inputs = json.loads(f.attrs["inputs"])
        assert f.attrs["source"] == "aggregate" and int(f.attrs["round"]) == 1
    assert summary["episodes"] == 2 and summary["labelled"] == len(ds)
    assert summary["considered"] == summary["labelled"] + sum(summary["label_failures"].values())
    assert set(inputs) == {"worlds", "model", "primitives"}


def test_labels_are_verified_expert_steps_from_the_recorded_states(agg_data):
    """The worker's rows: every label passes the expert's verification from the state's head,
    and the dataset's inputs are that state in the call's planning frame."""
    p = agg_params("aggregate.episodes_per_world=1")
    rec = _train_world(agg_data["worlds"])
    shards = stage.make_shards(p, [rec], agg_data["model"], 1, workers=1)
    result = fly_shard(shards[0])
    t = result.table
    assert len(t) > 0 and result.considered == (result.states + 1) // 2
    rx, c = p.record_experts, p.common
    for m in range(len(t)):
        tail = np.zeros((3, 3))
        tail[0] = t.goal[m]
        assert verify_trajectory(rec.world, t.coeffs[m], t.durations[m], t.start_state[m], tail, t.box_center[m], t.box_half[m],
                                 c.limits, lam=c.lam, drone_radius=c.drone_radius, samples=rx.verify_samples, box_tol=rx.box_tol,
                                 limit_tol=rx.limit_tol, continuity_tol=rx.continuity_tol) is None
    assert np.all(t.step % 2 == 0)  # every second plan call (stride 2)
    from e2eplan.render.stage import sample_labels

    data = sample_labels(t, np.zeros(len(t), np.int64))
    assert np.allclose(data["velocity"], vectors_world_to_planning(t.start_state[:, None, 1], t.start_yaw)[:, 0])
    assert np.allclose(data["goal"], world_to_planning(t.goal[:, None], t.start_state[:, 0], t.start_yaw)[:, 0])


def test_state_recorder_keeps_each_plan_calls_state_and_delegates():
    calls = []

    class Inner:
        name, parts = "inner", ("a",)

        def reset(self, size):
            calls.append("reset")

        def plan(self, depth, state, goal):
            calls.append(("plan", state))
            return "outcome"

        def safe_until(self, traj, t):
            return 1.5

    r = StateRecorder(Inner())
    r.reset(np.zeros(3))
    assert r.plan(None, "s1", None) == "outcome" and r.plan(None, "s2", None) == "outcome"
    assert r.states == ["s1", "s2"] and r.name == "inner" and r.parts == ("a",) and r.safe_until(None, 0.0) == 1.5
    r.reset(np.zeros(3))
    assert r.states == [] and calls.count("reset") == 2


@pytest.mark.slow
def test_the_same_file_for_any_worker_count(agg_round, agg_data, tmp_path):
    d = agg_data
    out = stage.main(agg_params(), d["worlds"], d["model"], d["primitives"], tmp_path / "agg-2.h5", workers=2, quiet=True)
    assert Path(out).read_bytes() == Path(agg_round).read_bytes()


def test_rounds_fly_other_episodes():
    seeds = {stage.episode_seed(0, r, w, e) for r in (1, 2) for w in range(3) for e in range(4)}
    assert len(seeds) == 24 and all(0 <= s < 2**31 for s in seeds)


def test_val_and_test_worlds_are_refused_and_nothing_written(agg_data, tmp_path):
    d = agg_data
    out = tmp_path / "agg.h5"
    for rec in read_worlds(d["worlds"]):
        if rec.split == "train":
            continue
        with pytest.raises(ConfigError) as exc:
            stage.main(agg_params(), d["worlds"], d["model"], d["primitives"], out, world_names=(rec.name,), quiet=True)
        msg = str(exc.value)
        assert "\n" not in msg and rec.name in msg and rec.split in msg and "train worlds only" in msg
    with pytest.raises(ConfigError):
        stage.main(agg_params(), d["worlds"], d["model"], d["primitives"], out, round_=2, quiet=True)  # rounds = 1
    assert not out.exists() and not list(tmp_path.glob(".agg.h5*"))


def test_a_model_of_another_library_is_refused_and_nothing_written(agg_data, tmp_path):
    from tests.support.render_synthetic import make_primitives

    d = agg_data
    out = tmp_path / "agg.h5"
    other = make_primitives(d["experts"], tmp_path / "primitives-seed5.h5", k=3, overrides=("build_primitives.seed=5", "build_primitives.n_init=1"))
    other_k = make_primitives(d["experts"], tmp_path / "primitives-k4.h5", k=4)
    p = agg_params()
    cases = [(d["model"], other_k, "K"), (write_model(p, other_k, d["worlds"], tmp_path / "m4.h5", "joint", 0), d["primitives"], "K"),
             (write_model(p, d["primitives"], d["worlds"], tmp_path / "mi.h5", "imitation", 0), d["primitives"], "imitation")]
    assert not np.allclose(read_primitives(other).primitives, read_primitives(d["primitives"]).primitives)
    cases.append((d["model"], other, "another primitive library"))
    for model, primitives, word in cases:
        with pytest.raises(ArtifactError) as exc:
            stage.main(p, d["worlds"], model, primitives, out, quiet=True)
        assert "\n" not in str(exc.value) and word in str(exc.value), str(exc.value)
    assert not out.exists()


def test_cli_refuses_a_test_world_in_one_line(agg_data, tmp_path):
    d = agg_data
    test = next(r for r in read_worlds(d["worlds"]) if r.split == "test")
    out = tmp_path / "agg.h5"
    proc = subprocess.run([sys.executable, "-m", "e2eplan.cli", "aggregate", "--worlds", str(d["worlds"]), "--model", str(d["model"]),
                           "--primitives", str(d["primitives"]), "--out", str(out), "--world", test.name,
                           *sum((["--set", o] for o in ("build_primitives.k=3",)), [])],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "test world" in lines[0] and "Traceback" not in proc.stderr
    assert not out.exists()


@pytest.mark.slow
def test_train_takes_the_round_beside_the_first_dataset(agg_round, agg_data, tmp_path):
    from e2eplan.train.stage import main as train

    d = agg_data
    out = train(agg_params(), [d["dataset"], agg_round], d["primitives"], d["worlds"], "imitation", tmp_path / "mi.h5", quiet=True)
    with h5py.File(out, "r") as f:
        inputs = json.loads(f.attrs["inputs"])
        history = json.loads(f.attrs["history"])
    with h5py.File(agg_round, "r") as f:
        assert inputs["dataset_2"]["content_sha256"] == f.attrs["content_sha256"]
    assert inputs["dataset"]["path"] == str(d["dataset"]) and len(history) == 2
    from e2eplan.train import data as tdata

    base, agg = read_dataset(d["dataset"]), read_dataset(agg_round)
    both, _ = tdata.read_inputs([d["dataset"], agg_round], d["worlds"])
    assert len(both) == len(base) + len(agg)
    assert np.array_equal(both.depth[len(base):], agg.depth) and np.array_equal(both.label_points[: len(base)], base.label_points)
    assert int(np.sum(both.split == 0)) == int(np.sum(base.split == 0)) + len(agg)
    assert np.array_equal(both.split == 1, np.r_[base.split == 1, np.zeros(len(agg), bool)])  # val only from the first
