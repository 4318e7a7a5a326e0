"""A* on small hand-made grids against Dijkstra (scipy), shortening and line traversal."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from e2eplan.expert.grid import OccupancyGrid
from e2eplan.expert.search import astar, rasterize, search_window, shorten_path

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


# ------------------------------------------------------------ the compiled A* against a plain reference


def _astar_reference(occ, start, goal, lo, hi):
    """A* as the kernel specifies it, in plain Python: one binary heap of (f, h, node) ordered by f then
    h, pairwise swaps, lazy deletion, the 26 moves in the order d0, d1, d2 ∈ (−1, 0, 1), the move rule
    per move (:func:`_move_ok` inside the window). → (path, cost in cells, expanded)."""
    w = [hi[k] - lo[k] + 1 for k in range(3)]
    flat = lambda c: ((c[0] - lo[0]) * w[1] + (c[1] - lo[1])) * w[2] + (c[2] - lo[2])  # noqa: E731
    cell = lambda i: (i // (w[1] * w[2]) + lo[0], (i // w[2]) % w[1] + lo[1], i % w[2] + lo[2])  # noqa: E731

    def octile(a):
        x, y, z = sorted((abs(int(a[k]) - int(goal[k])) for k in range(3)), reverse=True)
        return (np.sqrt(3.0) - np.sqrt(2.0)) * z + (np.sqrt(2.0) - 1.0) * y + 1.0 * x

    def less(i, j):
        return heap[i][0] < heap[j][0] or (heap[i][0] == heap[j][0] and heap[i][1] < heap[j][1])

    inside = all(lo[k] <= start[k] <= hi[k] and lo[k] <= goal[k] <= hi[k] for k in range(3))
    if not inside or occ[tuple(start)] or occ[tuple(goal)]:
        return np.zeros((0, 3), np.int64), np.inf, 0
    window = np.ones_like(occ)
    window[lo[0]:hi[0] + 1, lo[1]:hi[1] + 1, lo[2]:hi[2] + 1] = occ[lo[0]:hi[0] + 1, lo[1]:hi[1] + 1, lo[2]:hi[2] + 1]
    s, t = flat(start), flat(goal)
    g, parent, closed = {s: 0.0}, {}, set()
    heap = [(octile(start), octile(start), s)]
    expanded = 0
    while heap:
        node = heap[0][2]
        last = heap.pop()
        if heap:
            heap[0] = last
            i = 0
            while True:
                m, l, r = i, 2 * i + 1, 2 * i + 2
                if l < len(heap) and less(l, m):
                    m = l
                if r < len(heap) and less(r, m):
                    m = r
                if m == i:
                    break
                heap[i], heap[m] = heap[m], heap[i]
                i = m
        if node in closed:
            continue
        closed.add(node)
        expanded += 1
        if node == t:
            break
        a = cell(node)
        for d in itertools.product((-1, 0, 1), repeat=3):
            if d == (0, 0, 0) or not _move_ok(window, a, d):
                continue
            b = tuple(np.add(a, d))
            nb = flat(b)
            if nb in closed:
                continue
            cand = g[node] + (1.0, np.sqrt(2.0), np.sqrt(3.0))[sum(map(abs, d)) - 1]
            if cand < g.get(nb, np.inf):
                g[nb], parent[nb] = cand, node
                h = octile(b)
                heap.append((cand + h, h, nb))
                i = len(heap) - 1
                while i > 0 and less(i, (i - 1) // 2):
                    heap[i], heap[(i - 1) // 2] = heap[(i - 1) // 2], heap[i]
                    i = (i - 1) // 2
    if t not in closed:
        return np.zeros((0, 3), np.int64), np.inf, expanded
    path = [t]
    while path[-1] != s:
        path.append(parent[path[-1]])
    return np.array([cell(i) for i in path[::-1]], np.int64), g[t], expanded


def test_astar_gives_the_reference_path_on_random_grids():
    """Same path, cost and expanded count as the plain reference, bit for bit (ties included: open
    grids have many shortest paths), in windows and on the whole grid."""
    rng = np.random.default_rng(20)
    for case in range(150):
        shape = tuple(rng.integers(3, 11, 3))
        occ = rng.random(shape) < rng.choice([0.0, 0.1, 0.25, 0.4])
        free = np.argwhere(~occ)
        if len(free) < 2:
            continue
        start, goal = free[rng.choice(len(free), 2, replace=False)]
        lo, hi = np.zeros(3, np.int64), np.array(shape, np.int64) - 1
        if case % 3 == 0:
            lo = np.minimum(start, goal) - rng.integers(0, 2, 3)
            hi = np.maximum(start, goal) + rng.integers(0, 2, 3)
            lo, hi = np.maximum(lo, 0), np.minimum(hi, np.array(shape) - 1)
        res = astar(occ, start, goal, lo, hi)
        path, cost, expanded = _astar_reference(occ, start, goal, lo, hi)
        assert np.array_equal(res.path, path) and res.expanded == expanded, case
        assert res.cost == cost or (np.isinf(cost) and np.isinf(res.cost))


def test_move_allowed_is_the_move_rule_in_a_window():
    from e2eplan.expert._kernels import move_allowed

    rng = np.random.default_rng(21)
    for _ in range(60):
        occ = rng.random((5, 5, 4)) < 0.3
        lo, hi = rng.integers(0, 2, 3), np.array([4, 4, 3]) - rng.integers(0, 2, 3)
        window = np.ones_like(occ)
        window[lo[0]:hi[0] + 1, lo[1]:hi[1] + 1, lo[2]:hi[2] + 1] = occ[lo[0]:hi[0] + 1, lo[1]:hi[1] + 1, lo[2]:hi[2] + 1]
        a = rng.integers(lo, hi + 1)
        for d in OFFSETS:
            assert move_allowed(occ, *a, *d, lo, hi) == _move_ok(window, a, d), (a, d)
