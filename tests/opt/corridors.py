"""Corridor problems for the optimizer tests: known-feasible ones are built around a slow
reference trajectory, so a solution inside the cubes and the limits exists."""

import numpy as np

from e2eplan.traj import minco, poly


def feasible_corridor(seed, n_pieces=4, lam=5, half=0.5, boxes=False, overlap=0.2):
    """→ head, tail (3, 3), centers (Nλ, 3), half (Nλ,) or (Nλ, 3), reference coeffs, T.

    ``seed`` is an int or a ``numpy.random.Generator`` (drawn from in place, for a sequence).
    Consecutive cubes overlap by at least ``overlap``·half along every axis (both grown by half
    the shortfall where the random draw left them apart), so a trajectory can pass from one to
    the next without leaving their union, and the reference stays inside every cube.
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    goal = np.array([rng.uniform(5.0, 9.0), rng.uniform(-3.0, 3.0), rng.uniform(-1.0, 1.0)])
    head = np.zeros((3, 3))
    head[1] = rng.normal(scale=0.7, size=3)
    tail = np.zeros((3, 3))
    tail[0] = goal
    s = np.arange(1, n_pieces) / n_pieces
    bend = rng.normal(scale=1.0, size=3) * np.array([0.3, 1.0, 0.3])
    q = s[:, None] * goal + np.sin(np.pi * s)[:, None] * bend
    T = np.full(n_pieces, np.linalg.norm(goal) / 1.5 / n_pieces)
    ref = minco.coefficients(head, tail, q, T)
    pts = poly.sample_pieces(ref, T, poly.piece_fractions(lam)).reshape(-1, 3)
    M = n_pieces * lam
    if boxes:
        h = rng.uniform(0.6, 1.2, size=(M, 3)) * half
        centers = pts + rng.uniform(-0.4, 0.4, size=(M, 3)) * h
    else:
        h = np.full(M, half)
        centers = pts + rng.uniform(-0.4, 0.4, size=(M, 3)) * half
    centers[-1] = goal
    h = np.array(h, dtype=float)
    hh = h if boxes else h[:, None]
    for k in range(M - 1):
        short = np.abs(centers[k + 1] - centers[k]) + overlap * half - (hh[k] + hh[k + 1])
        grow = 0.5 * np.maximum(short if boxes else short.max(), 0.0)
        hh[k] += grow
        hh[k + 1] += grow
    return head, tail, centers, h, ref, T
