"""Schema e2eplan/rollout (round trip, validation, refusal) and the fly / inspect commands."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from tests.support.pictures import colour, read_png

from e2eplan.artifacts import write_artifact
from e2eplan.errors import ArtifactError
from e2eplan.sim.io import read_rollout, write_rollout
from e2eplan.sim.loop import Rollout
from e2eplan.world.io import WORLDS_SCHEMA, write_world
from tests.sim.sim_cases import easy_world


def _rollout(P=4, K=6, N=4) -> Rollout:
    rng = np.random.default_rng(0)
    q = rng.normal(size=(K, 4))
    ok = np.array([True, False, True, True])[:P]
    return Rollout(
        time=np.arange(K) / 48.0, position=rng.normal(size=(K, 3)), velocity=rng.normal(size=(K, 3)),
        quaternion=q / np.linalg.norm(q, axis=1, keepdims=True), reference=rng.normal(size=(K, 3)),
        plan_time=np.arange(P) * 0.2, plan_latency_ms=rng.uniform(1, 9, P),
        plan_parts_ms={"map": rng.uniform(0, 1, P), "search": rng.uniform(0, 1, P)},
        plan_objective=np.where(ok, 50.0, np.nan), plan_ok=ok, plan_reason=["" if o else "no_path" for o in ok],
        plan_action=(["new", "brake", "brake", "pending"])[:P], plan_coeffs=rng.normal(size=(P, N, 6, 3)),
        plan_durations=rng.uniform(0.5, 1, (P, N)), world="w", planner="classical", seed=3,
        start=np.array([1.0, 2, 3]), goal=np.array([4.0, 5, 6]), reached=True, collided=False, flight_time=1.5,
        min_clearance=0.7, end_reason="reached", plan_latency_used_ms=np.full(P, 125.0),
        plan_state_time=np.arange(P) * 0.2 + 0.125, plan_takeover=np.append(np.arange(P - 1) * 0.2 + 0.125, np.nan),
        plan_brake=(["", "path", "continue", ""])[:P], plan_brake_deviation=np.array([np.nan, 0.01, np.nan, np.nan])[:P],
        plan_safe_until=np.array([np.nan, 0.9, 1.2, np.nan])[:P], latency="fixed", latency_ms=125.0)


def test_round_trip_and_bytes(tmp_path):
    r = _rollout()
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    write_rollout(a, r, body_radius=0.15, config={"x": 1}, inputs={})
    write_rollout(b, r, body_radius=0.15, config={"x": 1}, inputs={})
    assert a.read_bytes() == b.read_bytes()
    back = read_rollout(a)
    for name in ("time", "position", "velocity", "quaternion", "reference", "plan_time", "plan_latency_ms",
                 "plan_ok", "plan_coeffs", "plan_durations", "start", "goal"):
        assert np.array_equal(getattr(back, name), getattr(r, name)), name
    assert np.array_equal(back.plan_objective, r.plan_objective, equal_nan=True)
    assert back.plan_reason == r.plan_reason and back.plan_action == r.plan_action and back.plan_brake == r.plan_brake
    for name in ("plan_latency_used_ms", "plan_state_time", "plan_takeover", "plan_brake_deviation", "plan_safe_until"):
        assert np.array_equal(getattr(back, name), getattr(r, name), equal_nan=True), name
    assert (back.latency, back.latency_ms) == ("fixed", 125.0)
    assert set(back.plan_parts_ms) == {"map", "search"}
    assert (back.world, back.planner, back.seed, back.reached, back.collided, back.end_reason) == \
        ("w", "classical", 3, True, False, "reached")
    with h5py.File(a, "r") as f:  # DESIGN §12's names
        assert {"time", "position", "velocity", "quaternion", "plans"} <= set(f)
        assert {"time", "latency_ms", "objective", "ok"} <= set(f["plans"])
        for key in ("world", "planner", "seed", "start", "goal", "reached", "collided", "flight_time", "min_clearance"):
            assert key in f.attrs


def test_a_group_without_the_version_2_plan_data_reads_them_as_unknown(tmp_path):
    from e2eplan.sim.io import PLAN_FLOATS, read_rollout_group, write_rollout_group

    with h5py.File(tmp_path / "g.h5", "w") as f:
        write_rollout_group(f, _rollout(), body_radius=0.15)
        for name in (*PLAN_FLOATS, "brake"):
            del f["plans"][name]
        del f.attrs["latency"], f.attrs["latency_ms"]
        back = read_rollout_group(f, "g.h5")
    assert np.isnan(back.plan_takeover).all() and back.plan_takeover.shape == (4,) and back.plan_brake == [""] * 4
    assert (back.latency, back.latency_ms) == ("none", 0.0)


def test_validation_names_a_bad_action_and_a_takeover_before_its_tick(tmp_path):
    from e2eplan.artifacts import artifact_problems
    from e2eplan.sim.io import ROLLOUT_SCHEMA

    r = _rollout()
    r.plan_action[1] = "hover"
    r.plan_takeover[0] = -1.0
    path = tmp_path / "bad.h5"
    write_rollout(path, r, body_radius=0.15, config={}, inputs={})
    with h5py.File(path, "r") as f:
        text = " ".join(artifact_problems(f, ROLLOUT_SCHEMA))
    assert "plans/action has 'hover'" in text and "plans/takeover precedes" in text


def test_reader_refuses_another_schema(tmp_path):
    path = tmp_path / "worlds.h5"
    with write_artifact(path, WORLDS_SCHEMA, config={}) as f:
        write_world(f.create_group("worlds"), "world_0000", easy_world(), seed=0, split="test")
    with pytest.raises(ArtifactError, match="expected e2eplan/rollout, found e2eplan/worlds"):
        read_rollout(path)


class _Result:
    def __init__(self, code, out, err):
        self.returncode, self.stdout, self.stderr = code, out, err


def _cli(capsys, *args):
    """Run the CLI in this process (its entry point turns errors into one line and a code)."""
    from e2eplan.cli import main

    capsys.readouterr()
    code = main(list(args))
    out = capsys.readouterr()
    return _Result(code, out.out, out.err)


@pytest.fixture(scope="module")
def easy_worlds(tmp_path_factory):
    path = tmp_path_factory.mktemp("easy") / "worlds.h5"
    with write_artifact(path, WORLDS_SCHEMA, config={"test": "easy"}) as f:
        write_world(f.create_group("worlds"), "world_0000", easy_world(), seed=0, split="test")
    return path


def test_fly_and_inspect_commands(easy_worlds, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    pytest.importorskip("pybullet")
    out, png = tmp_path / "flight.h5", tmp_path / "flight.png"
    res = _cli(capsys, "fly", "--worlds", str(easy_worlds), "--world", "world_0000", "--seed", "2", "--out", str(out),
               "--png", str(png), "--set", "sim.time_limit=30", "--latency", "fixed", "--latency-ms", "60")
    assert res.returncode == 0, res.stderr
    img = read_png(png)  # left: the top view with the flown path (colour-mapped speed); right: height, speed
    assert img.shape[:2] == (682, 1210)
    assert colour(img, (0.05, 0.60, 0.08, 0.92)) > 0.01  # the path and the colour bar over the world
    assert colour(img, (0.72, 0.98, 0.09, 0.43)) > 0.003  # the height curve (blue)
    assert colour(img, (0.72, 0.98, 0.55, 0.89)) > 0.003  # the speed curve (purple) and the replan lines
    res = _cli(capsys, "inspect", str(out), "--json", "--png", str(tmp_path / "again.png"))
    assert res.returncode == 0, res.stderr
    again = read_png(tmp_path / "again.png")
    assert again.shape == img.shape and np.abs(again - img).mean() < 0.01  # the same picture, drawn from the file
    info = json.loads(res.stdout)
    assert info["schema"] == "e2eplan/rollout" and info["valid"], info["problems"]
    s = info["summary"]
    assert s["reached"] and not s["collided"] and s["planner"] == "classical" and s["replans"] > 5
    assert s["tracking_error_m"]["rms"] < 0.05
    assert s["latency"]["mode"] == "fixed" and s["latency"]["fixed_ms"] == 60.0
    assert s["latency"]["used_ms_mean"] == pytest.approx(15 / 240 * 1e3)  # 60 ms rounded up to whole physics steps
    assert info["config"]["sim"]["latency"] == "fixed" and info["config"]["sim"]["latency_ms"] == 60.0


@pytest.mark.parametrize("args, code, message", [
    (["--world", "nope"], None, "'nope'"),
    (["--world", "world_0000", "--planner", "magic"], 2, "unknown planner 'magic'"),
    (["--world", "world_0000", "--planner", "learned"], 2, "needs --model"),
    (["--world", "world_0000", "--set", "sim.replan_rate=3"], 2, "multiple of replan_rate"),
    (["--world", "world_0000", "--latency", "sometimes"], 2, "--latency must be one of none, fixed, measured"),
    (["--world", "world_0000", "--latency-ms", "-3"], 2, "--latency-ms must be in [0, 10000] ms"),
    (["--world", "world_0000", "--latency-ms", "nan"], 2, "--latency-ms must be in [0, 10000] ms"),
])
def test_fly_bad_input_is_one_line(easy_worlds, tmp_path, capsys, monkeypatch, args, code, message):
    monkeypatch.chdir(tmp_path)
    res = _cli(capsys, "fly", "--worlds", str(easy_worlds), "--out", str(tmp_path / "x.h5"), *args)
    assert (res.returncode != 0 if code is None else res.returncode == code), res.stderr
    assert message in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert not (tmp_path / "x.h5").exists()
