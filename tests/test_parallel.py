"""Shards give the same results in order on one process, a spawn pool and a Dask LocalCluster."""

import hashlib

import pytest

from e2eplan.config import load_params
from e2eplan.errors import E2eplanError
from e2eplan.parallel import run_shards
from e2eplan.world import stage


def _square(x):
    return x * x


class _Unpicklable(Exception):
    def __init__(self, x):  # a lambda attribute: pickling it fails
        super().__init__(f"shard {x}")
        self.handle = lambda: x


def _fails_on_3(x):
    if x == 3:
        raise ValueError(f"bad shard {x}")
    if x == 4:
        raise _Unpicklable(x)
    if x == 5:
        import os

        os._exit(7)  # the worker dies without a word
    return x


def test_a_worker_error_is_raised_in_the_parent_with_its_traceback():
    with pytest.raises(ValueError, match="bad shard 3") as info:
        run_shards(_fails_on_3, [0, 1, 2, 3], workers=2, quiet=True)
    assert any("raised in a worker process, shard 3" in n and "_fails_on_3" in n for n in info.value.__notes__)
    with pytest.raises(RuntimeError, match="_Unpicklable: shard 4"):
        run_shards(_fails_on_3, [0, 4], workers=2, quiet=True)


def test_a_worker_that_dies_is_one_clear_error():
    with pytest.raises(E2eplanError, match=r"a worker process ended \(exit code 7\) while it ran shard 1 of 3"):
        run_shards(_fails_on_3, [0, 5, 1], workers=2, quiet=True)


def test_order_is_kept_across_backends():
    shards = list(range(7))
    expected = [x * x for x in shards]
    assert run_shards(_square, shards, workers=1, quiet=True) == expected
    assert run_shards(_square, shards, workers=2, quiet=True) == expected


def test_dask_local_cluster_gives_the_same_worlds(tmp_path):
    distributed = pytest.importorskip("distributed")
    p = load_params(preset="tiny", overrides=["gen_worlds.count=4"], cwd=tmp_path)
    local = stage.main(p, tmp_path / "local.h5", quiet=True)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        remote = stage.main(p, tmp_path / "dask.h5", scheduler=cluster.scheduler_address, quiet=True)
    assert hashlib.sha256(local.read_bytes()).digest() == hashlib.sha256(remote.read_bytes()).digest()


def test_bad_worker_count_and_unreachable_scheduler(monkeypatch):
    import e2eplan.parallel

    with pytest.raises(E2eplanError, match="--workers"):
        run_shards(_square, [1], workers=0, quiet=True)
    monkeypatch.setattr(e2eplan.parallel, "SCHEDULER_TIMEOUT", "0.5s")  # the refusal, without 4 s of retries
    with pytest.raises(E2eplanError, match="cannot reach Dask scheduler"):
        run_shards(_square, [1], scheduler="tcp://127.0.0.1:9", quiet=True)


def test_episode_runs_cover_every_episode_once_in_order():
    from e2eplan.parallel import episode_runs

    for episodes in (1, 2, 5, 16, 17):
        for groups in (1, 3, 12):
            for workers in (1, 2, 8):
                runs = episode_runs(episodes, groups, workers)
                assert [e for r in runs for e in r] == list(range(episodes))
                assert all(len(r) > 0 for r in runs)
    assert len(episode_runs(16, 2, 2)) == 4  # 4 shards per worker over 2 worlds: 4 runs of 4 a world
