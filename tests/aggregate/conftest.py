"""Fixtures of the aggregate tests: the tiny rendered data (3 worlds of 30 m: train, val, test),
a seeded untrained joint model on its library, and one aggregate round over them."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "render"))

from render_synthetic import TRAIN_OVERRIDES, params, tiny_rendered_data  # noqa: E402

AGG_OVERRIDES = ("build_primitives.k=3", "aggregate.episodes_per_world=2", "aggregate.time_limit=3.0",
                 "aggregate.replan_stride=2")
"""Two 3 s episodes in the train world, every second replanning state labelled."""


def agg_params(*overrides: str):
    return params(*TRAIN_OVERRIDES, *AGG_OVERRIDES, *overrides)


def write_model(p, primitives, worlds, out: Path, mode: str, seed: int) -> Path:
    """A model file as ``e2eplan train`` writes it (its ``common`` config, its primitives and worlds
    inputs) with a seeded freshly initialised network: the tests check the round's bookkeeping."""
    import torch

    from e2eplan.config import stage_config
    from e2eplan.model.network import PlannerNet
    from e2eplan.primitives.io import read_primitives
    from e2eplan.train.checkpoint import write_model as write
    from e2eplan.train.stage import build_architecture

    lib = read_primitives(primitives)
    torch.manual_seed(seed)
    net = PlannerNet(build_architecture(p, lib.k, lib.n_points), lib.primitives)
    write(out, net, mode=mode, history=[], best_epoch=0, final={}, config=stage_config(p, "common", "train"),
          inputs={"primitives": primitives, "worlds": worlds})
    return out


@pytest.fixture(scope="session")
def agg_data(tmp_path_factory):
    d = tiny_rendered_data(tmp_path_factory.mktemp("agg_data"))
    p = agg_params()
    model = write_model(p, d["primitives"], d["worlds"], d["dir"] / "model.h5", "joint", seed=1)
    return {**d, "model": model}


@pytest.fixture(scope="session")
def agg_round(agg_data):
    """One round with 1 worker: the dataset path."""
    from e2eplan.aggregate.stage import main

    d = agg_data
    return main(agg_params(), d["worlds"], d["model"], d["primitives"], d["dir"] / "dataset-agg-1.h5", quiet=True)
