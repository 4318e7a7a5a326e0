"""numba fast path of the corridor optimizer: the objective with its gradient, and the drivers.

Loop-style code, one problem at a time: one full solve (N = 4, λ = 5) is a few hundred
objective evaluations of a 24-row banded system and ~40 samples, so Python's per-call overhead
(not arithmetic) would dominate; here it is compiled once (``cache=True``, on the first call,
never at import) and batches run over row ranges on threads (:mod:`e2eplan.opt.rows`). The generic L-BFGS is
:mod:`e2eplan.opt.lbfgs`, the dense check :mod:`e2eplan.opt.dense`; the penalty terms and the
roles of the samples come from :mod:`e2eplan.opt.penalties` (their scalar twins), the same
bodies as the numpy reference (:mod:`e2eplan.opt.objective`) and the torch objective
(:mod:`e2eplan.opt.objective_torch`); the tests hold the three equal.

The differentiable layer's CPU path uses the same objective for its implicit derivative:
:func:`param_grad_jvp` (∂/∂φ [vᵀ∇ₓJ], φ = head, tail, cube centres and half extents: the
exact mixed second derivative), driven by :func:`finish_batch` and :func:`implicit_vjp_batch`; :func:`energy_batch`
is the trajectory energy with its gradient. Held equal to torch autograd by tests/opt.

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

from e2eplan.kernel import kernel
from e2eplan.opt.constants import NORM_EPS, NOT_FINITE
from e2eplan.opt.dense import dense_violation
from e2eplan.opt.lbfgs import finite, make_lbfgs
from e2eplan.opt.newton import cholesky_solve, make_newton, shifted_cholesky
from e2eplan.opt.penalties import (cube_axis_dd_s, cube_axis_s, cube_axis_sides_s,
                                   norm_limit_hvp_s, norm_limit_s, prev_cube, sample_role,
                                   thrust_hvp_s, thrust_s, tilt_hvp_s, tilt_s)
from e2eplan.traj import banded, minco, timemap
from e2eplan.traj._jit import inline_jitable, jitable
from e2eplan.traj.poly import NCOEF, add_basis_row, derivs_at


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


@inline_jitable
def sample_cubes(st, centers, half, k: int, point: bool, prev: bool, this: bool, head_in: bool,
                 prm):
    """The cubes of one penalty sample (position st[0], role from
    :func:`~e2eplan.opt.penalties.sample_role`) → (kp, out_k, out_p): the between-points
    sample's previous cube kp (−1 for none, :func:`~e2eplan.opt.penalties.prev_cube`) and
    whether the sample lies outside cube k (when it is k's point or between-points sample) and
    outside cube kp, each shrunk by cube_margin. Inlined (a call passing the arrays costs
    ~100 ns of reference counting, as much as the rest of the sample, and almost every sample
    is inside its cubes: penalty and gradient 0)."""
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
    return kp, out_k, out_p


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
            kp, out_k, out_p = sample_cubes(st, centers, half, k, point, prev, this, head_in, prm)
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
    centers, half (M, 3), prm, work) with work = :func:`work_arrays` of N. Afterwards
    work[1] holds the coefficients c (6N, 3), work[2] the adjoint ν = A⁻ᵀ ∂J/∂c (rows 0–2:
    ∂J/∂head, rows 6N−3…: ∂J/∂tail) and work[3] the durations T (N,)."""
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


@kernel()
def polish_batch(lo, hi, x, n_pieces, head, tail, centers, half, prm, steps, grad_tol, damping,
                 H, cost, energy, taken, grad_norm, status):
    """Damped Newton (:func:`newton`) on the rows lo..hi−1 of B problems from x (B, n) (in
    place): H (B, n, n) ← the Hessian at the returned x; cost, energy, grad_norm (B,) and taken,
    status (B,) int64; a row whose input is not finite: inf, 0 steps, NOT_FINITE, H = I. Rows
    over threads: :func:`e2eplan.opt.rows.run_rows`."""
    for b in range(lo, hi):
        if (finite(x[b]) and finite(head[b]) and finite(tail[b]) and finite(centers[b])
                and finite(half[b])):
            data = (n_pieces, head[b], tail[b], centers[b], half[b], prm, work_arrays(n_pieces))
            cost[b], energy[b], taken[b], grad_norm[b], status[b] = newton(
                x[b], data, steps, grad_tol, damping, H[b])
            continue
        cost[b], energy[b], taken[b], grad_norm[b], status[b] = math.inf, math.inf, 0, math.inf, NOT_FINITE
        for i in range(H.shape[1]):
            for k in range(H.shape[2]):
                H[b, i, k] = 1.0 if i == k else 0.0


@jitable
def _dA_products(T, Td, c, nu, Ac, ATnu):
    """For Ȧ = Σᵢ Ṫᵢ ∂A/∂Tᵢ: Ac (6N, 3) ← Ȧ c and ATnu (6N, 3) ← Ȧᵀ ν. Every T-dependent row
    of A is a derivative row β_k(Tᵢ)·cᵢ (:mod:`e2eplan.traj.minco`), so its derivative is
    β_{k+1}(Tᵢ)·cᵢ: the joint rows 6i+3… (orders ``JOINT_ROWS``) and the tail rows."""
    n_pieces = T.shape[0]
    n6 = 6 * n_pieces
    row = np.empty(NCOEF)
    Ac[:, :] = 0.0
    ATnu[:, :] = 0.0
    for i in range(n_pieces):
        if i < n_pieces - 1:
            first, count = 6 * i + 3, 6
        else:
            first, count = n6 - 3, 3
        for r in range(count):
            k = int(minco.JOINT_ROWS[r, 0]) if i < n_pieces - 1 else r
            ri = first + r
            minco.deriv_row(T[i], k + 1, row)
            for d in range(3):
                s = 0.0
                for n in range(NCOEF):
                    s += row[n] * c[6 * i + n, d]
                    ATnu[6 * i + n, d] += Td[i] * row[n] * nu[ri, d]
                Ac[ri, d] = Td[i] * s


@jitable
def _energy_partials_jvp(c, cd, T, Td, gcd) -> None:
    """gcd (6N, 3) += the derivative of :func:`e2eplan.traj.minco.energy_partials`' ∂E/∂c
    along (ċ = cd, Ṫ = Td) (its formulas differentiated once more)."""
    for i in range(T.shape[0]):
        t1, t2, t3, t4, t5 = minco.time_powers(T[i])
        td = Td[i]
        for d in range(3):
            c3, c4, c5 = c[6 * i + 3, d], c[6 * i + 4, d], c[6 * i + 5, d]
            e3, e4, e5 = cd[6 * i + 3, d], cd[6 * i + 4, d], cd[6 * i + 5, d]
            gcd[6 * i + 3, d] += (72.0 * e3 * t1 + 144.0 * e4 * t2 + 240.0 * e5 * t3
                                  + td * (72.0 * c3 + 288.0 * c4 * t1 + 720.0 * c5 * t2))
            gcd[6 * i + 4, d] += (144.0 * e3 * t2 + 384.0 * e4 * t3 + 720.0 * e5 * t4
                                  + td * (288.0 * c3 * t1 + 1152.0 * c4 * t2 + 2880.0 * c5 * t3))
            gcd[6 * i + 5, d] += (240.0 * e3 * t3 + 720.0 * e4 * t4 + 1440.0 * e5 * t5
                                  + td * (720.0 * c3 * t2 + 2880.0 * c4 * t3 + 7200.0 * c5 * t4))


@jitable
def _penalty_partials_jvp(n_pieces, c, cd, T, Td, head, centers, half, prm, gcd, gcen_d,
                          ghalf_d) -> None:
    """The derivative along (ċ = cd, Ṫ = Td) of :func:`penalty_partials`' ∂/∂c (added to gcd
    (6N, 3)) and of its partials in the cube centres and half extents (added to gcen_d,
    ghalf_d (M, 3)). The same samples, roles and membership tests as there; a sample at
    t = (j/K)·Tᵢ moves by ṫ = (j/K)·Ṫᵢ and its state by β(t)·ċᵢ + (next derivative)·ṫ."""
    lam = prm.lam
    ks = prm.limit_samples
    st = np.empty((4, 3))
    sd = np.empty((4, 3))
    wp, wv, wa = np.empty(3), np.empty(3), np.empty(3)
    wpd, wvd, wad = np.empty(3), np.empty(3), np.empty(3)
    pd, vd, ad = np.empty(3), np.empty(3), np.empty(3)
    tmp = np.empty(3)
    head_in = True
    for d in range(3):
        if abs(head[0, d] - centers[0, d]) > half[0, d]:
            head_in = False
    m = prm.cube_margin
    for i in range(n_pieces):
        for j in range(1, ks + 1):
            s = j / ks
            t = s * T[i]
            td = s * Td[i]
            derivs_at(c, i, t, st)
            derivs_at(cd, i, t, sd)
            for d in range(3):
                pd[d] = sd[0, d] + st[1, d] * td
                vd[d] = sd[1, d] + st[2, d] * td
                ad[d] = sd[2, d] + st[3, d] * td
                wp[d] = 0.0
                wv[d] = 0.0
                wa[d] = 0.0
                wpd[d] = 0.0
                wvd[d] = 0.0
                wad[d] = 0.0
            k, point, prev, this = sample_role(i, j, ks, lam)
            kp, out_k, out_p = sample_cubes(st, centers, half, k, point, prev, this, head_in, prm)
            for kk, out, w in ((k, out_k, prm.w_cube if point else prm.w_between), (kp, out_p, prm.w_between)):
                if out:
                    for d in range(3):
                        _, hi, lo = cube_axis_sides_s(st[0, d], centers[kk, d], half[kk, d] - m,
                                                      prm.mu_cube)
                        dhi, dlo = cube_axis_dd_s(st[0, d], centers[kk, d], half[kk, d] - m,
                                                  prm.mu_cube)
                        wp[d] += w * (hi - lo)
                        wpd[d] += w * (dhi + dlo) * pd[d]
                        gcen_d[kk, d] -= w * (dhi + dlo) * pd[d]
                        ghalf_d[kk, d] += w * (dlo - dhi) * pd[d]
            if not _within_limits(st, prm):
                _, vx, vy, vz = norm_limit_s(st[1, 0], st[1, 1], st[1, 2], prm.pen_v_max, prm.mu_dyn)
                hx, hy, hz = norm_limit_hvp_s(st[1, 0], st[1, 1], st[1, 2], prm.pen_v_max,
                                              prm.mu_dyn, vd[0], vd[1], vd[2])
                wv[0], wv[1], wv[2] = prm.w_speed * vx, prm.w_speed * vy, prm.w_speed * vz
                wvd[0], wvd[1], wvd[2] = prm.w_speed * hx, prm.w_speed * hy, prm.w_speed * hz
                a0, a1, a2 = st[2, 0], st[2, 1], st[2, 2]
                _, ax, ay, az = norm_limit_s(a0, a1, a2, prm.pen_a_max, prm.mu_dyn)
                _, fx, fy, fz = thrust_s(a0, a1, a2, prm.g, prm.pen_thrust_min, prm.pen_thrust_max,
                                         prm.mu_dyn)
                _, tx, ty, tz = tilt_s(a0, a1, a2, prm.g, prm.pen_cos_tilt, prm.mu_dyn)
                wa[0] = prm.w_acc * ax + prm.w_thrust * fx + prm.w_tilt * tx
                wa[1] = prm.w_acc * ay + prm.w_thrust * fy + prm.w_tilt * ty
                wa[2] = prm.w_acc * az + prm.w_thrust * fz + prm.w_tilt * tz
                tmp[0], tmp[1], tmp[2] = norm_limit_hvp_s(a0, a1, a2, prm.pen_a_max, prm.mu_dyn,
                                                          ad[0], ad[1], ad[2])
                for d in range(3):
                    wad[d] += prm.w_acc * tmp[d]
                tmp[0], tmp[1], tmp[2] = thrust_hvp_s(a0, a1, a2, prm.g, prm.pen_thrust_min,
                                                      prm.pen_thrust_max, prm.mu_dyn, ad[0],
                                                      ad[1], ad[2])
                for d in range(3):
                    wad[d] += prm.w_thrust * tmp[d]
                tmp[0], tmp[1], tmp[2] = tilt_hvp_s(a0, a1, a2, prm.g, prm.pen_cos_tilt,
                                                    prm.mu_dyn, ad[0], ad[1], ad[2])
                for d in range(3):
                    wad[d] += prm.w_tilt * tmp[d]
            # ∂/∂c = Σ_k β_k(t)·w_k  →  derivative Σ_k β_k(t)·ẇ_k + β_{k+1}(t)·ṫ·w_k
            for order, w3, w3d in ((0, wp, wpd), (1, wv, wvd), (2, wa, wad)):
                if w3[0] != 0.0 or w3[1] != 0.0 or w3[2] != 0.0 or w3d[0] != 0.0 \
                        or w3d[1] != 0.0 or w3d[2] != 0.0:
                    add_basis_row(gcd, i, t, order, w3d)
                    for d in range(3):
                        tmp[d] = td * w3[d]
                    add_basis_row(gcd, i, t, order + 1, tmp)


@jitable
def param_grad_jvp(x, v, data, grad, gh_d, gt_d, gcen_d, ghalf_d):
    """The derivative of ∂J/∂φ along v (n,) in x, exactly (forward mode by hand):
    ∂/∂φ [vᵀ∇ₓJ] = D_v ∂J/∂φ into gh_d, gt_d (3, 3) (head, tail) and gcen_d, ghalf_d
    (M, 3). The chain: Ṫ = T'(τ)·v_τ; ċ = A⁻¹(ḃ − Ȧc) (ḃ the waypoint rows v_q); the
    derivative ġ of ∂J/∂c (energy and penalty partials); ν̇ = A⁻ᵀ(ġ − Ȧᵀν), whose head and
    tail rows are the head and tail parts; the penalties' and the tie's parts directly.
    → (J, energy) at x (∇ₓJ to grad)."""
    n_pieces, head, tail, centers, half, prm, work = data
    ab, c, nu, T, _, _, _, _, _, _, lu_count, lu_index = work
    f, e = cost_grad(x, data, grad)  # leaves c, ν = A⁻ᵀ∂J/∂c, T and the LU factors in work
    nq = 3 * (n_pieces - 1)
    n6 = 6 * n_pieces
    Td = np.empty(n_pieces)
    for i in range(n_pieces):
        Td[i] = timemap.dT_dtau_scalar(x[nq + i]) * v[nq + i]
    cd = np.empty((n6, 3))
    ATnu = np.empty((n6, 3))
    _dA_products(T, Td, c, nu, cd, ATnu)
    for r in range(n6):
        for d in range(3):
            cd[r, d] = -cd[r, d]
    for i in range(n_pieces - 1):
        for d in range(3):
            cd[6 * i + 5, d] += v[3 * i + d]
    minco.solve_sparse(ab, lu_count, lu_index, cd)
    gcd = np.zeros((n6, 3))
    gcen_d[:, :] = 0.0
    ghalf_d[:, :] = 0.0
    _energy_partials_jvp(c, cd, T, Td, gcd)
    _penalty_partials_jvp(n_pieces, c, cd, T, Td, head, centers, half, prm, gcd, gcen_d, ghalf_d)
    for r in range(n6):
        for d in range(3):
            gcd[r, d] -= ATnu[r, d]
    minco.solve_transposed_sparse(ab, lu_count, lu_index, gcd)
    for k in range(3):
        for d in range(3):
            gh_d[k, d] = gcd[k, d]
            gt_d[k, d] = gcd[n6 - 3 + k, d]
    lam = prm.lam
    for i in range(n_pieces - 1):
        for d in range(3):
            gcen_d[(i + 1) * lam - 1, d] -= 2.0 * prm.w_tie * v[3 * i + d]
    return f, e


@kernel()
def finish_batch(x, n_pieces, head, tail, centers, half, prm, damping, H, L, cost, energy,
                 grad, viol, step_ok):
    """What the layer reports and keeps at its solutions x (B, n), one thread (a few µs a
    problem): cost, energy (B,) = J and ∫‖jerk‖² at x (inf where the input is not finite);
    grad (B, n) = ∇ₓJ at x (NaN where the input is not finite); viol (B,) the dense check of
    the trajectory (:func:`dense_violation`, inf where its coefficients are not finite); L (B, n, n) the lower Cholesky factor of H + μI with
    μ = damping·max(1, max|diag H|) (:func:`~e2eplan.opt.newton.shifted_cholesky`); step_ok
    (B,) bool: that first shift was positive definite and the Newton step (H + μI)⁻¹∇J(x) is
    finite — the rule of :func:`e2eplan.opt.implicit.implicit_output`."""
    n = x.shape[1]
    s = np.empty(n)
    st = np.empty((4, 3))
    work = work_arrays(n_pieces)
    for b in range(x.shape[0]):
        step_ok[b] = False
        if not (finite(x[b]) and finite(head[b]) and finite(tail[b]) and finite(centers[b])
                and finite(half[b])):
            cost[b] = math.inf
            energy[b] = math.inf
            grad[b, :] = math.nan
            viol[b] = math.inf
            continue
        g = grad[b]
        data = (n_pieces, head[b], tail[b], centers[b], half[b], prm, work)
        f, e = cost_grad(x[b], data, g)
        cost[b] = f if math.isfinite(f) else math.inf
        energy[b] = e
        c, T = work[1], work[3]
        if finite(c) and finite(T):
            viol[b] = dense_violation(n_pieces, c, T, head[b], centers[b], half[b], prm, st)
        else:
            viol[b] = math.inf
        scale = 1.0
        for i in range(n):
            scale = max(scale, abs(H[b, i, i]))
        mu = shifted_cholesky(H[b], damping, L[b])
        if not mu <= damping * scale * (1.0 + 1e-12):
            continue
        cholesky_solve(L[b], g, s)
        step_ok[b] = finite(s)


@kernel()
def implicit_vjp_batch(x, grad_x, L, ok, n_pieces, head, tail, centers, half, prm, g_head,
                       g_tail, g_centers, g_half):
    """The implicit derivative's backward, one thread: for the upstream gradient grad_x
    (B, n) of the layer's x* (B, n), the gradient of the loss in the parameters,
    −∂/∂φ [vᵀ∇ₓJ(x*, φ)] with v = (H + μI)⁻¹ grad_x (L from :func:`finish_batch`), into
    g_head, g_tail (B, 3, 3), g_centers, g_half (B, M, 3); zero where ``ok`` (B,) is False
    (the rule of :func:`e2eplan.opt.implicit.implicit_output`, whose autograd graph of the
    objective this replaces: the mixed derivative is :func:`param_grad_jvp`, exact)."""
    B, n = x.shape
    M = centers.shape[1]
    v = np.empty(n)
    grad = np.empty(n)
    gh = np.empty((3, 3))
    gt = np.empty((3, 3))
    gc = np.empty((M, 3))
    gs = np.empty((M, 3))
    work = work_arrays(n_pieces)
    for b in range(B):
        g_head[b, :, :] = 0.0
        g_tail[b, :, :] = 0.0
        g_centers[b, :, :] = 0.0
        g_half[b, :, :] = 0.0
        if not ok[b]:
            continue
        cholesky_solve(L[b], grad_x[b], v)
        data = (n_pieces, head[b], tail[b], centers[b], half[b], prm, work)
        param_grad_jvp(x[b], v, data, grad, gh, gt, gc, gs)
        for i in range(3):
            for d in range(3):
                g_head[b, i, d] = -gh[i, d]
                g_tail[b, i, d] = -gt[i, d]
        for i in range(M):
            for d in range(3):
                g_centers[b, i, d] = -gc[i, d]
                g_half[b, i, d] = -gs[i, d]


@kernel()
def energy_batch(head, tail, q, T, energy, g_head, g_tail, g_q, g_T):
    """∫‖jerk‖² dt of B MINCO trajectories and its exact gradient, one thread: head, tail
    (B, 3, 3), q (B, N−1, 3), T (B, N) → energy (B,), g_head, g_tail (B, 3, 3), g_q (B, N−1, 3),
    g_T (B, N) (the adjoint of :func:`e2eplan.traj.minco.propagate_adjoint`; ∂E/∂head and
    ∂E/∂tail are the adjoint's first and last rows). NaN where an input row is not finite."""
    B, n_pieces = T.shape
    n6 = 6 * n_pieces
    ab = np.empty((n6, 2 * minco.BAND + 1))
    c = np.empty((n6, 3))
    gc = np.empty((n6, 3))
    lu_count, lu_index = minco.lu_pattern(n_pieces)
    for b in range(B):
        if not (finite(head[b]) and finite(tail[b]) and finite(q[b]) and finite(T[b])):
            energy[b] = math.nan
            g_head[b, :, :] = math.nan
            g_tail[b, :, :] = math.nan
            g_q[b, :, :] = math.nan
            g_T[b, :] = math.nan
            continue
        minco.fill_system(T[b], ab)
        minco.factor_sparse(ab, lu_count, lu_index)
        minco.fill_rhs(head[b], tail[b], q[b], c)
        minco.solve_sparse(ab, lu_count, lu_index, c)
        gc[:, :] = 0.0
        g_T[b, :] = 0.0
        energy[b] = minco.energy_partials(c, T[b], gc, g_T[b])
        minco.solve_transposed_sparse(ab, lu_count, lu_index, gc)
        minco.propagate_adjoint(T[b], c, gc, g_T[b], g_q[b])
        for k in range(3):
            for d in range(3):
                g_head[b, k, d] = gc[k, d]
                g_tail[b, k, d] = gc[n6 - 3 + k, d]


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


@kernel()
def plan_batch(lo, hi, x, warm, n_pieces, head, tail, centers, half, prm, init_speed,
               init_duration_min, T, c, cost, energy, iters, evals, status, viol):
    """Compiled batch of :func:`_plan_into` over the rows lo..hi−1, no Python per problem:
    x (B, n) in and out; head, tail (B, 3, 3); centers, half (B, M, 3); T (B, N), c (B, 6N, 3)
    and the (B,) outputs filled. Rows over threads: :func:`e2eplan.opt.rows.run_rows`."""
    for b in range(lo, hi):
        cost[b], energy[b], iters[b], evals[b], status[b], viol[b] = _plan_into(
            x[b], warm, n_pieces, head[b], tail[b], centers[b], half[b], prm, init_speed,
            init_duration_min, T[b], c[b])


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


