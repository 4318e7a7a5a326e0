"""A* on small hand-made grids against Dijkstra (scipy), shortening and line traversal."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from e2eplan.expert.search import astar, rasterize, search_window, shorten_path
from e2eplan.expert.grid import OccupancyGrid

OFFSETS = [d for d in itertools.product((-1, 0, 1), repeat=3) if d != (0, 0, 0)]


def _move_ok(occ, a, d):
    """Reference of the move rule: target inside, every cell of the move's bounding box free."""
    b = np.add(a, d)
    if np.any(b < 0) or np.any(b >= occ.shape):
        return False
    for e in itertools.product(*[(0, di) if di else (0,) for di in d]):
        c = np.add(a, e)
        if occ[tuple(c)]:
            return False
    return True


def _dijkstra_cost(occ, start, goal):
    shape = occ.shape
    idx = np.arange(occ.size).reshape(shape)
    rows, cols, w = [], [], []
    for a in itertools.product(*[range(n) for n in shape]):
        if occ[a]:
            continue
        for d in OFFSETS:
            if _move_ok(occ, a, d):
                rows.append(idx[a])
                cols.append(idx[tuple(np.add(a, d))])
                w.append(np.sqrt(np.sum(np.abs(d))))
    g = coo_matrix((w, (rows, cols)), shape=(occ.size, occ.size)).tocsr()
    dist = dijkstra(g, indices=idx[tuple(start)])
    return dist[idx[tuple(goal)]]


def _check_path(occ, path, start, goal):
    assert np.array_equal(path[0], start) and np.array_equal(path[-1], goal)
    for a, b in zip(path[:-1], path[1:]):
        d = b - a
        assert np.max(np.abs(d)) == 1
        assert _move_ok(occ, a, d)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), density=st.floats(0.0, 0.45))
def test_astar_matches_dijkstra(seed, density):
    rng = np.random.default_rng(seed)
    occ = rng.random((7, 6, 4)) < density
    free = np.argwhere(~occ)
    if len(free) < 2:
        return
    start, goal = free[rng.choice(len(free), 2, replace=False)]
    ref = _dijkstra_cost(occ, start, goal)
    res = astar(occ, start, goal)
    if np.isinf(ref):
        assert not res.found and np.isinf(res.cost)
    else:
        assert res.found
        _check_path(occ, res.path, start, goal)
        steps = np.sqrt(np.abs(np.diff(res.path, axis=0)).sum(1))
        assert res.cost == pytest.approx(steps.sum())
        assert res.cost == pytest.approx(ref, rel=1e-12)


def test_astar_hand_made_wall_forces_detour():
    occ = np.zeros((9, 9, 1), bool)
    occ[4, 0:8, 0] = True  # a wall with a gap at y = 8
    res = astar(occ, np.array([0, 0, 0]), np.array([8, 0, 0]), resolution=0.5)
    assert res.found
    _check_path(occ, res.path, [0, 0, 0], [8, 0, 0])
    assert np.any(res.path[:, 1] == 8)  # through the gap
    assert res.cost == pytest.approx(0.5 * _dijkstra_cost(occ, [0, 0, 0], [8, 0, 0]))


def test_astar_no_corner_cutting():
    occ = np.zeros((2, 2, 1), bool)
    occ[1, 0, 0] = True
    # diagonal (0,0) -> (1,1) touches the occupied (1,0): must go around, which is impossible here
    # except via (0,1): two straight moves
    res = astar(occ, np.array([0, 0, 0]), np.array([1, 1, 0]))
    assert res.path.tolist() == [[0, 0, 0], [0, 1, 0], [1, 1, 0]]
    assert res.cost == pytest.approx(2.0)


def test_astar_no_path_and_blocked_ends():
    occ = np.zeros((6, 6, 3), bool)
    occ[3] = True
    assert not astar(occ, np.array([0, 0, 0]), np.array([5, 5, 2])).found
    assert not astar(occ, np.array([3, 0, 0]), np.array([5, 5, 2])).found  # start occupied


def test_window_confines_the_search():
    occ = np.zeros((10, 10, 2), bool)
    occ[5, 0:9, :] = True  # gap at y = 9
    full = astar(occ, np.array([0, 0, 0]), np.array([9, 0, 0]))
    assert full.found
    g = OccupancyGrid(occ=occ, resolution=1.0, threshold=0.0, origin=np.zeros(3))
    lo, hi = search_window(g, np.array([0, 0, 0]), np.array([9, 0, 0]), margin=3.0)
    assert hi[1] == 3 and lo[2] == 0 and hi[2] == 1
    assert not astar(occ, np.array([0, 0, 0]), np.array([9, 0, 0]), lo, hi).found


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_shortening_keeps_line_of_sight(seed):
    rng = np.random.default_rng(seed)
    occ = rng.random((12, 12, 3)) < 0.2
    free = np.argwhere(~occ)
    start, goal = free[rng.choice(len(free), 2, replace=False)]
    res = astar(occ, start, goal)
    if not res.found:
        return
    keep = shorten_path(occ, res.path)
    assert keep[0] == 0 and keep[-1] == len(res.path) - 1 and np.all(np.diff(keep) > 0)
    chain, segment = rasterize(res.path[keep])
    # face-connected, free, from start to goal, segment ids non-decreasing
    assert np.all(np.abs(np.diff(chain, axis=0)).sum(1) == 1)
    assert not np.any(occ[chain[:, 0], chain[:, 1], chain[:, 2]])
    assert np.array_equal(chain[0], start) and np.array_equal(chain[-1], goal)
    assert np.all(np.diff(segment) >= 0)
    assert len(keep) <= len(res.path)


def test_shortening_straightens_an_open_path():
    occ = np.zeros((10, 10, 1), bool)
    path = np.array([[0, 0, 0], [1, 1, 0], [2, 1, 0], [3, 2, 0], [4, 2, 0], [5, 3, 0]])
    assert shorten_path(occ, path).tolist() == [0, 5]
    occ[2, 1, 0] = False
    occ[3, 1, 0] = True  # blocks the straight line (0,0)→(5,3) at x = 3
    keep = shorten_path(occ, path)
    assert keep[0] == 0 and keep[-1] == 5 and len(keep) > 2
