"""Shared pieces of the bench tests: the tiny training schedule and the short benchmark settings."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "render"))

from render_synthetic import params  # noqa: E402

TRAIN_OVERRIDES = (
    "train.imitation.epochs=2", "train.imitation.batch=8", "train.joint.epochs=1", "train.joint.batch=4",
    "train.joint.samples_per_epoch=8", "train.network.channels=[4,8,8,8]", "train.network.latent=32",
    "train.network.state_hidden=16", "train.network.head_hidden=32", "train.min_primitive_count=0",
    "train.eval_batch=64",
)
"""A network and schedule small enough to train in seconds."""

BENCH_OVERRIDES = (
    "bench.episodes_per_world=1", "bench.sweep_episodes_per_world=1", "bench.speed_limits=[2.0,4.0]",
    "bench.time_limit=3.0", "bench.max_test_samples=12",
)
"""One short episode per planner, a two-point speed sweep, 12 ablation samples."""


def bench_params(*overrides: str):
    return params(*TRAIN_OVERRIDES, *BENCH_OVERRIDES, "build_primitives.k=3", *overrides)
