"""Shared pieces of the sim tests: a fast configuration, a MINCO reference at 4 m/s, easy worlds."""

from __future__ import annotations

import numpy as np

from e2eplan.config import load_params
from e2eplan.geometry import World
from e2eplan.sim.planners.base import Trajectory
from e2eplan.traj import minco, poly


def params(*overrides: str):
    """The built-in defaults (no params.yaml) with overrides."""
    return load_params(preset=None, params_file=None, overrides=list(overrides), cwd=__import__("pathlib").Path("/nonexistent"))


def minco_reference(v_peak: float = 4.0) -> Trajectory:
    """A 4-piece minimum-jerk S-curve, rest to rest, time-scaled so that its peak speed is v_peak.

    With rest-to-rest boundaries the minimum-jerk trajectory through fixed waypoints is invariant
    under a uniform time scaling, so scaling T by α divides every speed by α exactly.
    """
    head = np.array([[2.0, 2.0, 1.5], [0, 0, 0], [0, 0, 0]])
    tail = np.array([[30.0, 6.0, 2.0], [0, 0, 0], [0, 0, 0]])
    q = np.array([[9.0, 5.0, 1.8], [16.0, 2.0, 2.2], [23.0, 5.0, 1.8]])
    T = np.array([3.0, 3.0, 3.0, 3.0])
    c = minco.coefficients(head, tail, q, T)
    v = np.linalg.norm(poly.sample_pieces(c, T, np.linspace(0, 1, 200), 1), axis=-1).max()
    T = T * v / v_peak
    return Trajectory(coeffs=minco.coefficients(head, tail, q, T), durations=T, t0=0.0)


def easy_world() -> World:
    """16 × 10 × 4 m with three thin columns away from the edges."""
    cols = np.array([[6.0, 4.0, 0.3, 4.0], [10.0, 6.5, 0.3, 4.0], [8.0, 2.0, 0.25, 4.0]])
    return World(cols, np.zeros((0, 6)), np.array([16.0, 10.0, 4.0]))


def model_cases():
    """The module tests/model/model_cases.py (its tiny untrained network)."""
    from tests.model import model_cases as mod

    return mod


def open_world(W: float = 9.0, L: float = 3.0, H: float = 4.0) -> World:
    """An empty W × L × H world; at L ≤ 2·record_experts.edge_offset the episode endpoints are centred
    on the short edges, W − 2·edge_offset apart (6 m by default)."""
    return World(np.zeros((0, 4)), np.zeros((0, 6)), np.array([W, L, H]))
