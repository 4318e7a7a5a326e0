"""Compiled (numba, single-threaded) kernel of the world signed distance.

Imported lazily by ``sdf.py`` so that importing the package does not load numba. The formulas
are the scalar form of ``formulas.column_sd`` / ``formulas.torus_sd``; the tests hold them equal.
Obstacle ids: 0..n-1 columns, n..n+m-1 rings, -1 ground, -2 ceiling, -3 none.
"""

from __future__ import annotations

import math

import numpy as np

from e2eplan.kernel import kernel


@kernel(fastmath=False)
def _column(x, y, z, col):
    dx = x - col[0]
    dy = y - col[1]
    rho = math.sqrt(dx * dx + dy * dy)
    d_r = rho - col[2]
    half = 0.5 * col[3]
    d_z = abs(z - half) - half
    m = d_r if d_r > d_z else d_z
    inside = m if m < 0.0 else 0.0
    er = d_r if d_r > 0.0 else 0.0
    ez = d_z if d_z > 0.0 else 0.0
    return inside + math.sqrt(er * er + ez * ez)


@kernel(fastmath=False)
def _ring(x, y, z, ring):
    # ring: cx, cy, cz, cos yaw, sin yaw, R, r
    qx = x - ring[0]
    qy = y - ring[1]
    qz = z - ring[2]
    a = ring[3] * qx + ring[4] * qy
    u = ring[3] * qy - ring[4] * qx
    s = math.sqrt(u * u + qz * qz) - ring[5]
    return math.sqrt(s * s + a * a) - ring[6]


@kernel()
def world_sdf(p, cols, rings, ceiling, use_planes, origin, cell, dims, cell_start, cell_items,
              out_d, out_i):
    """p (P, 3); cols (n, 4); rings (m, 7); grid: origin (3,), cell size, dims (3,) int64,
    CSR candidate lists cell_start (nx*ny*nz + 1,), cell_items; writes out_d (P,), out_i (P,)."""
    n = cols.shape[0]
    m = rings.shape[0]
    inv = 1.0 / cell
    nx, ny, nz = dims[0], dims[1], dims[2]
    for k in range(p.shape[0]):
        x, y, z = p[k, 0], p[k, 1], p[k, 2]
        best = np.inf
        bi = -3
        if use_planes:
            best = z
            bi = -1
            c = ceiling - z
            if c < best:
                best = c
                bi = -2
        fx = (x - origin[0]) * inv
        fy = (y - origin[1]) * inv
        fz = (z - origin[2]) * inv
        if fx >= 0.0 and fy >= 0.0 and fz >= 0.0 and fx <= nx and fy <= ny and fz <= nz:
            ix = min(int(fx), nx - 1)
            iy = min(int(fy), ny - 1)
            iz = min(int(fz), nz - 1)
            cid = (ix * ny + iy) * nz + iz
            for j in range(cell_start[cid], cell_start[cid + 1]):
                o = cell_items[j]
                if o < n:
                    d = _column(x, y, z, cols[o])
                else:
                    d = _ring(x, y, z, rings[o - n])
                if d < best:
                    best = d
                    bi = o
        else:
            for o in range(n):
                d = _column(x, y, z, cols[o])
                if d < best:
                    best = d
                    bi = o
            for o in range(m):
                d = _ring(x, y, z, rings[o])
                if d < best:
                    best = d
                    bi = n + o
        out_d[k] = best
        out_i[k] = bi


@kernel()
def _cell_distances(c, cols, rings, ceiling, use_planes, buf):
    n = cols.shape[0]
    best = np.inf
    if use_planes:
        best = min(c[2], ceiling - c[2])
    for o in range(n):
        buf[o] = _column(c[0], c[1], c[2], cols[o])
        if buf[o] < best:
            best = buf[o]
    for o in range(rings.shape[0]):
        buf[n + o] = _ring(c[0], c[1], c[2], rings[o])
        if buf[n + o] < best:
            best = buf[n + o]
    return best


@kernel()
def cell_candidates(centres, cols, rings, ceiling, use_planes, slack):
    """For each cell centre (C, 3), the obstacles whose distance there is <= min + slack.
    Returns CSR (start (C + 1,), items) in obstacle ids."""
    n_obs = cols.shape[0] + rings.shape[0]
    buf = np.empty(n_obs)
    start = np.zeros(centres.shape[0] + 1, dtype=np.int64)
    for k in range(centres.shape[0]):
        best = _cell_distances(centres[k], cols, rings, ceiling, use_planes, buf)
        cnt = 0
        for o in range(n_obs):
            if buf[o] <= best + slack:
                cnt += 1
        start[k + 1] = start[k] + cnt
    items = np.empty(start[-1], dtype=np.int32)
    for k in range(centres.shape[0]):
        best = _cell_distances(centres[k], cols, rings, ceiling, use_planes, buf)
        j = start[k]
        for o in range(n_obs):
            if buf[o] <= best + slack:
                items[j] = o
                j += 1
    return start, items


_EPS_PAR = 1e-12


@kernel()
def _roots(b_half, a, c):
    """Interval where a t^2 + 2 b_half t + c <= 0 (a > 0); (inf, -inf) when empty."""
    disc = b_half * b_half - a * c
    if disc < 0.0:
        return np.inf, -np.inf
    sq = math.sqrt(disc)
    q = -(b_half + sq) if b_half >= 0.0 else -(b_half - sq)
    r1 = q / a
    r2 = r1 if q == 0.0 else c / q
    return min(r1, r2), max(r1, r2)


@kernel()
def _slab1(o, d, lo, hi):
    if abs(d) < _EPS_PAR:
        if o >= lo and o <= hi:
            return -np.inf, np.inf
        return np.inf, -np.inf
    ta = (lo - o) / d
    tb = (hi - o) / d
    return min(ta, tb), max(ta, tb)


@kernel()
def _ray_column(ox, oy, oz, dx, dy, dz, col):
    px = ox - col[0]
    py = oy - col[1]
    a = dx * dx + dy * dy
    b = px * dx + py * dy
    c = px * px + py * py - col[2] * col[2]
    if a < _EPS_PAR:
        if c > 0.0:
            return np.inf
        t0, t1 = -np.inf, np.inf
    else:
        t0, t1 = _roots(b, a, c)
    z0, z1 = _slab1(oz, dz, 0.0, col[3])
    enter = max(t0, z0)
    leave = min(t1, z1)
    if enter <= leave and leave >= 0.0:
        return max(enter, 0.0)
    return np.inf


@kernel()
def cast_rays(o, d, cols, rings, ceiling, use_planes, max_dist, tol, max_steps, out):
    """Unit rays o, d (R, 3); cols (n, 4); rings (m, 7) (see world_sdf); writes out (R,)."""
    for k in range(o.shape[0]):
        ox, oy, oz = o[k, 0], o[k, 1], o[k, 2]
        dx, dy, dz = d[k, 0], d[k, 1], d[k, 2]
        best = max_dist
        if use_planes:
            if oz <= 0.0 or oz >= ceiling:
                out[k] = 0.0
                continue
            z0, z1 = _slab1(oz, dz, 0.0, ceiling)
            if z1 < best:
                best = z1
        for j in range(cols.shape[0]):
            t = _ray_column(ox, oy, oz, dx, dy, dz, cols[j])
            if t < best:
                best = t
        for j in range(rings.shape[0]):
            rg = rings[j]
            qx, qy, qz = ox - rg[0], oy - rg[1], oz - rg[2]
            bound = rg[5] + rg[6]
            b = qx * dx + qy * dy + qz * dz
            c = qx * qx + qy * qy + qz * qz - bound * bound
            s0, s1 = _roots(b, 1.0, c)
            if s0 > s1:
                continue
            a0 = qx * rg[3] + qy * rg[4]
            da = dx * rg[3] + dy * rg[4]
            x0, x1 = _slab1(a0, da, -rg[6], rg[6])
            enter = max(max(s0, x0), 0.0)
            leave = min(min(s1, x1), best)
            if enter > leave:
                continue
            t = enter
            decided = False
            for _ in range(max_steps):
                sd = _ring(ox + t * dx, oy + t * dy, oz + t * dz, rg)
                if sd < tol:
                    decided = True
                    if t < best:
                        best = t
                    break
                t += sd
                if t > leave:
                    decided = True
                    break
            if not decided and t < best:
                best = t
        out[k] = best
