"""Fixtures of the primitives tests."""

from __future__ import annotations

import pytest

from tests.primitives.prim_synthetic import make_table, save_table


@pytest.fixture(scope="module")
def experts_path(tmp_path_factory):
    """400 synthetic rows, Nλ = 20, horizon 8 m."""
    path = tmp_path_factory.mktemp("experts") / "experts.h5"
    return save_table(path, make_table(0, 400))
