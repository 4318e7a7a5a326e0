"""numba fast path of the corridor optimizer: objective + gradient, L-BFGS, dense check.

Loop-style code, one problem at a time: one full solve (N = 4, λ = 5) is a few hundred
objective evaluations of a 24-row banded system and ~60 samples, so Python's per-call overhead
(not arithmetic) would dominate; here it is compiled once (``cache=True``, on the first call,
never at import) and batches run in parallel over problems (``prange``). The same objective
is written in numpy (:mod:`e2eplan.opt.objective`, the reference) and in torch
(:mod:`e2eplan.opt.objective_torch`, for autograd); the tests hold the three equal.

Decision vector x (n,) = [q (N−1, 3) row-major, τ (N,)], T = duration_floor + T(τ).
Status codes: :data:`CONVERGED_GRAD`, :data:`CONVERGED_COST` (converged); :data:`MAX_ITER`,
:data:`LINESEARCH_FAILED`, :data:`NOT_FINITE` (not converged).
"""

from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numba import njit, prange
from numba.extending import register_jitable as jitable

from e2eplan.traj import banded, minco, timemap
from e2eplan.traj.poly import FALLING, NCOEF

from e2eplan.opt.constants import (ARMIJO_C1, CONVERGED_COST, CONVERGED_GRAD,  # noqa: F401
                                    LINESEARCH_FAILED, MAX_ITER, NORM_EPS, NOT_FINITE,
                                    WOLFE_C2)


class KernelParams(NamedTuple):
    """Everything the kernels need besides the problem data (built by ``pack_params``)."""

    rho: float
    duration_floor: float
    v_max: float
    a_max: float
    thrust_min: float
    thrust_max: float
    cos_tilt: float
    g: float
    w_cube: float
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
def smoothed_l1(x: float, mu: float):
    """GCOPTER's smoothed L1 (C²): 0 for x ≤ 0, (μ − x/2)(x/μ)³ on (0, μ), x − μ/2 beyond.
    Returns (value, derivative)."""
    if x <= 0.0:
        return 0.0, 0.0
    if x >= mu:
        return x - 0.5 * mu, 1.0
    r = x / mu
    return (mu - 0.5 * x) * r * r * r, r * r * (3.0 - 2.0 * r)


@jitable
def _derivs(c: np.ndarray, i: int, t: float, out: np.ndarray) -> None:
    """out (4, 3) ← position, velocity, acceleration, jerk of piece i at local time t."""
    for d in range(3):
        c0 = c[6 * i, d]
        c1 = c[6 * i + 1, d]
        c2 = c[6 * i + 2, d]
        c3 = c[6 * i + 3, d]
        c4 = c[6 * i + 4, d]
        c5 = c[6 * i + 5, d]
        out[0, d] = c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
        out[1, d] = c1 + t * (2.0 * c2 + t * (3.0 * c3 + t * (4.0 * c4 + t * 5.0 * c5)))
        out[2, d] = 2.0 * c2 + t * (6.0 * c3 + t * (12.0 * c4 + t * 20.0 * c5))
        out[3, d] = 6.0 * c3 + t * (24.0 * c4 + t * 60.0 * c5)


@jitable
def _vel_acc_jerk(c: np.ndarray, i: int, t: float, out: np.ndarray) -> None:
    """out[1:4] (3, 3) ← velocity, acceleration, jerk of piece i at local time t (as
    :func:`_derivs`; out[0] untouched)."""
    for d in range(3):
        c1 = c[6 * i + 1, d]
        c2 = c[6 * i + 2, d]
        c3 = c[6 * i + 3, d]
        c4 = c[6 * i + 4, d]
        c5 = c[6 * i + 5, d]
        out[1, d] = c1 + t * (2.0 * c2 + t * (3.0 * c3 + t * (4.0 * c4 + t * 5.0 * c5)))
        out[2, d] = 2.0 * c2 + t * (6.0 * c3 + t * (12.0 * c4 + t * 20.0 * c5))
        out[3, d] = 6.0 * c3 + t * (24.0 * c4 + t * 60.0 * c5)


@jitable
def _add_row(gc: np.ndarray, i: int, t: float, k: int, w: np.ndarray) -> None:
    """gc[6i + n, :] += β_k(t)[n] · w (3,): the gradient of a k-th derivative sample."""
    tp = 1.0
    for n in range(k, NCOEF):
        f = FALLING[k, n] * tp
        gc[6 * i + n, 0] += f * w[0]
        gc[6 * i + n, 1] += f * w[1]
        gc[6 * i + n, 2] += f * w[2]
        tp *= t


@jitable
def _pos_vel(c: np.ndarray, i: int, t: float, out: np.ndarray) -> None:
    """out[0:2] (2, 3) ← position and velocity of piece i at local time t (as :func:`_derivs`)."""
    for d in range(3):
        c0 = c[6 * i, d]
        c1 = c[6 * i + 1, d]
        c2 = c[6 * i + 2, d]
        c3 = c[6 * i + 3, d]
        c4 = c[6 * i + 4, d]
        c5 = c[6 * i + 5, d]
        out[0, d] = c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
        out[1, d] = c1 + t * (2.0 * c2 + t * (3.0 * c3 + t * (4.0 * c4 + t * 5.0 * c5)))


@jitable
def cost_grad(x, n_pieces, head, tail, centers, half, prm, ab, c, gc, T, gT, gq, st, wv, wa,
              grad, lu_count, lu_index):
    """x (n,) → (J, energy); writes ∇J to grad (n,). Work arrays: ab (6N, 13), c, gc (6N, 3),
    T, gT (N,), gq (N−1, 3), st (4, 3), wv, wa (3,); lu_count, lu_index:
    :func:`~e2eplan.traj.minco.lu_pattern` of N (the sparse LU, same numbers as the banded)."""
    nq = 3 * (n_pieces - 1)
    q = x[:nq].reshape(n_pieces - 1, 3)
    for i in range(n_pieces):
        T[i] = prm.duration_floor + timemap.tau_to_T_scalar(x[nq + i])
    minco.fill_system(T, ab)
    minco.factor_sparse(ab, lu_count, lu_index)
    minco.fill_rhs(head, tail, q, c)
    minco.solve_sparse(ab, lu_count, lu_index, c)
    gc[:, :] = 0.0
    gT[:] = 0.0
    energy = minco.energy_partials(c, T, gc, gT)
    cost = energy
    for i in range(n_pieces):
        cost += prm.rho * T[i]
        gT[i] += prm.rho
    lam = prm.lam
    # cubes at the constraint points t = (j/λ)·T_i
    for i in range(n_pieces):
        for j in range(1, lam + 1):
            s = j / lam
            t = s * T[i]
            _pos_vel(c, i, t, st)
            k = i * lam + j - 1
            dT = 0.0
            for d in range(3):
                off = st[0, d] - centers[k, d]
                hk = half[k, d] - prm.cube_margin
                v_hi, g_hi = smoothed_l1(off - hk, prm.mu_cube)
                v_lo, g_lo = smoothed_l1(-off - hk, prm.mu_cube)
                cost += prm.w_cube * (v_hi + v_lo)
                wv[d] = prm.w_cube * (g_hi - g_lo)
                dT += wv[d] * st[1, d]
            if wv[0] != 0.0 or wv[1] != 0.0 or wv[2] != 0.0:  # inside its cube: no gradient
                _add_row(gc, i, t, 0, wv)
                gT[i] += dT * s
    # dynamic limits at t = (j/K)·T_i
    ks = prm.limit_samples
    for i in range(n_pieces):
        for j in range(1, ks + 1):
            s = j / ks
            t = s * T[i]
            _vel_acc_jerk(c, i, t, st)
            vv = 0.0
            aa = 0.0
            ff = 0.0
            for d in range(3):
                vv += st[1, d] * st[1, d]
                aa += st[2, d] * st[2, d]
                fd = st[2, d] + (prm.g if d == 2 else 0.0)
                ff += fd * fd
            vn = math.sqrt(vv + NORM_EPS)
            an = math.sqrt(aa + NORM_EPS)
            fn = math.sqrt(ff + NORM_EPS)
            pv, gv = smoothed_l1(vn - prm.v_max, prm.mu_dyn)
            pa, ga = smoothed_l1(an - prm.a_max, prm.mu_dyn)
            pf_hi, gf_hi = smoothed_l1(fn - prm.thrust_max, prm.mu_dyn)
            pf_lo, gf_lo = smoothed_l1(prm.thrust_min - fn, prm.mu_dyn)
            fz = st[2, 2] + prm.g
            pt, gt = smoothed_l1(prm.cos_tilt * fn - fz, prm.mu_dyn)
            cost += (prm.w_speed * pv + prm.w_acc * pa + prm.w_thrust * (pf_hi + pf_lo)
                     + prm.w_tilt * pt)
            if gv == 0.0 and ga == 0.0 and gf_hi == 0.0 and gf_lo == 0.0 and gt == 0.0:
                continue  # within every limit: no gradient (the usual case)
            cv = prm.w_speed * gv / vn
            ca = prm.w_acc * ga / an
            cf = (prm.w_thrust * (gf_hi - gf_lo) + prm.w_tilt * gt * prm.cos_tilt) / fn
            dT = 0.0
            for d in range(3):
                fd = st[2, d] + (prm.g if d == 2 else 0.0)
                wv[d] = cv * st[1, d]
                wa[d] = ca * st[2, d] + cf * fd - (prm.w_tilt * gt if d == 2 else 0.0)
                dT += wv[d] * st[2, d] + wa[d] * st[3, d]
            _add_row(gc, i, t, 1, wv)
            _add_row(gc, i, t, 2, wa)
            gT[i] += dT * s
    minco.solve_transposed_sparse(ab, lu_count, lu_index, gc)
    minco.propagate_adjoint(T, c, gc, gT, gq)
    # weak tie of each waypoint to the centre of the last cube of its piece
    for i in range(n_pieces - 1):
        k = (i + 1) * lam - 1
        for d in range(3):
            e = q[i, d] - centers[k, d]
            cost += prm.w_tie * e * e
            gq[i, d] += 2.0 * prm.w_tie * e
    for i in range(n_pieces - 1):
        for d in range(3):
            grad[3 * i + d] = gq[i, d]
    for i in range(n_pieces):
        grad[nq + i] = gT[i] * timemap.dT_dtau_scalar(x[nq + i])
    return cost, energy


@jitable
def _cube_violation(p, centers, half, k) -> float:
    """max over axes of |p − c_k| − h_k."""
    m = -1e300
    for d in range(3):
        v = abs(p[d] - centers[k, d]) - half[k, d]
        if v > m:
            m = v
    return m


@jitable
def dense_violation(n_pieces, c, T, head, centers, half, prm, st) -> float:
    """Largest violation (≥ 0) of the cubes and limits at ``check_samples`` + 1 samples per
    piece (ends included). A sample between constraint points k and k+1 must lie in either of
    their cubes; before the first point, in cube 0 (skipped when the start is outside it);
    the limits use the exact norms."""
    lam = prm.lam
    ns = prm.check_samples
    worst = 0.0
    head_in = _cube_violation(head[0], centers, half, 0) <= 0.0
    for i in range(n_pieces):
        for j in range(ns + 1):
            s = j / ns
            _derivs(c, i, s * T[i], st)
            u = i * lam + s * lam  # continuous constraint-point index, point k at u = k + 1
            k_hi = int(math.ceil(u - 1e-9)) - 1
            if k_hi < 0:
                k_hi = 0
            if k_hi > n_pieces * lam - 1:
                k_hi = n_pieces * lam - 1
            vc = _cube_violation(st[0], centers, half, k_hi)
            if u - 1.0 < -1e-9:  # before the first constraint point
                if not head_in:
                    vc = 0.0
            elif abs(u - round(u)) > 1e-9 and k_hi >= 1:
                vp = _cube_violation(st[0], centers, half, k_hi - 1)
                if vp < vc:
                    vc = vp
            vv = 0.0
            aa = 0.0
            ff = 0.0
            for d in range(3):
                vv += st[1, d] * st[1, d]
                aa += st[2, d] * st[2, d]
                fd = st[2, d] + (prm.g if d == 2 else 0.0)
                ff += fd * fd
            fn = math.sqrt(ff)
            fz = st[2, 2] + prm.g
            for v in (vc, math.sqrt(vv) - prm.v_max, math.sqrt(aa) - prm.a_max,
                      fn - prm.thrust_max, prm.thrust_min - fn, prm.cos_tilt * fn - fz):
                if v > worst:
                    worst = v
    return worst


@jitable
def _finite(a) -> bool:
    for v in a.ravel():
        if not math.isfinite(v):
            return False
    return True


@jitable
def lbfgs(x, n_pieces, head, tail, centers, half, prm):
    """Minimise J from x (n,) in place with L-BFGS and a Lewis–Overton weak-Wolfe line search.
    Returns (J, energy, iterations, evaluations, status)."""
    n = x.shape[0]
    n6 = 6 * n_pieces
    ab = np.empty((n6, 2 * minco.BAND + 1))
    c = np.empty((n6, 3))
    gc = np.empty((n6, 3))
    T = np.empty(n_pieces)
    gT = np.empty(n_pieces)
    gq = np.empty((n_pieces - 1, 3))
    st = np.empty((4, 3))
    wv = np.empty(3)
    wa = np.empty(3)
    g = np.empty(n)
    g_new = np.empty(n)
    x_new = np.empty(n)
    d = np.empty(n)
    m = prm.memory
    S = np.zeros((m, n))
    Y = np.zeros((m, n))
    rho_s = np.zeros(m)
    alpha = np.zeros(m)
    hist = np.empty(prm.past + 1)
    lu_count, lu_index = minco.lu_pattern(n_pieces)
    if not (_finite(x) and _finite(head) and _finite(tail) and _finite(centers)
            and _finite(half)):
        return math.inf, math.inf, 0, 0, NOT_FINITE
    f, e = cost_grad(x, n_pieces, head, tail, centers, half, prm, ab, c, gc, T, gT, gq, st,
                     wv, wa, g, lu_count, lu_index)
    evals = 1
    if not (math.isfinite(f) and _finite(g)):
        return math.inf, math.inf, 0, evals, NOT_FINITE
    n_mem = 0
    head_mem = 0
    status = MAX_ITER
    it = 0
    hist[0] = f
    while it < prm.max_iterations:
        gmax = 0.0
        for k in range(n):
            gmax = max(gmax, abs(g[k]))
        if gmax <= prm.grad_tol * max(1.0, abs(f)):
            status = CONVERGED_GRAD
            break
        # two-loop recursion: d = −H g
        for k in range(n):
            d[k] = -g[k]
        for jj in range(n_mem):
            j = (head_mem - 1 - jj) % m
            a = 0.0
            for k in range(n):
                a += S[j, k] * d[k]
            a *= rho_s[j]
            alpha[j] = a
            for k in range(n):
                d[k] -= a * Y[j, k]
        if n_mem > 0:
            j = (head_mem - 1) % m
            yy = 0.0
            for k in range(n):
                yy += Y[j, k] * Y[j, k]
            gamma = 1.0 / (rho_s[j] * yy)
            for k in range(n):
                d[k] *= gamma
        else:
            gamma = 1.0 / max(gmax, 1.0)  # first step: at most a unit move
            for k in range(n):
                d[k] *= gamma
        for jj in range(n_mem):
            j = (head_mem - n_mem + jj) % m
            b = 0.0
            for k in range(n):
                b += Y[j, k] * d[k]
            b *= rho_s[j]
            for k in range(n):
                d[k] += S[j, k] * (alpha[j] - b)
        dg0 = 0.0
        for k in range(n):
            dg0 += d[k] * g[k]
        if not dg0 < 0.0:  # not a descent direction: restart from steepest descent
            n_mem = 0
            for k in range(n):
                d[k] = -g[k] / max(gmax, 1.0)
            dg0 = 0.0
            for k in range(n):
                dg0 += d[k] * g[k]
        # Lewis–Overton bracketing / bisection for the weak Wolfe conditions
        step = 1.0
        lo = 0.0
        hi = math.inf
        accepted = False
        f_new = f
        e_new = e
        for _ in range(prm.max_linesearch):
            for k in range(n):
                x_new[k] = x[k] + step * d[k]
            f_new, e_new = cost_grad(x_new, n_pieces, head, tail, centers, half, prm, ab, c,
                                     gc, T, gT, gq, st, wv, wa, g_new, lu_count, lu_index)
            evals += 1
            dg = 0.0
            for k in range(n):
                dg += d[k] * g_new[k]
            if not math.isfinite(f_new) or not math.isfinite(dg) \
                    or f_new > f + ARMIJO_C1 * step * dg0:
                hi = step
            elif dg < WOLFE_C2 * dg0:
                lo = step
            else:
                accepted = True
                break
            if hi < math.inf:
                step = 0.5 * (lo + hi)
            else:
                step *= 2.0
            if hi < math.inf and hi - lo <= 1e-16 * max(1.0, hi):
                break
        if not accepted:
            if lo > 0.0:  # fall back to the best Armijo point
                for k in range(n):
                    x_new[k] = x[k] + lo * d[k]
                f_new, e_new = cost_grad(x_new, n_pieces, head, tail, centers, half, prm, ab,
                                         c, gc, T, gT, gq, st, wv, wa, g_new, lu_count,
                                         lu_index)
                evals += 1
            else:
                status = LINESEARCH_FAILED
                break
        # memory update
        j = head_mem % m
        sy = 0.0
        for k in range(n):
            S[j, k] = x_new[k] - x[k]
            Y[j, k] = g_new[k] - g[k]
            sy += S[j, k] * Y[j, k]
        if sy > 1e-16:
            rho_s[j] = 1.0 / sy
            head_mem = (head_mem + 1) % m
            n_mem = min(n_mem + 1, m)
        for k in range(n):
            x[k] = x_new[k]
            g[k] = g_new[k]
        f = f_new
        e = e_new
        it += 1
        hist[it % (prm.past + 1)] = f
        if it >= prm.past:
            f_old = hist[(it - prm.past) % (prm.past + 1)]
            if f_old - f <= prm.rel_cost_tol * max(1.0, abs(f)):
                status = CONVERGED_COST
                break
    if not math.isfinite(f):
        return math.inf, math.inf, it, evals, NOT_FINITE
    return f, e, it, evals, status


@jitable
def _solve_into(x, n_pieces, head, tail, centers, half, prm, T, c):
    """Solve one problem in place (x (n,)); fill T (N,) and c (6N, 3) of the result;
    → (J, energy, iterations, evaluations, status, max_violation)."""
    f, e, it, ev, status = lbfgs(x, n_pieces, head, tail, centers, half, prm)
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
    if not (_finite(c) and math.isfinite(viol)):
        return math.inf, math.inf, it, ev, NOT_FINITE, math.inf
    return f, e, it, ev, status, viol


@jitable
def _T_to_tau(T: float) -> float:
    """Scalar :func:`e2eplan.traj.timemap.T_to_tau` (T > 0)."""
    if T > 1.0:
        return math.sqrt(2.0 * T - 1.0) - 1.0
    return 1.0 - math.sqrt(max(2.0 / T - 1.0, 0.0))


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
        x[nq + i] = _T_to_tau(T0 - prm.duration_floor)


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


@njit(cache=True)
def plan_batch_serial(x, warm, n_pieces, head, tail, centers, half, prm, init_speed,
                      init_duration_min, T, c, cost, energy, iters, evals, status, viol):
    """:func:`plan_batch` on the calling thread only (small batches)."""
    for b in range(x.shape[0]):
        f, e, it, ev, s, v = _plan_into(x[b], warm, n_pieces, head[b], tail[b], centers[b],
                                        half[b], prm, init_speed, init_duration_min, T[b],
                                        c[b])
        cost[b] = f
        energy[b] = e
        iters[b] = it
        evals[b] = ev
        status[b] = s
        viol[b] = v


@njit(cache=True, parallel=True)
def plan_batch(x, warm, n_pieces, head, tail, centers, half, prm, init_speed,
               init_duration_min, T, c, cost, energy, iters, evals, status, viol):
    """Compiled batch of :func:`_plan_into`, problems in parallel (prange), no Python per
    problem: x (B, n) in and out; head, tail (B, 3, 3); centers, half (B, M, 3); T (B, N),
    c (B, 6N, 3) and the (B,) outputs filled."""
    for b in prange(x.shape[0]):
        f, e, it, ev, s, v = _plan_into(x[b], warm, n_pieces, head[b], tail[b], centers[b],
                                        half[b], prm, init_speed, init_duration_min, T[b],
                                        c[b])
        cost[b] = f
        energy[b] = e
        iters[b] = it
        evals[b] = ev
        status[b] = s
        viol[b] = v


@njit(cache=True)
def objective(x, n_pieces, head, tail, centers, half, prm):
    """Compiled J(x) and ∇J(x) of one problem: → (J, energy, grad (n,))."""
    n6 = 6 * n_pieces
    grad = np.empty(x.shape[0])
    f, e = cost_grad(x, n_pieces, head, tail, centers, half, prm,
                     np.empty((n6, 2 * minco.BAND + 1)), np.empty((n6, 3)), np.empty((n6, 3)),
                     np.empty(n_pieces), np.empty(n_pieces), np.empty((n_pieces - 1, 3)),
                     np.empty((4, 3)), np.empty(3), np.empty(3), grad,
                     *minco.lu_pattern(n_pieces))
    return f, e, grad


_SOURCES = ("opt/kernels.py", "opt/constants.py", "traj/banded.py", "traj/minco.py",
            "traj/poly.py", "traj/timemap.py")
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
            for p in cache_dir.glob("kernels.*.nb[ic]"):
                p.unlink(missing_ok=True)
        cache_dir.mkdir(exist_ok=True)
        tmp = stamp.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(digest.hexdigest())
        tmp.replace(stamp)
    except OSError:  # read-only install: numba then recompiles in memory or uses its own dir
        pass


@njit(cache=True, parallel=True)
def dense_check_batch(n_pieces, coeffs, T, head, centers, half, prm, viol):
    """coeffs (B, 6N, 3), T (B, N), head (B, 3, 3), centers, half (B, M, 3) → viol (B,)
    filled with :func:`dense_violation` (inf where not finite)."""
    for b in prange(coeffs.shape[0]):
        if _finite(coeffs[b]) and _finite(T[b]):
            viol[b] = dense_violation(n_pieces, coeffs[b], T[b], head[b], centers[b],
                                      half[b], prm, np.empty((4, 3)))
        else:
            viol[b] = math.inf
