"""Synthetic inputs of the render, train, aggregate and bench tests: small worlds, straight-line
experts, a real primitives library, the tiny training schedule."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from e2eplan.config import load_params
from e2eplan.expert.io import SPLIT_CODES, ExpertTable, write_experts
from e2eplan.world.io import read_worlds


def params(*overrides: str):
    """Built-in defaults plus ``overrides`` (never a params.yaml of the working directory)."""
    return load_params(overrides=list(overrides), cwd=Path(__file__).parent)


WORLD_OVERRIDES = ["gen_worlds.count=2", "gen_worlds.width=30", "gen_worlds.length=30"]
"""Two 30 m x 30 m worlds: quick to generate, a handful of columns and rings each."""


def make_worlds(path: Path, seed: int = 0) -> Path:
    from e2eplan.world.stage import main

    return main(params(*WORLD_OVERRIDES, f"gen_worlds.seed={seed}"), path, quiet=True)


def straight_experts(worlds_path: Path, rows_per_world: int = 6, pieces: int = 4, lam: int = 5,
                     horizon: float = 8.0, seed: int = 0) -> ExpertTable:
    """Straight 8 m lines from the west edge band heading roughly east, with a forward acceleration."""
    rng = np.random.default_rng(seed)
    records = read_worlds(worlds_path)
    nl = pieces * lam
    rows = []
    for rec in records:
        for _ in range(rows_per_world):
            L = float(rec.world.size[1])
            p0 = np.array([2.0, rng.uniform(0.3 * L, 0.7 * L), rng.uniform(1.0, 3.0)])
            yaw = rng.uniform(-0.6, 0.6)
            heading = np.array([np.cos(yaw), np.sin(yaw), 0.0])
            climb = np.array([0.0, 0.0, rng.uniform(-0.1, 0.1)])
            s = horizon * np.arange(1, nl + 1) / nl
            points = p0 + s[:, None] * (heading + climb)
            v0 = 1.5 * heading
            a0 = rng.uniform(0.5, 3.0) * heading + np.array([0.0, 0.0, rng.uniform(-1.0, 1.0)])
            half = np.column_stack([rng.uniform(0.5, 1.5, nl), rng.uniform(0.5, 1.5, nl), rng.uniform(0.4, 1.0, nl)])
            rows.append((rec, p0, yaw, v0, a0, points, half))
    m = len(rows)
    start_state = np.zeros((m, 3, 3))
    for i, (_, p0, _, v0, a0, _, _) in enumerate(rows):
        start_state[i] = [p0, v0, a0]
    points = np.stack([r[5] for r in rows])
    return ExpertTable(
        coeffs=np.zeros((m, pieces, 6, 3)), durations=np.ones((m, pieces)), start_state=start_state,
        start_yaw=np.array([r[2] for r in rows]), goal=points[:, -1].copy(),
        world=np.array([r[0].index for r in rows], dtype=np.int32),
        split=np.array([SPLIT_CODES[r[0].split] for r in rows], dtype=np.int8),
        episode=np.arange(m, dtype=np.int32), step=np.zeros(m, np.int32), points=points,
        box_center=points + 0.1, box_half=np.stack([r[6] for r in rows]), energy=np.ones(m), cost=np.ones(m),
    )


def save_experts(path: Path, table: ExpertTable, worlds_path: Path | None, *, pieces: int = 4, lam: int = 5,
                 horizon: float = 8.0) -> Path:
    write_experts(
        path, table,
        summary={"attempted": len(table), "recorded": len(table), "failures": {}, "episodes": len(table), "episodes_reached": 0},
        attrs={"pieces": pieces, "lam": lam, "limits": {}, "rho": 10.0, "drone_radius": 0.25, "horizon": horizon},
        config={}, inputs={"worlds": worlds_path} if worlds_path is not None else {},
    )
    return path


def make_primitives(experts_path: Path, out: Path, k: int = 3, overrides: tuple[str, ...] = ()) -> Path:
    from e2eplan.primitives.stage import main

    return main(params(f"build_primitives.k={k}", *overrides), experts_path, out, quiet=True)


TRAIN_OVERRIDES = (
    "train.imitation.epochs=2", "train.imitation.batch=8", "train.joint.epochs=1", "train.joint.batch=4",
    "train.joint.samples_per_epoch=8", "train.network.channels=[4,8,8,8]", "train.network.latent=32",
    "train.network.state_hidden=16", "train.network.head_hidden=32", "train.min_primitive_count=0",
    "train.eval_batch=64",
)
"""A network and schedule small enough for a test to train in seconds (the train and bench tests)."""


def train_params(*overrides: str):
    """Built-in defaults with the tiny training schedule, plus ``overrides``."""
    return params(*TRAIN_OVERRIDES, *overrides)


def tiny_rendered_data(d: Path) -> dict:
    """worlds.h5 (3 worlds of 30 m, one per split), experts.h5 (8 straight rows per world),
    primitives.h5 (k = 3) and dataset.h5 (rendered) in ``d``: name → path, and ``dir``."""
    from e2eplan.render.stage import main as render
    from e2eplan.world.stage import main as gen_worlds

    worlds = gen_worlds(params("gen_worlds.count=3", "gen_worlds.width=30", "gen_worlds.length=30",
                               "gen_worlds.val_fraction=0.34", "gen_worlds.test_fraction=0.33"), d / "worlds.h5", quiet=True)
    experts = save_experts(d / "experts.h5", straight_experts(worlds, rows_per_world=8), worlds)
    primitives = make_primitives(experts, d / "primitives.h5", k=3)
    dataset = render(params("build_primitives.k=3"), worlds, experts, primitives, d / "dataset.h5", quiet=True)
    return {"dir": d, "worlds": worlds, "experts": experts, "primitives": primitives, "dataset": dataset}
