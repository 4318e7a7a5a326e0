"""The record-experts stage: re-verification from the artifact, determinism, Dask, failures, bad input."""

import json

import h5py
import numpy as np
import pytest

from e2eplan.errors import ArtifactError
from e2eplan.expert import stage
from e2eplan.expert.io import read_experts
from e2eplan.expert.verify import verify_trajectory
from e2eplan.geometry import signed_distance
from e2eplan.opt.config import Limits
from e2eplan.world.io import read_worlds


@pytest.fixture(scope="module")
def experts_1(tmp_path_factory, fast_params, worlds_file):
    path = tmp_path_factory.mktemp("experts") / "experts.h5"
    stage.main(fast_params, worlds_file, path, workers=1, quiet=True)
    return path


def _content(path):
    with h5py.File(path, "r") as f:
        return f.attrs["content_sha256"], json.loads(f.attrs["config"])


def test_every_recorded_trajectory_passes_verification(experts_1, worlds_file, fast_params):
    table, attrs = read_experts(experts_1)
    worlds = read_worlds(worlds_file)
    cfg = fast_params.record_experts
    assert len(table) >= 20
    assert attrs["pieces"] == 4 and attrs["lam"] == 5 and attrs["horizon"] == fast_params.common.horizon
    limits = Limits(**attrs["limits"])
    for m in range(len(table)):
        tail = np.zeros((3, 3))
        tail[0] = table.goal[m]
        reason = verify_trajectory(worlds[table.world[m]].world, table.coeffs[m], table.durations[m],
                                   table.start_state[m], tail, table.box_center[m], table.box_half[m], limits,
                                   lam=attrs["lam"], drone_radius=attrs["drone_radius"], samples=cfg.verify_samples,
                                   box_tol=cfg.box_tol, limit_tol=cfg.limit_tol, continuity_tol=cfg.continuity_tol)
        assert reason is None, (m, reason)
        assert not np.any(np.isnan(table.points[m]))
        assert np.all(np.abs(table.points[m] - table.box_center[m]) <= table.box_half[m] + cfg.box_tol)
    # the boxes themselves are safe against the exact geometry (ground and ceiling included)
    from e2eplan.geometry import boxes_intersect

    for w in np.unique(table.world):
        rows = table.world == w
        hit = boxes_intersect(worlds[w].world, table.box_center[rows], table.box_half[rows],
                              inflate=attrs["drone_radius"], bounds=True)
        assert not hit.any()


def test_summary_counts_and_episode_structure(experts_1, worlds_file, fast_params):
    table, _ = read_experts(experts_1)
    with h5py.File(experts_1, "r") as f:
        s = dict(f["summary"].attrs)
    failures = json.loads(s["failures"])
    cfg = fast_params.record_experts
    assert s["recorded"] == len(table)
    assert s["episodes"] == 3 * cfg.episodes_per_world
    assert s["attempted"] == s["recorded"] + sum(failures.values())  # every attempt recorded or counted
    assert 0 < s["episodes_reached"] <= s["episodes"]
    worlds = read_worlds(worlds_file)
    codes = {"train": 0, "val": 1, "test": 2}
    for m in range(len(table)):
        assert table.split[m] == codes[worlds[table.world[m]].split]
    for e in np.unique(table.episode):
        rows = np.flatnonzero((table.episode == e) & (table.step >= 0))  # the episode's own steps
        assert table.step[rows[0]] == 0 and np.all(np.diff(table.step[rows]) >= 1)
        first = table.start_state[rows[0]]
        assert np.allclose(first[1:], 0.0)  # starts at rest
        size = worlds[table.world[rows[0]]].world.size
        edge = np.min([first[0, 0], size[0] - first[0, 0], first[0, 1], size[1] - first[0, 1]])
        assert edge == pytest.approx(cfg.edge_offset)
        # step s + k starts k replan intervals along step s's trajectory (k > 1 after failures)
        from e2eplan.traj import poly

        for a, b in zip(rows[:-1], rows[1:]):
            k = table.step[b] - table.step[a]
            assert k <= 1 + cfg.fallback_retries
            t = min(k * cfg.replan_interval, table.durations[a].sum())
            p = poly.evaluate(table.coeffs[a], table.durations[a], np.array(t))
            assert np.allclose(p, table.start_state[b, 0])


@pytest.mark.slow  # a worker-count replay (two spawned workers)
def test_worker_count_does_not_change_the_content(experts_1, tmp_path, fast_params, worlds_file):
    out2 = tmp_path / "experts2.h5"
    stage.main(fast_params, worlds_file, out2, workers=2, quiet=True)
    assert _content(out2)[0] == _content(experts_1)[0]


def test_dask_cluster_gives_the_same_content(experts_1, tmp_path, fast_params, worlds_file):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        out = tmp_path / "experts-dask.h5"
        stage.main(fast_params, worlds_file, out, scheduler=cluster.scheduler_address, quiet=True)
    assert _content(out)[0] == _content(experts_1)[0]


def test_wall_world_counts_failures(tmp_path, fast_params, wall_worlds_file):
    out = tmp_path / "wall.h5"
    stage.main(fast_params, wall_worlds_file, out, quiet=True)
    table, _ = read_experts(out)
    with h5py.File(out, "r") as f:
        s = dict(f["summary"].attrs)
    failures = json.loads(s["failures"])
    assert s["episodes_reached"] == 0
    # every episode ended on a counted failure, after at most fallback_retries retries
    assert s["episodes"] <= sum(failures.values()) <= s["episodes"] * (1 + fast_params.record_experts.fallback_retries)
    assert s["attempted"] == s["recorded"] + sum(failures.values())
    assert set(failures) <= {"no_path", "goal_blocked"}
    world = read_worlds(wall_worlds_file)[0].world
    if len(table):  # what was recorded before the wall is still safe
        from e2eplan.expert.verify import dense_samples

        for m in range(len(table)):
            p = dense_samples(table.coeffs[m], table.durations[m], 32, 0)
            assert signed_distance(world, p).min() >= 0.25


def test_bad_inputs_raise_one_line_artifact_errors(tmp_path, fast_params, experts_1):
    with pytest.raises(ArtifactError) as exc:
        stage.main(fast_params, tmp_path / "missing.h5", tmp_path / "out.h5", quiet=True)
    assert "missing.h5" in str(exc.value) and "\n" not in str(exc.value)
    with pytest.raises(ArtifactError) as exc:
        stage.main(fast_params, experts_1, tmp_path / "out.h5", quiet=True)  # an experts file, not worlds
    assert "e2eplan/worlds" in str(exc.value) and "\n" not in str(exc.value)
    assert not (tmp_path / "out.h5").exists()
    with pytest.raises(ArtifactError):
        read_experts(tmp_path / "missing.h5")


def test_shard_split_does_not_change_the_rows(fast_params, worlds_file):
    shards = stage.make_shards(fast_params, worlds_file, workers=1)
    s0 = shards[0]
    whole = stage.Shard(**{**s0.__dict__, "episodes": (0, 1)})
    parts = [stage.Shard(**{**s0.__dict__, "episodes": (e,)}) for e in (0, 1)]
    a = stage.record_shard(whole).table
    b = stage.ExpertTable.concat([stage.record_shard(p).table for p in parts])
    assert len(a) > 0
    for name in ("coeffs", "durations", "start_state", "episode", "step", "box_center", "box_half"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
