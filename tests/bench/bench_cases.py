"""Shared pieces of the bench tests: the tiny training schedule and the short benchmark settings."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "render"))

from render_synthetic import TRAIN_OVERRIDES, params  # noqa: E402

BENCH_OVERRIDES = (
    "bench.episodes_per_world=1", "bench.sweep_episodes_per_world=1", "bench.speed_limits=[2.0,4.0]",
    "bench.time_limit=3.0", "bench.max_test_samples=12",
)
"""One short episode per planner, a two-point speed sweep, 12 ablation samples."""


def bench_params(*overrides: str):
    return params(*TRAIN_OVERRIDES, *BENCH_OVERRIDES, "build_primitives.k=3", *overrides)
