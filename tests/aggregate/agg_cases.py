"""Shared pieces of the aggregate tests: the short round settings and its model files."""

from __future__ import annotations

from pathlib import Path

from tests.support.models import write_untrained_model
from tests.support.render_synthetic import train_params

AGG_OVERRIDES = ("build_primitives.k=3", "aggregate.episodes_per_world=2", "aggregate.time_limit=3.0",
                 "aggregate.replan_stride=2")
"""Two 3 s episodes in the train world, every second replanning state labelled."""


def agg_params(*overrides: str):
    return train_params(*AGG_OVERRIDES, *overrides)


def write_model(p, primitives, worlds, out: Path, mode: str, seed: int) -> Path:
    """A model file as ``e2eplan train`` writes it (its ``common`` config, its primitives and worlds
    inputs) with a seeded freshly initialised network: the tests check the round's bookkeeping."""
    return write_untrained_model(p, primitives, out, mode, seed, worlds=worlds)
