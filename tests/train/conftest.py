"""Fixtures of the train tests: a small rendered dataset (3 worlds: train, val, test) per session."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "render"))

from render_synthetic import make_primitives, params, save_experts, straight_experts  # noqa: E402

TRAIN_OVERRIDES = (
    "train.imitation.epochs=2", "train.imitation.batch=8", "train.joint.epochs=1", "train.joint.batch=4",
    "train.joint.samples_per_epoch=8", "train.network.channels=[4,8,8,8]", "train.network.latent=32",
    "train.network.state_hidden=16", "train.network.head_hidden=32", "train.min_primitive_count=0",
    "train.eval_batch=64",
)
"""A network and schedule small enough for a test to train in seconds."""


def train_params(*overrides: str):
    return params(*TRAIN_OVERRIDES, *overrides)


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory):
    """worlds.h5 (3 worlds of 30 m, one per split), experts.h5 (8 straight rows per world),
    primitives.h5 (k = 3), dataset.h5 (rendered)."""
    from e2eplan.render.stage import main as render
    from e2eplan.world.stage import main as gen_worlds

    d = tmp_path_factory.mktemp("train_data")
    worlds = gen_worlds(params("gen_worlds.count=3", "gen_worlds.width=30", "gen_worlds.length=30",
                               "gen_worlds.val_fraction=0.34", "gen_worlds.test_fraction=0.33"), d / "worlds.h5", quiet=True)
    experts = save_experts(d / "experts.h5", straight_experts(worlds, rows_per_world=8), worlds)
    primitives = make_primitives(experts, d / "primitives.h5", k=3)
    dataset = render(params("build_primitives.k=3"), worlds, experts, primitives, d / "dataset.h5", quiet=True)
    return {"dir": d, "worlds": worlds, "experts": experts, "primitives": primitives, "dataset": dataset}


@pytest.fixture(scope="session")
def imitation_model(tiny_data):
    """A model trained 2 epochs in imitation mode on ``tiny_data``."""
    from e2eplan.train.stage import main

    out = tiny_data["dir"] / "model-imitation.h5"
    main(train_params(), tiny_data["dataset"], tiny_data["primitives"], tiny_data["worlds"], "imitation", out, quiet=True)
    return out
