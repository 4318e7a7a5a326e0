"""Compiled fast path of the depth gate (:mod:`e2eplan.model.gate`): numba kernels and their driver.

Scalar twins of the gate's numpy formulas, written in the same order of floating-point
operations (no fastmath, so no reassociation and no fused multiply-adds), so that every table,
sample time, position, status and verdict is bit-identical to the numpy path; the tests
(tests/model/test_gate_compiled.py) hold them equal. Where numpy's own order is not a plain
loop it is copied: a row sum of durations is numpy's pairwise summation (:func:`_pairwise_sum`),
``einsum`` over the rotation accumulates j = 0, 1, 2 in turn (but (0 + 2) + 1 when it has one
sample only), and a NaN cast to int64 is INT64_MIN (x86, what numpy's cast gives).

Self-contained on purpose: the kernels import nothing of the package and take every constant
(camera, settings, status codes) as an argument, so numba's on-disk cache (``cache=True``, keyed
on this file) is never stale. Imported lazily by the gate: numba loads, and the kernels compile
or load from the cache, on the first compiled call, never at import. Two numba lessons kept here:
the per-sample helpers take scalars only (an array argument, even of an inlined helper, costs
reference counting per sample: 2.4x slower), and no kernel recurses (a recursive one crashed
when loaded from the cache).

One call each: :func:`build_tables` (sanitise the depth image and fill the stack of sparse
min-tables), :func:`check_kernel` (validate, sample times, positions in the optical frame,
per-sample status in the newest frame, verdict per candidate), :func:`verdict_kernel` (the
verdict again, after older frames resolved samples in numpy), :func:`status_kernel` (points →
status). :class:`FastGate` owns the buffers (grown on demand, never per call).
"""

from __future__ import annotations

import math

import numpy as np

from e2eplan.kernel import kernel

# prm (float64) slots
RADIUS, NEAR, FAR, FX, FY, CX, CY, U_LO, U_HI, V_LO, V_HI, DT, HORIZON, UNKNOWN_RANGE, SELF_RADIUS, MAX_SAMPLES = range(16)
N_PRM = 16
# iprm (int64) slots
WIDTH, HEIGHT, C_FREE, C_UNKNOWN, C_BLOCKED, C_PARTIAL, PARTIAL_VIEW = range(7)
N_IPRM = 7
# check_kernel's codes (>= 0: fine)
BAD_TRAJECTORY, BAD_POSE, BAD_T_FROM, TOO_MANY, NEED_ROOM, TOO_MANY_PIECES = -1, -2, -3, -4, -5, -6
MAX_PIECES = 128
"""Longest trajectories (pieces) the compiled check takes (numpy's pairwise sum recurses beyond)."""

_INT64_MIN = np.int64(-9223372036854775808)


@kernel()
def build_tables(depth, near, far, plan, T):
    """depth (H, W) float → T[0] = the camera's sanitised float32 image (non-finite or ≤ 0 → far,
    then clipped to [near, far]), then each plan row (table, source, along rows?, shift, rows,
    cols): T[table, :rows, :cols] = min of T[source] and T[source] shifted by ``shift``."""
    H, W = depth.shape
    near32, far32 = np.float32(near), np.float32(far)
    T0 = T[0]
    for i in range(H):
        src = depth[i]
        dst = T0[i]
        for j in range(W):
            v = np.float32(src[j])
            if not np.isfinite(v) or v <= np.float32(0.0):
                v = far32
            if v < near32:
                v = near32
            if v > far32:
                v = far32
            dst[j] = v
    for row in range(plan.shape[0]):
        ti, si, along_rows, s, hv, wv = plan[row, 0], plan[row, 1], plan[row, 2], plan[row, 3], plan[row, 4], plan[row, 5]
        S, D = T[si], T[ti]
        for i in range(hv):
            a = S[i]
            b = S[i + s] if along_rows else S[i, s:]
            d = D[i]
            for j in range(wv):
                x, y = a[j], b[j]
                d[j] = x if x <= y else y
    return T


@kernel()
def _pixel(e, size, offset):
    """One footprint edge: e (scaled) + offset clipped to [0, size + 1], truncated, minus 1."""
    e = e + offset
    if e < 0.0:
        e = 0.0
    elif e > size + 1.0:
        e = size + 1.0
    if e != e:
        return _INT64_MIN - np.int64(1)
    return np.int64(e) - np.int64(1)


@kernel()
def _edges(c, zs, a, r, scale, size, off_lo, off_hi):
    """The footprint's first and last pixel along one image axis (c: x or y, scale = f / a) → (lo, hi) int64."""
    half = math.sqrt(c * c + a) * r
    mid = c * zs
    return _pixel((mid - half) * scale, size, off_lo), _pixel((mid + half) * scale, size, off_hi)


@kernel()
def _rule(x, y, z, dmin, projectable, u0, u1, v0, v1, r, far, fx, fy, cx, cy, W, H, free, unknown, blocked, partial):
    """The gate's rule for one sphere centre given its footprint and the footprint's minimum
    depth (scalars only: array arguments would cost reference counting per sample) → code."""
    back = z + r
    inside = u0 >= 0 and v0 >= 0 and u1 < W and v1 < H
    in_range = back <= far
    if projectable and inside and in_range and dmin >= back:
        return free
    if projectable and dmin < back and dmin < far:
        return blocked
    zc = z if projectable else 1.0
    uc, vc = fx * x / zc + cx, fy * y / zc + cy
    centre_in = uc >= 0.0 and uc < W and vc >= 0.0 and vc < H
    if projectable and not inside and in_range and centre_in:
        return partial
    return unknown


@kernel()
def status_kernel(p, n, tables, pair_by_extent, window, prm, iprm, out, idx=None):
    """Points p (3, ≥ n) (optical frame of the tables' image) → out[:n] int8 status codes; with
    idx (≥ n,) int64 the points p[:, idx[:n]] → out[idx[:n]] (None: numba compiles that away)."""
    r, near, far, fx, fy, cx, cy = prm[RADIUS], prm[NEAR], prm[FAR], prm[FX], prm[FY], prm[CX], prm[CY]
    u_lo, u_hi, v_lo, v_hi = prm[U_LO], prm[U_HI], prm[V_LO], prm[V_HI]
    W, H = iprm[WIDTH], iprm[HEIGHT]
    Wf, Hf = np.float64(W), np.float64(H)
    square = fx == fy  # then fy / a is fx / a, bit for bit: one division
    free, unknown, blocked, partial = iprm[C_FREE], iprm[C_UNKNOWN], iprm[C_BLOCKED], iprm[C_PARTIAL]
    for ii in range(n):
        i = ii if idx is None else idx[ii]
        x, y, z = p[0, i], p[1, i], p[2, i]
        projectable = z - r >= near
        zs = z if projectable else 1.0 + r
        a = zs * zs - r * r
        scale_u = fx / a
        scale_v = scale_u if square else fy / a
        u0, u1 = _edges(x, zs, a, r, scale_u, Wf, u_lo, u_hi)
        v0, v1 = _edges(y, zs, a, r, scale_v, Hf, v_lo, v_hi)
        # the footprint's minimum: four look-ups in the table of its clipped extent
        a0, a1, b0, b1 = max(u0, 0), min(u1, W - 1), max(v0, 0), min(v1, H - 1)
        w, h = a1 - a0 + 1, b1 - b0 + 1
        dmin = np.inf
        if w > 0 and h > 0:
            tab = pair_by_extent[h * (W + 1) + w]
            sw, sh = window[tab, 0], window[tab, 1]
            c1, c2 = min(a0, W - sw), max(a1 - sw + 1, 0)
            r1, r2 = min(b0, H - sh), max(b1 - sh + 1, 0)
            m = tables[tab, r1, c1]
            m = min(m, tables[tab, r1, c2])
            m = min(m, tables[tab, r2, c1])
            m = min(m, tables[tab, r2, c2])
            dmin = np.float64(m)
        out[i] = _rule(x, y, z, dmin, projectable, u0, u1, v0, v1, r, far, fx, fy, cx, cy, W, H, free, unknown, blocked, partial)


@kernel()
def _pairwise_sum(a):
    """numpy's pairwise summation of a (n ≤ MAX_PIECES,), what ``ndarray.sum`` gives along a
    contiguous axis: sequential below 8, else 8 interleaved partial sums combined as a tree.
    (numpy splits longer rows recursively; a recursive kernel does not load from numba's cache.)"""
    n = a.shape[0]
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return res
    r0, r1, r2, r3, r4, r5, r6, r7 = a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]
    i = 8
    while i < n - n % 8:
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[i]
        i += 1
    return res


@kernel()
def verdict_kernel(status, p, times, start, end, k, S, prm, iprm, safe, safe_until, unknown):
    """Per-sample status (k S,), points p (3, ≥ k S) optical, times (k S,) → safe, safe_until,
    unknown (k,) (the gate's verdict rule, row by row)."""
    ur, own_r = prm[UNKNOWN_RANGE], prm[SELF_RADIUS]
    pv = iprm[PARTIAL_VIEW] != 0
    c_unknown, c_blocked, c_partial = iprm[C_UNKNOWN], iprm[C_BLOCKED], iprm[C_PARTIAL]
    for i in range(k):
        first = S
        far_unknown = False
        for j in range(S):
            q = i * S + j
            st = status[q]
            x, y, z = p[0, q], p[1, q], p[2, q]
            dist = math.sqrt(x * x + y * y + z * z)
            unk = st == c_unknown or (st == c_partial and not pv)
            own = dist <= own_r
            if st == c_blocked or (unk and dist < ur and not own):
                first = j
                break
            if ((unk and dist >= ur) or st == c_partial) and not own:
                far_unknown = True
        safe[i] = first == S
        unknown[i] = far_unknown
        if first == S:
            safe_until[i] = end[i]
        elif first > 0:
            safe_until[i] = times[i * S + first - 1]
        else:
            safe_until[i] = start[i]


@kernel()
def check_kernel(c, T, R, t, t_from, tables, pair_by_extent, window, prm, iprm, start, end, ends,
                 times, p, status, fresh, safe, safe_until, unknown):
    """k trajectories (coeffs c (k, N, 6, 3), durations T (k, N), frame F with p_optical = R p_F
    + t) from t_from → (code, S samples per row): code 0 with the verdict in safe, safe_until, unknown (k,), the
    samples in times (k S,), p (3, k S) optical and status (k S,) (newest frame); a negative code
    (module constants) when the input is refused or the buffers (start, end (k,), ends (N,),
    times, status, fresh (cap,), p (3, cap)) are too small for k S. A sample at the same time as
    the one before it (a shorter row's end, repeated up to S) is that sample again: copied, not
    recomputed (about half the samples of a planner's batch); fresh lists the others."""
    k, N = T.shape
    for i in range(k):
        for n in range(N):
            if not (np.isfinite(T[i, n]) and T[i, n] > 0.0):
                return BAD_TRAJECTORY, 0.0
            for m in range(6):
                for d in range(3):
                    if not np.isfinite(c[i, n, m, d]):
                        return BAD_TRAJECTORY, 0.0
    for i in range(3):
        if not np.isfinite(t[i]):
            return BAD_POSE, 0.0
        for j in range(3):
            if not np.isfinite(R[i, j]):
                return BAD_POSE, 0.0
    if not (np.isfinite(t_from) and t_from >= 0.0):
        return BAD_T_FROM, 0.0
    if N > MAX_PIECES:
        return TOO_MANY_PIECES, 0.0
    if start.shape[0] < k or ends.shape[0] < N:
        return NEED_ROOM, 0.0
    # sample times (gate.sample_times)
    dt, horizon = prm[DT], prm[HORIZON]
    steps = 0.0
    for i in range(k):
        total = _pairwise_sum(T[i])
        s0 = t_from if t_from < total else total
        e0 = total if horizon <= 0.0 else min(total, s0 + horizon)
        start[i], end[i] = s0, e0
        n = np.ceil((e0 - s0) / dt - 1e-9)
        if n > steps:
            steps = n
    if k * (steps + 1.0) > prm[MAX_SAMPLES]:
        return TOO_MANY, steps + 1.0
    S = np.int64(steps) + 1
    if times.shape[0] < k * S or p.shape[1] < k * S or fresh.shape[0] < k * S:
        return NEED_ROOM, np.float64(S)
    single = k * S == 1
    n_fresh = 0
    for i in range(k):
        acc = 0.0
        for n in range(N):  # np.cumsum
            acc = T[i, n] if n == 0 else acc + T[i, n]
            ends[n] = acc
        for j in range(S):
            q = i * S + j
            tm = min(start[i] + dt * j, end[i])
            times[q] = tm
            if j > 0 and tm == times[q - 1]:  # the same time as before (a row's end, repeated): the same sample
                p[0, q], p[1, q], p[2, q] = p[0, q - 1], p[1, q - 1], p[2, q - 1]
                continue
            fresh[n_fresh] = q
            n_fresh += 1
            piece = 0
            for n in range(N - 1):
                if tm >= ends[n]:
                    piece += 1
            tl = tm - (ends[piece] - T[i, piece])
            px, py, pz = c[i, piece, 0, 0] * 1.0, c[i, piece, 0, 1] * 1.0, c[i, piece, 0, 2] * 1.0
            b = 1.0
            for m in range(1, 6):
                b = b * tl
                px += c[i, piece, m, 0] * b
                py += c[i, piece, m, 1] * b
                pz += c[i, piece, m, 2] * b
            if single:  # einsum's one-element loop pairs j = 0 with 2 (two SIMD lanes), then adds 1
                x = (R[0, 0] * px + R[0, 2] * pz) + R[0, 1] * py + t[0]
                y = (R[1, 0] * px + R[1, 2] * pz) + R[1, 1] * py + t[1]
                z = (R[2, 0] * px + R[2, 2] * pz) + R[2, 1] * py + t[2]
            else:
                x = R[0, 0] * px + R[0, 1] * py + R[0, 2] * pz + t[0]
                y = R[1, 0] * px + R[1, 1] * py + R[1, 2] * pz + t[1]
                z = R[2, 0] * px + R[2, 1] * py + R[2, 2] * pz + t[2]
            p[0, q], p[1, q], p[2, q] = x, y, z
    status_kernel(p, n_fresh, tables, pair_by_extent, window, prm, iprm, status, fresh)
    for q in range(1, k * S):
        if q % S != 0 and times[q] == times[q - 1]:
            status[q] = status[q - 1]
    verdict_kernel(status, p, times, start, end, k, S, prm, iprm, safe, safe_until, unknown)
    return 0, np.float64(S)


class FastGate:
    """Buffers and calls of the compiled path for one gate (camera and settings fixed): made once,
    the sample buffers grown (doubled) when a check needs more, never allocated per call but for
    the (k,) verdict arrays it returns."""

    def __init__(self, camera, settings, codes: tuple[int, int, int, int], eps_px: float, max_samples: int,
                 plan: np.ndarray, pair_by_extent: np.ndarray, window: np.ndarray):
        """camera (render.camera.Camera), settings (gate.GateSettings), codes (FREE, UNKNOWN,
        BLOCKED, PARTIAL), the footprint's widening eps_px and the sample limit; the gate's
        table plan (n, 6) int64 (table, source, along rows?, shift, rows, cols), pair_by_extent
        ((H + 1) (W + 1),) and window (n_tables, 2) (u, v) sides."""
        cam, s = camera, settings
        self.prm = np.zeros(N_PRM)
        self.prm[[RADIUS, NEAR, FAR, FX, FY, CX, CY]] = s.radius, cam.near, cam.far, cam.fx, cam.fy, cam.cx, cam.cy
        # the edge offsets formed exactly as gate._footprints forms them: centre + 1.0 + eps
        self.prm[[U_LO, U_HI, V_LO, V_HI]] = (cam.cx + 1.0 + -eps_px, cam.cx + 1.0 + eps_px,
                                              cam.cy + 1.0 + -eps_px, cam.cy + 1.0 + eps_px)
        self.prm[[DT, HORIZON, UNKNOWN_RANGE, SELF_RADIUS, MAX_SAMPLES]] = s.dt, s.horizon, s.unknown_range, s.self_radius, max_samples
        self.iprm = np.zeros(N_IPRM, dtype=np.int64)
        self.iprm[[WIDTH, HEIGHT, C_FREE, C_UNKNOWN, C_BLOCKED, C_PARTIAL, PARTIAL_VIEW]] = (
            cam.width, cam.height, *codes, bool(s.partial_view))
        self.plan, self.pair_by_extent, self.window = plan, pair_by_extent, window
        self.start = self.end = self.ends = self.times = self.p = self.status = self.fresh = np.empty(0)
        self._grow(16, 16, 1024)

    def _grow(self, k: int, N: int, n: int) -> None:
        if self.start.shape[0] < k:
            self.start, self.end = np.empty(k), np.empty(k)
        if self.ends.shape[0] < N:
            self.ends = np.empty(N)
        if self.times.shape[0] < n:
            self.times, self.p, self.status = np.empty(n), np.empty((3, n)), np.empty(n, dtype=np.int8)
            self.fresh = np.empty(n, dtype=np.int64)

    def build(self, depth: np.ndarray, T: np.ndarray) -> np.ndarray:
        """Sanitise depth (H, W) float into T[0] and fill the tables T (n, H, W) float32; returns T."""
        if depth.dtype != np.float32 and depth.dtype != np.float64:
            depth = np.asarray(depth, dtype=np.float32)  # what the camera's sanitize_depth does first
        depth = np.ascontiguousarray(depth)  # a copy only of a strided view: one compiled layout
        return build_tables(depth, self.prm[NEAR], self.prm[FAR], self.plan, T)

    def check(self, c: np.ndarray, T: np.ndarray, R: np.ndarray, t: np.ndarray, t_from: float, tables: np.ndarray):
        """:func:`check_kernel` with room made → (code, S, safe, safe_until, unknown)."""
        k, N = T.shape
        safe, safe_until, unknown = np.empty(k, dtype=np.bool_), np.empty(k), np.empty(k, dtype=np.bool_)
        while True:
            code, n = check_kernel(c, T, R, t, t_from, tables, self.pair_by_extent, self.window, self.prm, self.iprm,
                                   self.start, self.end, self.ends, self.times, self.p, self.status, self.fresh,
                                   safe, safe_until, unknown)
            if code != NEED_ROOM:
                return code, n, safe, safe_until, unknown
            self._grow(max(k, 2 * self.start.shape[0]), max(N, 2 * self.ends.shape[0]), max(k * int(n), 2 * self.times.shape[0]))

    def verdict(self, k: int, S: int):
        """:func:`verdict_kernel` on the buffers of the last check (status changed since) → safe, safe_until, unknown."""
        safe, safe_until, unknown = np.empty(k, dtype=np.bool_), np.empty(k), np.empty(k, dtype=np.bool_)
        verdict_kernel(self.status, self.p, self.times, self.start, self.end, k, S, self.prm, self.iprm, safe, safe_until, unknown)
        return safe, safe_until, unknown

    def status_of(self, p: np.ndarray, tables: np.ndarray) -> np.ndarray:
        """Points p (3, n) float64 → status (n,) int8 (a fresh array: the caller keeps it)."""
        out = np.empty(p.shape[1], dtype=np.int8)
        status_kernel(p, p.shape[1], tables, self.pair_by_extent, self.window, self.prm, self.iprm, out)
        return out
