"""The one voxel traversal (3-D DDA) of the expert and the classical map against a plain reference."""

import math

import numpy as np
import pytest

from e2eplan.geometry.voxel_walk import axis_setup, traverse, voxel_of, walk_step


def _walk_reference(a, b, origin, res, lower_first, steps):
    """The voxels from a's (``steps`` steps) of the segment a → b, in plain Python: per axis the t of
    the next boundary and between two; step the axis whose boundary comes first, a tie to the lower
    axis (``lower_first``) or to the higher one."""
    i = [math.floor((a[k] - origin[k]) / res) for k in range(3)]
    step, t, dt = [0] * 3, [math.inf] * 3, [math.inf] * 3
    for k in range(3):
        d = b[k] - a[k]
        if d > 0:
            step[k], t[k], dt[k] = 1, ((i[k] + 1) * res + origin[k] - a[k]) / d, res / d
        elif d < 0:
            step[k], t[k], dt[k] = -1, (i[k] * res + origin[k] - a[k]) / d, -res / d
    out = [tuple(i)]
    for _ in range(steps):
        first = min(t)
        ks = [k for k in range(3) if t[k] == first]
        k = ks[0] if lower_first else ks[-1]
        i[k] += step[k]
        t[k] += dt[k]
        out.append(tuple(i))
    return out


def _walk_compiled(a, b, origin, res, lower_first, steps):
    ix, iy, iz = voxel_of(a[0], a[1], a[2], origin[0], origin[1], origin[2], res)
    sx, tx, dx = axis_setup(a[0], b[0], origin[0], res, ix)
    sy, ty, dy = axis_setup(a[1], b[1], origin[1], res, iy)
    sz, tz, dz = axis_setup(a[2], b[2], origin[2], res, iz)
    out = [(ix, iy, iz)]
    for _ in range(steps):
        ix, iy, iz, tx, ty, tz = walk_step(ix, iy, iz, tx, ty, tz, sx, sy, sz, dx, dy, dz, lower_first)
        out.append((ix, iy, iz))
    return out


@pytest.mark.parametrize("lower_first", [True, False])
def test_walk_equals_the_reference_on_random_and_tied_segments(lower_first):
    rng = np.random.default_rng(3)
    origin = np.array([0.0, -1.0, 0.5])
    for case in range(400):
        res = 0.15 if case % 2 else 1.0
        if case % 4 < 2:  # generic segments: ties have measure zero
            a = rng.uniform(-3.0, 3.0, 3)
            b = a + rng.uniform(-2.0, 2.0, 3)
        else:  # between voxel centres: through edges and corners, ties at every diagonal step
            ca = rng.integers(-6, 6, 3)
            cb = ca + rng.integers(-4, 5) * rng.choice([-1, 0, 1], 3) + (case % 8 == 3) * rng.integers(-2, 3, 3)
            a, b = origin + (ca + 0.5) * res, origin + (cb + 0.5) * res
        steps = int(np.abs(np.floor((b - origin) / res) - np.floor((a - origin) / res)).sum())
        ref = _walk_reference(a, b, origin, res, lower_first, steps)
        assert _walk_compiled(a, b, origin, res, lower_first, steps) == ref, (a, b, res)


def test_ties_go_to_the_lower_or_the_higher_axis():
    a, b = np.array([0.5, 0.5, 0.5]), np.array([2.5, 2.5, 0.5])  # through the edges between x and y
    low = _walk_compiled(a, b, np.zeros(3), 1.0, True, 4)
    high = _walk_compiled(a, b, np.zeros(3), 1.0, False, 4)
    assert low == [(0, 0, 0), (1, 0, 0), (1, 1, 0), (2, 1, 0), (2, 2, 0)]
    assert high == [(0, 0, 0), (0, 1, 0), (1, 1, 0), (1, 2, 0), (2, 2, 0)]
    corner = _walk_compiled(a, np.array([1.5, 1.5, 1.5]), np.zeros(3), 1.0, False, 3)
    assert corner == [(0, 0, 0), (0, 0, 1), (0, 1, 1), (1, 1, 1)]


def test_traverse_is_the_walk_between_cell_centres():
    rng = np.random.default_rng(4)
    for _ in range(300):
        a = rng.integers(-20, 20, 3)
        b = a + rng.integers(-7, 8, 3) * (rng.random(3) < 0.7)
        n = int(np.abs(b - a).sum())
        out = np.full((n + 1, 3), -99, np.int64)
        assert traverse(a, b, out) == n + 1
        cells = [tuple(c) for c in out]
        assert cells == _walk_reference(a + 0.5, b + 0.5, np.zeros(3), 1.0, True, n)
        assert cells[0] == tuple(a) and cells[-1] == tuple(b)
        assert np.all(np.abs(np.diff(out, axis=0)).sum(1) == 1)  # face-connected
