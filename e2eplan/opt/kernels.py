"""numba fast path of the corridor optimizer: the objective with its gradient, and the drivers.

Loop-style code, one problem at a time: one full solve (N = 4, λ = 5) is a few hundred
objective evaluations of a 24-row banded system and ~40 samples, so Python's per-call overhead
(not arithmetic) would dominate; here it is compiled once (``cache=True``, on the first call,
never at import) and batches run in parallel over problems (``prange``). The generic L-BFGS is
:mod:`e2eplan.opt.lbfgs`, the dense check :mod:`e2eplan.opt.dense`; the penalty terms and the
roles of the samples come from :mod:`e2eplan.opt.penalties` (their scalar twins), the same
bodies as the numpy reference (:mod:`e2eplan.opt.objective`) and the torch objective
(:mod:`e2eplan.opt.objective_torch`); the tests hold the three equal.

Decision vector x (n,) = [q (N−1, 3) row-major, τ (N,)], T = duration_floor + T(τ).
Status codes: :class:`~e2eplan.opt.constants.Status`.
"""

from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from e2eplan.opt.constants import NORM_EPS, NOT_FINITE
from e2eplan.opt.dense import dense_violation
from e2eplan.opt.lbfgs import finite, make_lbfgs
from e2eplan.opt.newton import make_newton
from e2eplan.opt.penalties import (cube_axis_s, norm_limit_s, prev_cube, sample_role, thrust_s,
                                   tilt_s)
from e2eplan.traj import banded, minco, timemap
from e2eplan.traj._jit import jitable
from e2eplan.traj.poly import add_basis_row, derivs_at


class KernelParams(NamedTuple):
    """Everything the kernels need besides the problem data (built by ``pack_params``)."""

    rho: float
    duration_floor: float
    v_max: float
    a_max: float
    thrust_min: float
    thrust_max: float
    cos_tilt: float
    """The true limits (the dense check's)."""
    pen_v_max: float
    pen_a_max: float
    pen_thrust_min: float
    pen_thrust_max: float
    pen_cos_tilt: float
    """The limits of the penalty (tightened by limit_margin, config.penalty_limits)."""
    g: float
    w_cube: float
    w_between: float
    w_speed: float
    w_acc: float
    w_thrust: float
    w_tilt: float
    w_tie: float
    cube_margin: float
    mu_cube: float
    mu_dyn: float
    lam: int
    limit_samples: int
    max_iterations: int
    memory: int
    grad_tol: float
    rel_cost_tol: float
    past: int
    max_linesearch: int
    check_samples: int


@jitable
def _cube_term(px, py, pz, cx, cy, cz, hx, hy, hz, mu):
    """Cube penalty of the position (px, py, pz) against the cube of centre (cx, cy, cz) and
    half extents (hx, hy, hz) (already shrunk by cube_margin) → (value, ∂/∂px, ∂/∂py, ∂/∂pz).
    Scalars only: a call that passes arrays pays their reference counting."""
    vx, gx = cube_axis_s(px, cx, hx, mu)
    vy, gy = cube_axis_s(py, cy, hy, mu)
    vz, gz = cube_axis_s(pz, cz, hz, mu)
    return vx + vy + vz, gx, gy, gz


@jitable
def _within_limits(st, prm) -> bool:
    """Every limit penalty is exactly 0 at the sample st (4, 3) (the usual case; a cheaper
    test than the penalties themselves, which then need not run)."""
    vv = st[1, 0] * st[1, 0] + st[1, 1] * st[1, 1] + st[1, 2] * st[1, 2] + NORM_EPS
    aa = st[2, 0] * st[2, 0] + st[2, 1] * st[2, 1] + st[2, 2] * st[2, 2] + NORM_EPS
    fz = st[2, 2] + prm.g
    ff = st[2, 0] * st[2, 0] + st[2, 1] * st[2, 1] + fz * fz + NORM_EPS
    if vv >= prm.pen_v_max * prm.pen_v_max or aa >= prm.pen_a_max * prm.pen_a_max:
        return False
    if ff >= prm.pen_thrust_max * prm.pen_thrust_max or ff <= prm.pen_thrust_min * prm.pen_thrust_min:
        return False
    return prm.pen_cos_tilt * math.sqrt(ff) < fz


@jitable
def penalty_partials(n_pieces, c, T, head, centers, half, prm, gc, gT, st, wp, wv, wa) -> float:
    """Σ penalties over the K = limit_samples samples per piece (t = (j/K)·T_i): the cube of
    each constraint point, the between-points term, the four limits; adds ∂/∂c to gc (6N, 3)
    and the explicit ∂/∂T to gT (N,). Work: st (4, 3), wp, wv, wa (3,)."""
    lam = prm.lam
    ks = prm.limit_samples
    head_in = True
    for d in range(3):
        if abs(head[0, d] - centers[0, d]) > half[0, d]:
            head_in = False
    cost = 0.0
    for i in range(n_pieces):
        for j in range(1, ks + 1):
            s = j / ks
            t = s * T[i]
            derivs_at(c, i, t, st)
            k, point, prev, this = sample_role(i, j, ks, lam)
            for d in range(3):
                wp[d] = 0.0
                wv[d] = 0.0
                wa[d] = 0.0
            # the membership tests are written out here, not called: a call that passes the
            # arrays costs ~100 ns of reference counting, as much as the rest of the sample, and
            # almost every sample is inside its cubes (penalty and gradient 0)
            kp = -1
            if not point and prm.w_between > 0.0 and prev:
                kp = prev_cube(k, head_in)
            own = point or (prm.w_between > 0.0 and this)
            out_k = False
            out_p = False
            for d in range(3):
                if own and abs(st[0, d] - centers[k, d]) > half[k, d] - prm.cube_margin:
                    out_k = True
                if kp >= 0 and abs(st[0, d] - centers[kp, d]) > half[kp, d] - prm.cube_margin:
                    out_p = True
            for kk, out, w in ((k, out_k, prm.w_cube if point else prm.w_between), (kp, out_p, prm.w_between)):
                if out:
                    m = prm.cube_margin
                    v, gx, gy, gz = _cube_term(st[0, 0], st[0, 1], st[0, 2],
                                               centers[kk, 0], centers[kk, 1], centers[kk, 2],
                                               half[kk, 0] - m, half[kk, 1] - m, half[kk, 2] - m,
                                               prm.mu_cube)
                    cost += w * v
                    wp[0] += w * gx
                    wp[1] += w * gy
                    wp[2] += w * gz
            if not _within_limits(st, prm):
                pv, vx, vy, vz = norm_limit_s(st[1, 0], st[1, 1], st[1, 2], prm.pen_v_max,
                                              prm.mu_dyn)
                pa, ax, ay, az = norm_limit_s(st[2, 0], st[2, 1], st[2, 2], prm.pen_a_max,
                                              prm.mu_dyn)
                pf, fx, fy, fz = thrust_s(st[2, 0], st[2, 1], st[2, 2], prm.g, prm.pen_thrust_min,
                                          prm.pen_thrust_max, prm.mu_dyn)
                pt, tx, ty, tz = tilt_s(st[2, 0], st[2, 1], st[2, 2], prm.g, prm.pen_cos_tilt,
                                        prm.mu_dyn)
                cost += prm.w_speed * pv + prm.w_acc * pa + prm.w_thrust * pf + prm.w_tilt * pt
                wv[0] = prm.w_speed * vx
                wv[1] = prm.w_speed * vy
                wv[2] = prm.w_speed * vz
                wa[0] = prm.w_acc * ax + prm.w_thrust * fx + prm.w_tilt * tx
                wa[1] = prm.w_acc * ay + prm.w_thrust * fy + prm.w_tilt * ty
                wa[2] = prm.w_acc * az + prm.w_thrust * fz + prm.w_tilt * tz
            dT = 0.0
            for d in range(3):
                dT += wp[d] * st[1, d] + wv[d] * st[2, d] + wa[d] * st[3, d]
            if wp[0] != 0.0 or wp[1] != 0.0 or wp[2] != 0.0:  # outside a cube (rare at x*)
                add_basis_row(gc, i, t, 0, wp)
            if wv[0] != 0.0 or wv[1] != 0.0 or wv[2] != 0.0:
                add_basis_row(gc, i, t, 1, wv)
            if wa[0] != 0.0 or wa[1] != 0.0 or wa[2] != 0.0:
                add_basis_row(gc, i, t, 2, wa)
            gT[i] += dT * s
    return cost


@jitable
def cost_grad(x, data, grad):
    """x (n,) → (J, energy); writes ∇J to grad (n,). GCOPTER's chain: durations → MINCO →
    energy partials → penalty partials → adjoint → ∇τ. ``data`` = (N, head, tail (3, 3),
    centers, half (M, 3), prm, work) with work = :func:`work_arrays` of N."""
    n_pieces, head, tail, centers, half, prm, work = data
    ab, c, gc, T, gT, gq, st, wp, wv, wa, lu_count, lu_index = work
    nq = 3 * (n_pieces - 1)
    q = x[:nq].reshape(n_pieces - 1, 3)
    # durations
    for i in range(n_pieces):
        T[i] = prm.duration_floor + timemap.tau_to_T_scalar(x[nq + i])
    # MINCO: c = A(T)⁻¹ b(head, tail, q), the sparse LU (same numbers as the banded)
    minco.fill_system(T, ab)
    minco.factor_sparse(ab, lu_count, lu_index)
    minco.fill_rhs(head, tail, q, c)
    minco.solve_sparse(ab, lu_count, lu_index, c)
    # energy and time partials
    gc[:, :] = 0.0
    gT[:] = 0.0
    energy = minco.energy_partials(c, T, gc, gT)
    cost = energy
    for i in range(n_pieces):
        cost += prm.rho * T[i]
        gT[i] += prm.rho
    # penalty partials
    cost += penalty_partials(n_pieces, c, T, head, centers, half, prm, gc, gT, st, wp, wv, wa)
    # adjoint: gc ← A⁻ᵀ ∂J/∂c, then ∂J/∂q and the total ∂J/∂T
    minco.solve_transposed_sparse(ab, lu_count, lu_index, gc)
    minco.propagate_adjoint(T, c, gc, gT, gq)
    # weak tie of each waypoint to the centre of the last cube of its piece
    lam = prm.lam
    for i in range(n_pieces - 1):
        k = (i + 1) * lam - 1
        for d in range(3):
            e = q[i, d] - centers[k, d]
            cost += prm.w_tie * e * e
            gq[i, d] += 2.0 * prm.w_tie * e
    # ∇τ
    for i in range(n_pieces - 1):
        for d in range(3):
            grad[3 * i + d] = gq[i, d]
    for i in range(n_pieces):
        grad[nq + i] = gT[i] * timemap.dT_dtau_scalar(x[nq + i])
    return cost, energy


@jitable
def work_arrays(n_pieces):
    """Work arrays of :func:`cost_grad` for N pieces (made once per solve)."""
    n6 = 6 * n_pieces
    lu_count, lu_index = minco.lu_pattern(n_pieces)
    return (np.empty((n6, 2 * minco.BAND + 1)), np.empty((n6, 3)), np.empty((n6, 3)),
            np.empty(n_pieces), np.empty(n_pieces), np.empty((n_pieces - 1, 3)),
            np.empty((4, 3)), np.empty(3), np.empty(3), np.empty(3), lu_count, lu_index)


lbfgs = make_lbfgs(cost_grad)
"""L-BFGS over :func:`cost_grad`: ``lbfgs(x, data, prm)`` (:func:`e2eplan.opt.lbfgs.make_lbfgs`)."""

newton = make_newton(cost_grad)
"""Damped Newton over :func:`cost_grad` (:func:`e2eplan.opt.newton.make_newton`)."""


@jitable
def _polish_row(b, x, n_pieces, head, tail, centers, half, prm, steps, grad_tol, damping, H,
                cost, energy, taken, grad_norm, status):
    """Problem b of a batch through :func:`newton`, its outputs into row b."""
    if not (finite(x[b]) and finite(head[b]) and finite(tail[b]) and finite(centers[b])
            and finite(half[b])):
        cost[b] = math.inf
        energy[b] = math.inf
        taken[b] = 0
        grad_norm[b] = math.inf
        status[b] = NOT_FINITE
        for i in range(H.shape[1]):
            for j in range(H.shape[2]):
                H[b, i, j] = 1.0 if i == j else 0.0
        return
    data = (n_pieces, head[b], tail[b], centers[b], half[b], prm, work_arrays(n_pieces))
    f, e, k, gn, s = newton(x[b], data, steps, grad_tol, damping, H[b])
    cost[b] = f
    energy[b] = e
    taken[b] = k
    grad_norm[b] = gn
    status[b] = s


@njit(cache=True, parallel=True)
def polish_batch(x, n_pieces, head, tail, centers, half, prm, steps, grad_tol, damping, H,
                 cost, energy, taken, grad_norm, status):
    """Damped Newton on B problems in parallel from x (B, n) (in place): H (B, n, n) ← the
    Hessian at the returned x; cost, energy, grad_norm (B,) and taken, status (B,) int64."""
    for b in prange(x.shape[0]):
        _polish_row(b, x, n_pieces, head, tail, centers, half, prm, steps, grad_tol, damping, H,
                    cost, energy, taken, grad_norm, status)


@jitable
def _solve_into(x, n_pieces, head, tail, centers, half, prm, T, c):
    """Solve one problem in place (x (n,)); fill T (N,) and c (6N, 3) of the result;
    → (J, energy, iterations, evaluations, status, max_violation)."""
    if not (finite(x) and finite(head) and finite(tail) and finite(centers) and finite(half)):
        return math.inf, math.inf, 0, 0, NOT_FINITE, math.inf
    data = (n_pieces, head, tail, centers, half, prm, work_arrays(n_pieces))
    f, e, it, ev, status = lbfgs(x, data, prm)
    if status == NOT_FINITE:
        return math.inf, math.inf, it, ev, status, math.inf
    n6 = 6 * n_pieces
    ab = np.empty((n6, 2 * minco.BAND + 1))
    nq = 3 * (n_pieces - 1)
    for i in range(n_pieces):
        T[i] = prm.duration_floor + timemap.tau_to_T_scalar(x[nq + i])
    minco.fill_system(T, ab)
    banded.factor(ab, minco.BAND, minco.BAND)
    minco.fill_rhs(head, tail, x[:nq].reshape(n_pieces - 1, 3), c)
    banded.solve(ab, minco.BAND, minco.BAND, c)
    viol = dense_violation(n_pieces, c, T, head, centers, half, prm, np.empty((4, 3)))
    if not (finite(c) and math.isfinite(viol)):
        return math.inf, math.inf, it, ev, NOT_FINITE, math.inf
    return f, e, it, ev, status, viol


@jitable
def warm_start_x(n_pieces, head, tail, centers, prm, init_speed, init_duration_min, x):
    """x (n,) ← the warm start of :func:`e2eplan.opt.planner.warm_start`, packed: waypoints at
    the centres of the last cube of each piece, T_i = polyline length over piece i (head →
    centres → tail) / init_speed, at least init_duration_min (that where not finite)."""
    lam = prm.lam
    nq = 3 * (n_pieces - 1)
    for i in range(n_pieces - 1):
        for d in range(3):
            x[3 * i + d] = centers[(i + 1) * lam - 1, d]
    for i in range(n_pieces):
        length = 0.0
        for j in range(lam):
            k = i * lam + j  # segment k: node k → node k + 1 (node 0 head, M the tail)
            ss = 0.0
            for d in range(3):
                a = head[0, d] if k == 0 else centers[k - 1, d]
                b = tail[0, d] if k == n_pieces * lam - 1 else centers[k, d]
                ss += (b - a) * (b - a)
            length += math.sqrt(ss)
        T0 = max(length / init_speed, init_duration_min)
        if not math.isfinite(T0):
            T0 = init_duration_min
        x[nq + i] = timemap.T_to_tau_scalar(T0 - prm.duration_floor)


@jitable
def _plan_into(x, warm, n_pieces, head, tail, centers, half, prm, init_speed,
               init_duration_min, T, c):
    """One whole plan: the warm start into x (n,) when ``warm`` (else x holds the caller's
    start), the solve, the dense check; a failed (non-finite) solve leaves the finite part of
    the start in x, T from it and c = 0. → (J, energy, iterations, evaluations, status,
    max_violation)."""
    if warm:
        warm_start_x(n_pieces, head, tail, centers, prm, init_speed, init_duration_min, x)
    x0 = x.copy()
    f, e, it, ev, status, viol = _solve_into(x, n_pieces, head, tail, centers, half, prm, T, c)
    if status == NOT_FINITE:
        nq = 3 * (n_pieces - 1)
        for k in range(x.shape[0]):
            x[k] = x0[k] if math.isfinite(x0[k]) else 0.0
        for i in range(n_pieces):
            T[i] = prm.duration_floor + timemap.tau_to_T_scalar(x[nq + i])
        c[:, :] = 0.0
    return f, e, it, ev, status, viol


@njit(cache=True)
def plan_one(x, warm, n_pieces, head, tail, centers, half, prm, init_speed, init_duration_min,
             T, c):
    """Compiled :func:`_plan_into` of one problem: x (n,) in and out, T (N,), c (6N, 3)
    filled. → (J, energy, iterations, evaluations, status, max_violation)."""
    return _plan_into(x, warm, n_pieces, head, tail, centers, half, prm, init_speed,
                      init_duration_min, T, c)


SERIAL_BATCH_MAX = 7
"""Batches up to this size run on one thread (:func:`plan_batch_serial`): waking the thread
pool costs more than it saves there, a lot more on a loaded machine (B = 3, two threads on a
busy two-core machine: 370 solves/s parallel against 2,000 serial)."""


@jitable
def _plan_row(b, x, warm, n_pieces, head, tail, centers, half, prm, init_speed,
              init_duration_min, T, c, cost, energy, iters, evals, status, viol):
    """Problem b of a batch through :func:`_plan_into`, its outputs into row b."""
    f, e, it, ev, s, v = _plan_into(x[b], warm, n_pieces, head[b], tail[b], centers[b],
                                    half[b], prm, init_speed, init_duration_min, T[b], c[b])
    cost[b] = f
    energy[b] = e
    iters[b] = it
    evals[b] = ev
    status[b] = s
    viol[b] = v


@njit(cache=True)
def plan_batch_serial(x, warm, n_pieces, head, tail, centers, half, prm, init_speed,
                      init_duration_min, T, c, cost, energy, iters, evals, status, viol):
    """:func:`plan_batch` on the calling thread only (small batches)."""
    for b in range(x.shape[0]):
        _plan_row(b, x, warm, n_pieces, head, tail, centers, half, prm, init_speed,
                  init_duration_min, T, c, cost, energy, iters, evals, status, viol)


@njit(cache=True, parallel=True)
def plan_batch(x, warm, n_pieces, head, tail, centers, half, prm, init_speed,
               init_duration_min, T, c, cost, energy, iters, evals, status, viol):
    """Compiled batch of :func:`_plan_into`, problems in parallel (prange), no Python per
    problem: x (B, n) in and out; head, tail (B, 3, 3); centers, half (B, M, 3); T (B, N),
    c (B, 6N, 3) and the (B,) outputs filled."""
    for b in prange(x.shape[0]):
        _plan_row(b, x, warm, n_pieces, head, tail, centers, half, prm, init_speed,
                  init_duration_min, T, c, cost, energy, iters, evals, status, viol)


@njit(cache=True)
def objective(x, n_pieces, head, tail, centers, half, prm):
    """Compiled J(x) and ∇J(x) of one problem: → (J, energy, grad (n,))."""
    grad = np.empty(x.shape[0])
    f, e = cost_grad(x, (n_pieces, head, tail, centers, half, prm, work_arrays(n_pieces)), grad)
    return f, e, grad


_SOURCES = ("opt/kernels.py", "opt/constants.py", "opt/lbfgs.py", "opt/newton.py", "opt/dense.py",
            "opt/penalties.py", "traj/banded.py", "traj/minco.py", "traj/poly.py",
            "traj/timemap.py", "traj/_jit.py")
_cache_checked = False


def ensure_fresh_cache() -> None:
    """Drop numba's on-disk cache of this module when one of the sources it inlines changed.

    numba keys a cache on the compiled function's own file only, so an edit of the traj code
    would otherwise run stale machine code. Called once per process before the first solve."""
    global _cache_checked
    if _cache_checked:
        return
    _cache_checked = True
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for rel in _SOURCES:
        digest.update((root / rel).read_bytes())
    cache_dir = Path(__file__).resolve().parent / "__pycache__"
    stamp = cache_dir / "kernels.deps"
    try:
        if stamp.exists() and stamp.read_text() == digest.hexdigest():
            return
        if cache_dir.is_dir():
            for p in (*cache_dir.glob("kernels.*.nb[ic]"), *cache_dir.glob("dense.*.nb[ic]")):
                p.unlink(missing_ok=True)
        cache_dir.mkdir(exist_ok=True)
        tmp = stamp.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(digest.hexdigest())
        tmp.replace(stamp)
    except OSError:  # read-only install: numba then recompiles in memory or uses its own dir
        pass


