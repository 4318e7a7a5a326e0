"""Shared pieces of the bench tests: the tiny training schedule and the short benchmark settings."""

from __future__ import annotations

import numpy as np

from e2eplan.geometry import World
from e2eplan.sim.loop import Rollout
from tests.support.render_synthetic import train_params

BENCH_OVERRIDES = (
    "bench.episodes_per_world=1", "bench.sweep_episodes_per_world=1", "bench.speed_limits=[2.0,4.0]",
    "bench.time_limit=3.0", "bench.max_test_samples=12", "bench.latency_calls=8",
)
"""One short episode per planner, a two-point speed sweep, 12 ablation samples, 8 calls per
planner to calibrate its fixed latency."""


def bench_params(*overrides: str):
    return train_params(*BENCH_OVERRIDES, "build_primitives.k=3", *overrides)


COLUMN = World(np.array([[10.0, 10.0, 0.5, 6.0]]), np.zeros((0, 6)), np.array([20.0, 20.0, 6.0]))
"""One column of radius 0.5 m at (10, 10), 6 m high, in a 20 × 20 × 6 m world."""
NEAR = [9.5 - 0.1, 10.0, 2.0]
"""A point 0.1 m from the column's surface (inside the planners' 0.25 m margin)."""
FAR = [5.0, 5.0, 2.0]


def make_rollout(position, reference, plan_time, action, latency, *, collided=False, min_clearance=1.0, coeffs=None, T=None):
    """A hand-made rollout logged every 0.1 s: positions (K, 3), references (K, 3), plan ticks (P,) with
    the loop's action and latency (ms) of each (reason '' where 'new', else 'x')."""
    K, P = len(position), len(plan_time)
    ok = np.array([a == "new" for a in action])
    return Rollout(time=np.arange(K) * 0.1, position=np.asarray(position, float), velocity=np.zeros((K, 3)),
                   quaternion=np.tile([0, 0, 0, 1.0], (K, 1)), reference=np.asarray(reference, float),
                   plan_time=np.asarray(plan_time, float), plan_latency_ms=np.asarray(latency, float),
                   plan_parts_ms={"network": np.asarray(latency, float)}, plan_objective=np.where(ok, 1.0, np.nan),
                   plan_ok=ok, plan_reason=["" if o else "x" for o in ok], plan_action=list(action),
                   plan_coeffs=np.zeros((P, 4, 6, 3)) if coeffs is None else coeffs,
                   plan_durations=np.ones((P, 4)) if T is None else T, world="w", planner="learned", seed=0,
                   start=np.zeros(3), goal=np.ones(3), reached=not collided, collided=collided, flight_time=0.1 * K,
                   min_clearance=min_clearance, end_reason="collision" if collided else "reached")
