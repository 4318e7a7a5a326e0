"""MINCO, s = 3 (minimum jerk): (q, T) → quintic coefficients in O(N), energy and its adjoint.

Unknowns: the (6N, 3) stacked coefficients, row 6i + k ↔ ``coeffs[i, k]``. The linear system
A(T) c = b(head, tail, q) has these rows (GCOPTER's order, which needs no pivoting):

* 0, 1, 2: head position, velocity, acceleration at t = 0 of piece 0;
* per joint i (between pieces i and i+1), rows 6i+3 … 6i+8: jerk continuity, snap continuity,
  waypoint position p_i(T_i) = q_i, then position, velocity, acceleration continuity;
* 6N−3, 6N−2, 6N−1: tail position, velocity, acceleration at t = T_{N−1} of the last piece.

A is banded with lower and upper bandwidth :data:`BAND` = 6. Every row is a derivative row
β_k(T_i)·c_i (minus a constant on the next piece), so ∂(row)/∂T_i = β_{k+1}(T_i)·c_i; that is
all the adjoint needs: for J(c(q, T), T), with the adjoint ν = A⁻ᵀ ∂J/∂c, ∂J/∂q_i = ν_{6i+5} and
∂J/∂T_i = ∂J/∂T_i|explicit − Σ_rows ν_r·β_{k+1}(T_i)·c_i.

The loop-style functions (``fill_*``, ``energy_partials``, ``propagate_grad``) compile
unchanged under numba (the fast path of :mod:`e2eplan.opt` jits them); the array functions
(:func:`coefficients`, :func:`energy`, :func:`energy_grad`) are the plain numpy reference.
"""

from __future__ import annotations

import numpy as np

from e2eplan.traj._jit import inline_jitable, jitable

from e2eplan.traj import banded
from e2eplan.traj.poly import FALLING, NCOEF

BAND = 6
"""Lower and upper bandwidth of A(T)."""

JOINT_ROWS = np.array([[3, -6.0, 3], [4, -24.0, 4], [0, 0.0, -1], [0, -1.0, 0],
                       [1, -1.0, 1], [2, -2.0, 2]])
"""(6, 3) per joint row: derivative order k, factor on the next piece's coefficient, its index
(−1: none, the waypoint row). Row 6i+3+r of the system."""


@jitable
def deriv_row(t: float, k: int, out: np.ndarray) -> None:
    """out (6,) ← β_k(t): d^k/dt^k of [1, t, …, t^5] (loop style, numba-safe)."""
    for n in range(NCOEF):
        if n < k:
            out[n] = 0.0
        else:
            v = FALLING[k, n]
            for _ in range(n - k):
                v *= t
            out[n] = v


@jitable
def fill_system(T: np.ndarray, ab: np.ndarray) -> None:
    """T (N,) → ab (6N, 2·BAND+1) band storage of A(T) (overwritten)."""
    n_pieces = T.shape[0]
    p = BAND
    ab[:, :] = 0.0
    row = np.empty(NCOEF)
    ab[0, p] = 1.0
    ab[1, p] = 1.0
    ab[2, p] = 2.0
    for i in range(n_pieces - 1):
        for r in range(6):
            k = int(JOINT_ROWS[r, 0])
            ri = 6 * i + 3 + r
            deriv_row(T[i], k, row)
            for n in range(NCOEF):
                ab[ri, p + 6 * i + n - ri] = row[n]
            nxt = int(JOINT_ROWS[r, 2])
            if nxt >= 0:
                ab[ri, p + 6 * (i + 1) + nxt - ri] = JOINT_ROWS[r, 1]
    last = n_pieces - 1
    for k in range(3):
        ri = 6 * n_pieces - 3 + k
        deriv_row(T[last], k, row)
        for n in range(NCOEF):
            ab[ri, p + 6 * last + n - ri] = row[n]


@jitable
def fill_rhs(head: np.ndarray, tail: np.ndarray, q: np.ndarray, b: np.ndarray) -> None:
    """head, tail (3, 3) rows p, v, a; q (N−1, 3) → b (6N, 3) (overwritten)."""
    n_rows = b.shape[0]
    b[:, :] = 0.0
    for d in range(3):
        for k in range(3):
            b[k, d] = head[k, d]
            b[n_rows - 3 + k, d] = tail[k, d]
        for i in range(q.shape[0]):
            b[6 * i + 5, d] = q[i, d]


@jitable
def time_powers(t: float):
    """(t, t², t³, t⁴, t⁵) of a piece's duration, for the energy's polynomials in T."""
    t2 = t * t
    t3 = t2 * t
    t4 = t2 * t2
    return t, t2, t3, t4, t4 * t


@jitable
def energy_partials(c: np.ndarray, T: np.ndarray, grad_c: np.ndarray,
                    grad_T: np.ndarray) -> float:
    """c (6N, 3), T (N,) → E = Σ_i ∫₀^{T_i} ‖jerk‖² dt; adds ∂E/∂c to grad_c and ∂E/∂T|c to
    grad_T (explicit partials, before the adjoint)."""
    e = 0.0
    for i in range(T.shape[0]):
        t1, t2, t3, t4, t5 = time_powers(T[i])
        dt = 0.0
        for d in range(3):
            c3 = c[6 * i + 3, d]
            c4 = c[6 * i + 4, d]
            c5 = c[6 * i + 5, d]
            e += (36.0 * c3 * c3 * t1 + 144.0 * c3 * c4 * t2 + 192.0 * c4 * c4 * t3
                  + 240.0 * c3 * c5 * t3 + 720.0 * c4 * c5 * t4 + 720.0 * c5 * c5 * t5)
            grad_c[6 * i + 3, d] += 72.0 * c3 * t1 + 144.0 * c4 * t2 + 240.0 * c5 * t3
            grad_c[6 * i + 4, d] += 144.0 * c3 * t2 + 384.0 * c4 * t3 + 720.0 * c5 * t4
            grad_c[6 * i + 5, d] += 240.0 * c3 * t3 + 720.0 * c4 * t4 + 1440.0 * c5 * t5
            dt += (36.0 * c3 * c3 + 288.0 * c3 * c4 * t1 + 576.0 * c4 * c4 * t2
                   + 720.0 * c3 * c5 * t2 + 2880.0 * c4 * c5 * t3 + 3600.0 * c5 * c5 * t4)
        grad_T[i] += dt
    return e


@inline_jitable
def _row_term(c: np.ndarray, grad_c: np.ndarray, t: float, i: int, k: int, ri: int,
              row: np.ndarray) -> float:
    """νᵀ (∂A/∂T_i) c of one row ri of A that holds β_k(T_i) of piece i: Σ_d ν[ri, d] ·
    β_{k+1}(T_i)·c_i[:, d] (ν = grad_c, the adjoint; row (6,) work)."""
    deriv_row(t, k + 1, row)
    s = 0.0
    for d in range(3):
        v = 0.0
        for n in range(NCOEF):
            v += row[n] * c[6 * i + n, d]
        s += grad_c[ri, d] * v
    return s


@jitable
def propagate_grad(ab_lu: np.ndarray, T: np.ndarray, c: np.ndarray, grad_c: np.ndarray,
                   grad_T: np.ndarray, grad_q: np.ndarray) -> None:
    """Adjoint of c = A(T)⁻¹ b(q): given ∂J/∂c in grad_c (6N, 3) and explicit ∂J/∂T in grad_T,
    leave the adjoint ν = A⁻ᵀ ∂J/∂c in grad_c (ν rows 0–2 / 6N−3… are ∂J/∂head / ∂J/∂tail), write ∂J/∂q
    (N−1, 3) to grad_q and add the implicit part to grad_T. ab_lu: :func:`banded.factor` of A."""
    banded.solve_transposed(ab_lu, BAND, BAND, grad_c)
    propagate_adjoint(T, c, grad_c, grad_T, grad_q)


@jitable
def propagate_adjoint(T: np.ndarray, c: np.ndarray, adjoint: np.ndarray, grad_T: np.ndarray,
                      grad_q: np.ndarray) -> None:
    """The second half of :func:`propagate_grad`: given the adjoint ν = A⁻ᵀ ∂J/∂c (6N, 3),
    write ∂J/∂q to grad_q and add the implicit part −νᵀ (∂A/∂T) c to grad_T."""
    n_pieces = T.shape[0]
    grad_c = adjoint
    row = np.empty(NCOEF)
    for i in range(n_pieces - 1):
        for d in range(3):
            grad_q[i, d] = grad_c[6 * i + 5, d]
        for r in range(6):
            grad_T[i] -= _row_term(c, grad_c, T[i], i, int(JOINT_ROWS[r, 0]), 6 * i + 3 + r, row)
    last = n_pieces - 1
    for k in range(3):
        grad_T[last] -= _row_term(c, grad_c, T[last], last, k, 6 * n_pieces - 3 + k, row)


def _check(head, tail, q, T):
    head = np.asarray(head, dtype=float)
    tail = np.asarray(tail, dtype=float)
    T = np.atleast_1d(np.asarray(T, dtype=float))
    q = np.asarray(q, dtype=float).reshape(-1, 3)
    if head.shape != (3, 3) or tail.shape != (3, 3):
        raise ValueError(f"head and tail must be (3, 3) rows p, v, a; got {head.shape}, {tail.shape}")
    if T.ndim != 1 or q.shape != (T.shape[0] - 1, 3):
        raise ValueError(f"need T (N,) and q (N-1, 3); got T {T.shape}, q {q.shape}")
    return head, tail, q, T


def factored_system(T: np.ndarray) -> np.ndarray:
    """T (N,) → the LU factors of A(T) in band storage (6N, 13)."""
    T = np.asarray(T, dtype=float)
    ab = np.empty((6 * T.shape[0], 2 * BAND + 1))
    fill_system(T, ab)
    banded.factor(ab, BAND, BAND)
    return ab


def coefficients(head: np.ndarray, tail: np.ndarray, q: np.ndarray, T: np.ndarray) -> np.ndarray:
    """head, tail (3, 3) rows p, v, a; q (N−1, 3); T (N,) > 0 → coeffs (N, 6, 3), ascending in
    local time: the minimum-jerk trajectory through q with durations T (banded solve, O(N))."""
    head, tail, q, T = _check(head, tail, q, T)
    ab = factored_system(T)
    b = np.empty((6 * T.shape[0], 3))
    fill_rhs(head, tail, q, b)
    banded.solve(ab, BAND, BAND, b)
    return b.reshape(T.shape[0], NCOEF, 3)


def energy(coeffs: np.ndarray, T: np.ndarray) -> float:
    """coeffs (N, 6, 3), T (N,) → ∫₀^ΣT ‖jerk‖² dt."""
    T = np.asarray(T, dtype=float)
    c = np.asarray(coeffs, dtype=float).reshape(-1, 3)
    return float(energy_partials(c, T, np.zeros_like(c), np.zeros_like(T)))


def energy_grad(head: np.ndarray, tail: np.ndarray, q: np.ndarray,
                T: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """→ (E, ∂E/∂q (N−1, 3), ∂E/∂T (N,)) of the MINCO trajectory, exact, by the adjoint."""
    head, tail, q, T = _check(head, tail, q, T)
    ab = factored_system(T)
    c = np.empty((6 * T.shape[0], 3))
    fill_rhs(head, tail, q, c)
    banded.solve(ab, BAND, BAND, c)
    grad_c = np.zeros_like(c)
    grad_T = np.zeros_like(T)
    e = energy_partials(c, T, grad_c, grad_T)
    grad_q = np.zeros_like(q)
    propagate_grad(ab, T, c, grad_c, grad_T, grad_q)
    return float(e), grad_q, grad_T


# --- sparse LU of A(T): the fast path's factor and solves -------------------------------------
#
# A(T)'s non-zeros sit at fixed places whatever T > 0 (each entry is a FALLING factor times a
# power of T, or a constant), and so do those of its LU factors. Of the (6N, 13) band, the
# factors fill about 40 % (N = 4: 129 of 312). :func:`lu_pattern` lists them once;
# :func:`factor_sparse`, :func:`solve_sparse` and :func:`solve_transposed_sparse` then touch
# only those, in the order :func:`banded.factor` / ``solve`` / ``solve_transposed`` do, so the
# results are the same numbers (the skipped terms are products with structural zeros).

L_COL, U_ROW, U_COL, L_ROW = 0, 1, 2, 3
"""Lists of :func:`lu_pattern`: below-diagonal rows of column k of L, above-diagonal columns
of row k of U, above-diagonal rows of column k of U, below-diagonal columns of row k of L."""


@jitable
def lu_pattern(n_pieces: int):
    """→ (count (4, 6N), index (4, 6N, BAND)) int64: for each list kind (:data:`L_COL` …) and
    row / column k, how many structural non-zeros the LU factors of A(T) have there and their
    column / row indices, ascending (symbolic elimination of the pattern of A at T = 1)."""
    n = 6 * n_pieces
    p = BAND
    ab = np.empty((n, 2 * p + 1))
    fill_system(np.ones(n_pieces), ab)
    nz = np.zeros((n, n), dtype=np.bool_)
    for i in range(n):
        for k in range(2 * p + 1):
            j = i + k - p
            if 0 <= j < n and ab[i, k] != 0.0:
                nz[i, j] = True
    for k in range(n):  # symbolic elimination, same loop as banded.factor
        for i in range(k + 1, min(k + p, n - 1) + 1):
            if nz[i, k]:
                for j in range(k + 1, min(k + p, n - 1) + 1):
                    if nz[k, j]:
                        nz[i, j] = True
    count = np.zeros((4, n), dtype=np.int64)
    index = np.zeros((4, n, p), dtype=np.int64)
    for k in range(n):
        for m in range(max(0, k - p), min(k + p, n - 1) + 1):
            if m > k and nz[m, k]:
                index[L_COL, k, count[L_COL, k]] = m
                count[L_COL, k] += 1
            if m > k and nz[k, m]:
                index[U_ROW, k, count[U_ROW, k]] = m
                count[U_ROW, k] += 1
            if m < k and nz[m, k]:
                index[U_COL, k, count[U_COL, k]] = m
                count[U_COL, k] += 1
            if m < k and nz[k, m]:
                index[L_ROW, k, count[L_ROW, k]] = m
                count[L_ROW, k] += 1
    return count, index


@jitable
def factor_sparse(ab: np.ndarray, count: np.ndarray, index: np.ndarray) -> None:
    """In place: ab (6N, 13) ← its LU factors, as :func:`banded.factor` (band ``BAND``)."""
    p = BAND
    for k in range(ab.shape[0] - 1):
        inv = ab[k, p]
        for a in range(count[L_COL, k]):
            i = index[L_COL, k, a]
            lik = ab[i, p + k - i] / inv
            ab[i, p + k - i] = lik
            for b in range(count[U_ROW, k]):
                j = index[U_ROW, k, b]
                ab[i, p + j - i] -= lik * ab[k, p + j - k]


@inline_jitable
def _sweep(ab: np.ndarray, count: np.ndarray, index: np.ndarray, rhs: np.ndarray, kind: int,
           forward: bool, divide: bool, transposed: bool) -> None:
    """One substitution sweep with a :func:`factor_sparse` factor, in place on rhs (6N, 3):
    for j = 0 … 6N−1 (``forward``) or back down, r = rhs[j] (÷ the diagonal and written back
    when ``divide``), then rhs[i] −= a·r for the stored entries i of ``index[kind, j]``, a from
    column j of the factor (ab[i, p + j − i]) or, ``transposed``, from its row j."""
    p = BAND
    n = ab.shape[0]
    for jj in range(n):
        j = jj if forward else n - 1 - jj
        r0 = rhs[j, 0]
        r1 = rhs[j, 1]
        r2 = rhs[j, 2]
        if divide:
            inv = 1.0 / ab[j, p]
            r0 = r0 * inv
            r1 = r1 * inv
            r2 = r2 * inv
            rhs[j, 0] = r0
            rhs[j, 1] = r1
            rhs[j, 2] = r2
        for a in range(count[kind, j]):
            i = index[kind, j, a]
            f = ab[j, p + i - j] if transposed else ab[i, p + j - i]
            rhs[i, 0] -= f * r0
            rhs[i, 1] -= f * r1
            rhs[i, 2] -= f * r2


@jitable
def solve_sparse(ab: np.ndarray, count: np.ndarray, index: np.ndarray,
                 rhs: np.ndarray) -> None:
    """In place: rhs (6N, 3) ← A⁻¹ rhs, ab from :func:`factor_sparse` (as :func:`banded.solve`):
    L (unit diagonal) forward by its columns, then U backward by its columns."""
    _sweep(ab, count, index, rhs, L_COL, True, False, False)
    _sweep(ab, count, index, rhs, U_COL, False, True, False)


@jitable
def solve_transposed_sparse(ab: np.ndarray, count: np.ndarray, index: np.ndarray,
                            rhs: np.ndarray) -> None:
    """In place: rhs (6N, 3) ← A⁻ᵀ rhs, ab from :func:`factor_sparse` (as
    :func:`banded.solve_transposed`): Uᵀ forward by U's rows, then Lᵀ backward by L's rows."""
    _sweep(ab, count, index, rhs, U_ROW, True, True, True)
    _sweep(ab, count, index, rhs, L_ROW, False, False, True)
