"""Shared fixtures of the expert tests: small worlds and a fast configuration."""

from __future__ import annotations

import numpy as np
import pytest

from e2eplan.artifacts import write_artifact
from e2eplan.config import load_params
from e2eplan.geometry import World
from e2eplan.world import stage as world_stage
from e2eplan.world.io import WORLDS_SCHEMA, write_world

FAST = [
    "gen_worlds.count=3", "gen_worlds.width=20", "gen_worlds.length=20", "gen_worlds.edge_band=3",
    "gen_worlds.column_density=0.06", "gen_worlds.ring_density=0.02",
    "record_experts.episodes_per_world=2", "record_experts.max_steps=12",
]


@pytest.fixture(scope="session")
def fast_params():
    return load_params(preset=None, overrides=FAST, cwd=None)


@pytest.fixture(scope="session")
def worlds_file(tmp_path_factory, fast_params):
    path = tmp_path_factory.mktemp("worlds") / "worlds.h5"
    world_stage.main(fast_params, path, quiet=True)
    return path


def wall_world() -> World:
    """20 × 20 m with a cross of touching columns (to the ceiling) along x = 10 and y = 10:
    every episode must cross a wall, so none can reach its goal."""
    line = np.arange(0.0, 20.01, 0.6)
    cols = [[10.0, y, 0.5, 6.0] for y in line] + [[x, 10.0, 0.5, 6.0] for x in line]
    return World(np.array(cols), np.zeros((0, 6)), np.array([20.0, 20.0, 4.0]))


@pytest.fixture(scope="session")
def wall_worlds_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("wall") / "worlds.h5"
    with write_artifact(path, WORLDS_SCHEMA, config={"test": "wall"}) as f:
        write_world(f.create_group("worlds"), "world_0000", wall_world(), seed=0, split="train")
    return path
