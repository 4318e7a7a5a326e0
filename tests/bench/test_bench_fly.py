"""``e2eplan fly --planner learned|learned-noopt --model``: the learned planners in the sim's loop."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from e2eplan.errors import ArtifactError, ConfigError
from e2eplan.world.io import read_worlds
from tests.bench.bench_cases import bench_params


def _test_world(worlds):
    return next(r.name for r in read_worlds(worlds) if r.split == "test")


@pytest.mark.parametrize("kind, model", [("learned", "model"), ("learned-noopt", "baseline")])
def test_fly_learned_writes_a_rollout_with_the_latency_parts(bench_data, tmp_path, kind, model):
    from e2eplan.sim.stage import main

    d = bench_data
    out = main(bench_params("sim.time_limit=1.0"), d["worlds"], _test_world(d["worlds"]), kind, 3, tmp_path / "f.h5",
               model=d[model])
    with h5py.File(out) as f:
        assert f.attrs["schema"] == "e2eplan/rollout" and f.attrs["planner"] == kind
        P = f["plans/time"].shape[0]
        assert P == 5  # 1 s at 5 Hz: replans at 0, 0.2, …, 0.8 s
        parts = {k: f["plans/latency"][k][()] for k in f["plans/latency"]}
        base = {"preprocess", "network", "optimisation", "selection", "frames"}
        assert base <= set(parts) <= base | {"gate"}  # the run-time gate's part where the planner has one
        total = f["plans/latency_ms"][()]
        assert np.all(sum(parts.values()) <= total + 1e-9) and np.all(total > 0)
        ok = f["plans/ok"][()]
        assert np.all(np.isfinite(f["plans/objective"][()][ok]))


def test_fly_refuses_a_model_of_the_other_mode_or_none(bench_data, tmp_path):
    from e2eplan.sim.stage import main

    d = bench_data
    with pytest.raises(ArtifactError, match="flies a joint model, this one was trained in imitation mode"):
        main(bench_params(), d["worlds"], _test_world(d["worlds"]), "learned", 0, tmp_path / "f.h5", model=d["baseline"])
    with pytest.raises(ConfigError, match="needs --model"):
        main(bench_params(), d["worlds"], _test_world(d["worlds"]), "learned-noopt", 0, tmp_path / "f.h5")
    assert not (tmp_path / "f.h5").exists()
