"""Compiled (numba, single-threaded) kernels of the expert: A* search, line of sight, box growth.

Imported lazily by ``search.py`` and ``corridor.py`` (importing the package loads no numba).
Cells are integer triples (i, j, k) of a boolean occupancy array ``occ`` (nx, ny, nz), True
where occupied. Moves are 26-connected without corner cutting: a move from a to a + d is
allowed only when every cell of the bounding box of {a, a + d} is free, so the two cells of any
move span a free box (the corridor's seed). The rule is written once, as masks over the 3 × 3 × 3
neighbourhood (:func:`move_boxes`, :func:`neighbourhood_blocked`): A* reads a node's neighbourhood
once and tests its 26 moves against the masks; :func:`move_allowed` is the same rule for one move.
The face-connected line walk (:func:`traverse`) is :mod:`e2eplan.geometry.voxel_walk`'s.
"""

from __future__ import annotations

import math

import numpy as np

from e2eplan.geometry.voxel_walk import traverse
from e2eplan.kernel import kernel

SQRT2 = math.sqrt(2.0)
SQRT3 = math.sqrt(3.0)


@kernel(inline="always")
def octile(a0, a1, a2, b0, b1, b2):
    """Length of the shortest 26-connected path between two cells in empty space (cell units)."""
    d0 = abs(a0 - b0)
    d1 = abs(a1 - b1)
    d2 = abs(a2 - b2)
    # sort descending: x >= y >= z
    x, y, z = d0, d1, d2
    if x < y:
        x, y = y, x
    if y < z:
        y, z = z, y
    if x < y:
        x, y = y, x
    return (SQRT3 - SQRT2) * z + (SQRT2 - 1.0) * y + 1.0 * x


@kernel(inline="always")
def _bit(e0, e1, e2):
    """Bit of the offset e ∈ {−1, 0, 1}³ in a 3 × 3 × 3 neighbourhood mask (0 … 26)."""
    return (e0 + 1) * 9 + (e1 + 1) * 3 + (e2 + 1)


@kernel()
def move_boxes():
    """The move rule as masks: (27,) int64, at bit(d) the bits of every cell of the bounding box of
    {0, d} (the cells a move a → a + d needs free); bit(0, 0, 0) holds the cell itself."""
    out = np.zeros(27, np.int64)
    for d0 in range(-1, 2):
        for d1 in range(-1, 2):
            for d2 in range(-1, 2):
                m = 0
                for e0 in range(0, abs(d0) + 1):
                    for e1 in range(0, abs(d1) + 1):
                        for e2 in range(0, abs(d2) + 1):
                            m |= 1 << _bit(e0 * d0, e1 * d1, e2 * d2)
                out[_bit(d0, d1, d2)] = m
    return out


@kernel(inline="always")
def neighbourhood_blocked(occ, a0, a1, a2, lo, hi):
    """Mask (bits :func:`_bit`) of the cells a + e, e ∈ {−1, 0, 1}³, occupied or outside the window [lo, hi]."""
    m = 0
    for e0 in range(-1, 2):
        b0 = a0 + e0
        out0 = b0 < lo[0] or b0 > hi[0]
        for e1 in range(-1, 2):
            b1 = a1 + e1
            out1 = out0 or b1 < lo[1] or b1 > hi[1]
            for e2 in range(-1, 2):
                b2 = a2 + e2
                if out1 or b2 < lo[2] or b2 > hi[2] or occ[b0, b1, b2]:
                    m |= 1 << _bit(e0, e1, e2)
    return m


@kernel()
def move_allowed(occ, a0, a1, a2, d0, d1, d2, lo, hi):
    """Whether the move a → a + d stays in the window [lo, hi] and its bounding box is free (the
    box holds a + d, so a box cell outside the window means a target outside it)."""
    return (neighbourhood_blocked(occ, a0, a1, a2, lo, hi) & move_boxes()[_bit(d0, d1, d2)]) == 0


@kernel(inline="always")
def _before(f0, h0, f1, h1):
    """The open list's order: smaller f first, ties to the smaller h (the deeper node)."""
    return f0 < f1 or (f0 == f1 and h0 < h1)


@kernel(inline="always")
def _heap_set(hf, hh, hn, i, f, h, node):
    hf[i] = f
    hh[i] = h
    hn[i] = node


@kernel(inline="always")
def _heap_move(hf, hh, hn, src, dst):
    _heap_set(hf, hh, hn, dst, hf[src], hh[src], hn[src])


@kernel(inline="always")
def _heap_pop(hf, hh, hn, size):
    """Remove the root of the binary heap (hf, hh, hn)[:size] (size ≥ 1) and sift the last entry
    down from the root (a hole moved down, the same final order as pairwise swaps) → its node."""
    node = hn[0]
    size -= 1
    if size > 0:
        xf, xh, xn = hf[size], hh[size], hn[size]
        i = 0
        while True:
            m = 2 * i + 1
            if m >= size:
                break
            if m + 1 < size and _before(hf[m + 1], hh[m + 1], hf[m], hh[m]):
                m += 1
            if not _before(hf[m], hh[m], xf, xh):
                break
            _heap_move(hf, hh, hn, m, i)
            i = m
        _heap_set(hf, hh, hn, i, xf, xh, xn)
    return node


@kernel(inline="always")
def _heap_push(hf, hh, hn, size, f, h, node):
    """Add (f, h, node) at index ``size`` (capacity > size) and sift it up (a hole moved up)."""
    i = size
    while i > 0:
        p = (i - 1) // 2
        if not _before(f, h, hf[p], hh[p]):
            break
        _heap_move(hf, hh, hn, p, i)
        i = p
    _heap_set(hf, hh, hn, i, f, h, node)


@kernel()
def astar(occ, start, goal, lo, hi):
    """Shortest 26-connected path from cell ``start`` to ``goal`` inside the window [lo, hi].

    One binary heap (f, h, node) with lazy deletion (a node re-pushed when its g improves, stale
    entries skipped when popped); the move rule by neighbourhood mask, read once per expanded node.

    occ (nx, ny, nz) bool; start, goal, lo, hi (3,) int64 (the window inclusive). Edge costs
    1, √2, √3 (cell units), heuristic: the octile distance (consistent, so the result is
    optimal); ties of f go to the smaller h (the deeper node). Returns (path (K, 3) int64 from
    start to goal, empty when none; cost in cells; expanded nodes).
    """
    w0 = hi[0] - lo[0] + 1
    w1 = hi[1] - lo[1] + 1
    w2 = hi[2] - lo[2] + 1
    n = w0 * w1 * w2
    g = np.full(n, np.inf)
    parent = np.full(n, -1, np.int64)
    closed = np.zeros(n, np.bool_)
    cap = 1024
    hf = np.empty(cap)
    hh = np.empty(cap)
    hn = np.empty(cap, np.int64)
    size = 0
    empty = np.zeros((0, 3), np.int64)
    for k in range(3):
        if start[k] < lo[k] or start[k] > hi[k] or goal[k] < lo[k] or goal[k] > hi[k]:
            return empty, np.inf, 0
    if occ[start[0], start[1], start[2]] or occ[goal[0], goal[1], goal[2]]:
        return empty, np.inf, 0
    s = ((start[0] - lo[0]) * w1 + (start[1] - lo[1])) * w2 + (start[2] - lo[2])
    t = ((goal[0] - lo[0]) * w1 + (goal[1] - lo[1])) * w2 + (goal[2] - lo[2])
    g[s] = 0.0
    h0 = octile(start[0], start[1], start[2], goal[0], goal[1], goal[2])
    hf[0] = h0
    hh[0] = h0
    hn[0] = s
    size = 1
    expanded = 0
    boxes = move_boxes()
    while size > 0:
        node = _heap_pop(hf, hh, hn, size)
        size -= 1
        if closed[node]:
            continue
        closed[node] = True
        expanded += 1
        if node == t:
            break
        a2 = node % w2 + lo[2]
        a1 = (node // w2) % w1 + lo[1]
        a0 = node // (w1 * w2) + lo[0]
        gn = g[node]
        blocked = neighbourhood_blocked(occ, a0, a1, a2, lo, hi)
        for d0 in range(-1, 2):
            for d1 in range(-1, 2):
                for d2 in range(-1, 2):
                    if d0 == 0 and d1 == 0 and d2 == 0:
                        continue
                    if blocked & boxes[_bit(d0, d1, d2)]:  # the move rule (move_allowed)
                        continue
                    b0, b1, b2 = a0 + d0, a1 + d1, a2 + d2
                    nb = ((b0 - lo[0]) * w1 + (b1 - lo[1])) * w2 + (b2 - lo[2])
                    if closed[nb]:
                        continue
                    nz = abs(d0) + abs(d1) + abs(d2)
                    step = 1.0 if nz == 1 else (SQRT2 if nz == 2 else SQRT3)
                    cand = gn + step
                    if cand < g[nb]:
                        g[nb] = cand
                        parent[nb] = node
                        hb = octile(b0, b1, b2, goal[0], goal[1], goal[2])
                        if size == cap:
                            cap *= 2
                            nf = np.empty(cap)
                            nh = np.empty(cap)
                            nn = np.empty(cap, np.int64)
                            nf[:size] = hf[:size]
                            nh[:size] = hh[:size]
                            nn[:size] = hn[:size]
                            hf, hh, hn = nf, nh, nn
                        _heap_push(hf, hh, hn, size, cand + hb, hb, nb)
                        size += 1
    if not closed[t]:
        return empty, np.inf, expanded
    count = 1
    node = t
    while node != s:
        node = parent[node]
        count += 1
    path = np.empty((count, 3), np.int64)
    node = t
    for k in range(count - 1, -1, -1):
        path[k, 2] = node % w2 + lo[2]
        path[k, 1] = (node // w2) % w1 + lo[1]
        path[k, 0] = node // (w1 * w2) + lo[0]
        node = parent[node]
    return path, g[t], expanded


@kernel()
def line_free(occ, a, b, buf):
    """Whether every cell :func:`traverse` visits from a to b is free (buf: scratch)."""
    n = traverse(a, b, buf)
    for i in range(n):
        if occ[buf[i, 0], buf[i, 1], buf[i, 2]]:
            return False
    return True


@kernel()
def shorten(occ, path):
    """Greedy line-of-sight shortening of a cell path (K, 3): from each kept vertex jump to the
    furthest later vertex in sight (stopping at the first one out of sight). → indices (V,)
    into ``path`` (first 0, last K − 1); consecutive raw cells are always in sight."""
    K = path.shape[0]
    keep = np.empty(K, np.int64)
    keep[0] = 0
    count = 1
    if K == 1:
        return keep[:1]
    span = 0
    for k in range(3):
        span = max(span, path[:, k].max() - path[:, k].min())
    buf = np.empty((3 * span + 4, 3), np.int64)
    i = 0
    while i < K - 1:
        j = i + 1
        while j + 1 < K and line_free(occ, path[i], path[j + 1], buf):
            j += 1
        keep[count] = j
        count += 1
        i = j
    return keep[:count]


@kernel()
def _slab_free(occ, lo, hi, axis, index):
    """Whether the slab of the box [lo, hi] at ``index`` along ``axis`` is free."""
    a0, b0 = lo[0], hi[0]
    a1, b1 = lo[1], hi[1]
    a2, b2 = lo[2], hi[2]
    if axis == 0:
        a0 = index
        b0 = index
    elif axis == 1:
        a1 = index
        b1 = index
    else:
        a2 = index
        b2 = index
    for i in range(a0, b0 + 1):
        for j in range(a1, b1 + 1):
            for k in range(a2, b2 + 1):
                if occ[i, j, k]:
                    return False
    return True


@kernel()
def grow_box(occ, lo, hi, max_cells):
    """Grow the free box [lo, hi] (inclusive cells, modified in place) one layer at a time in the
    order +x, −x, +y, −y, +z, −z while the new layer is free, inside the grid and the box keeps
    at most ``max_cells`` (3,) cells per axis. The seed box must be free."""
    shape = occ.shape
    active = np.ones(6, np.bool_)
    while True:
        grown = False
        for d in range(6):
            if not active[d]:
                continue
            axis = d // 2
            if hi[axis] - lo[axis] + 1 >= max_cells[axis]:
                active[d] = False
                continue
            if d % 2 == 0:
                idx = hi[axis] + 1
                if idx >= shape[axis] or not _slab_free(occ, lo, hi, axis, idx):
                    active[d] = False
                    continue
                hi[axis] = idx
            else:
                idx = lo[axis] - 1
                if idx < 0 or not _slab_free(occ, lo, hi, axis, idx):
                    active[d] = False
                    continue
                lo[axis] = idx
            grown = True
        if not grown:
            break


@kernel()
def box_chain(occ, chain, max_cells):
    """Boxes along a face- or move-connected chain of free cells (M, 3).

    Box b is seeded with the bounding box of chain cells k_b and k_b + 1 (free by the move
    rule), grown by :func:`grow_box`, and covers the contiguous chain cells k_b … m_b inside it;
    the next box starts at k_{b+1} = m_b, so consecutive boxes share at least that cell.
    Returns lo (B, 3), hi (B, 3) inclusive cell bounds and first (B,), last (B,) chain indices.
    """
    M = chain.shape[0]
    lo_out = np.empty((M, 3), np.int64)
    hi_out = np.empty((M, 3), np.int64)
    first = np.empty(M, np.int64)
    last = np.empty(M, np.int64)
    nb = 0
    k = 0
    lo = np.empty(3, np.int64)
    hi = np.empty(3, np.int64)
    while True:
        nxt = k + 1 if k + 1 < M else k
        for a in range(3):
            lo[a] = min(chain[k, a], chain[nxt, a])
            hi[a] = max(chain[k, a], chain[nxt, a])
        grow_box(occ, lo, hi, max_cells)
        m = nxt
        while m + 1 < M:
            c = chain[m + 1]
            if (lo[0] <= c[0] <= hi[0]) and (lo[1] <= c[1] <= hi[1]) and (lo[2] <= c[2] <= hi[2]):
                m += 1
            else:
                break
        lo_out[nb] = lo
        hi_out[nb] = hi
        first[nb] = k
        last[nb] = m
        nb += 1
        if m >= M - 1:
            break
        k = m
    return lo_out[:nb].copy(), hi_out[:nb].copy(), first[:nb].copy(), last[:nb].copy()
