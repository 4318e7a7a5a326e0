"""Fixtures of the render tests: one small pipeline (worlds → straight experts → primitives) per session."""

from __future__ import annotations

import pytest

from tests.support.render_synthetic import (
    make_primitives,
    make_worlds,
    save_experts,
    straight_experts,
)


@pytest.fixture(scope="session")
def pipeline(tmp_path_factory):
    """Paths of a worlds file (2 worlds), experts (12 straight rows) and primitives (k = 3)."""
    d = tmp_path_factory.mktemp("render_pipeline")
    worlds = make_worlds(d / "worlds.h5")
    experts = save_experts(d / "experts.h5", straight_experts(worlds), worlds)
    primitives = make_primitives(experts, d / "primitives.h5")
    return {"dir": d, "worlds": worlds, "experts": experts, "primitives": primitives}
