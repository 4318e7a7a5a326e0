"""The dense check after a solve: the largest violation of the cubes and limits.

``check_samples`` + 1 samples per piece (ends included). A sample between constraint points
k and k+1 must lie in either of their cubes (the union; the penalty asks more, see
:func:`e2eplan.opt.penalties.between_owner`); before the first point, in cube 0 (skipped when
the start is outside it); the limits are the true ones (no limit_margin) with exact norms.

One vectorised body, :func:`dense_terms` (numpy or torch through an
:class:`~e2eplan.ops.Ops`, batched; the objective's
:func:`e2eplan.opt.objective.dense_terms_batch` calls it for the numpy reference and the torch
check of the layer, :func:`e2eplan.opt.objective_torch.dense_violation`), and its jitable twin
:func:`dense_violation` for the kernels, held equal by a test.
"""

from __future__ import annotations

import math

import numpy as np

from e2eplan.kernel import kernel
from e2eplan.opt.lbfgs import finite
from e2eplan.traj.flatness import GRAVITY
from e2eplan.traj._jit import jitable
from e2eplan.traj.poly import derivs_at


def dense_grid(n_pieces: int, samples: int, lam: int):
    """The cube rule of the dense samples s = j/samples (j = 0..samples) of each piece, as
    numpy arrays (N, S): (k_hi, k_lo cube indices, between 0/1: the sample may use k_lo too,
    before_first 0/1: it lies before the first constraint point)."""
    s = np.arange(samples + 1) / samples
    u = np.arange(n_pieces)[:, None] * lam + s[None, :] * lam  # point k at u = k + 1
    k_hi = np.clip(np.ceil(u - 1e-9).astype(np.int64) - 1, 0, n_pieces * lam - 1)
    before = u - 1.0 < -1e-9
    between = (np.abs(u - np.round(u)) > 1e-9) & (k_hi >= 1) & ~before
    return k_hi, np.maximum(k_hi - 1, 0), between.astype(float), before.astype(float)


def limit_violations(vel, acc, limits, ops) -> dict:
    """vel, acc (..., 3) → violations (...,) by kind, exact norms: ``speed``, ``acc``,
    ``thrust_max``, ``thrust_min``, ``tilt`` (≤ 0 when satisfied; m/s or m/s²; the tilt's is
    cos θ_max ‖f‖ − f_z, f = a + g e_z)."""
    f = ops.stack([acc[..., 0], acc[..., 1], acc[..., 2] + GRAVITY], -1)
    fn = ops.sqrt((f * f).sum(-1))
    return {
        "speed": ops.sqrt((vel * vel).sum(-1)) - limits.v_max,
        "acc": ops.sqrt((acc * acc).sum(-1)) - limits.a_max,
        "thrust_max": fn - limits.thrust_max,
        "thrust_min": limits.thrust_min - fn,
        "tilt": math.cos(math.radians(limits.tilt_max_deg)) * fn - f[..., 2],
    }


def dense_terms(pos, vel, acc, head_p, centers, half, limits, lam: int, ops) -> dict:
    """pos, vel, acc (B, N, S, 3) at the dense samples s = j/(S − 1); head_p (B, 3); centers,
    half (B, M, 3) the true cubes; limits the true limits → the largest violation by kind (B,)
    (≥ 0): ``cube``, ``speed``, ``acc``, ``thrust_max``, ``thrust_min``, ``tilt``."""
    B, N, S, _ = pos.shape
    k_hi, k_lo, between, before = (ops.const(a, pos) for a in dense_grid(N, S - 1, lam))

    def cube_v(k):
        return ops.amax(abs(pos - centers[:, k]) - half[:, k], -1)

    v_hi, v_lo = cube_v(k_hi), cube_v(k_lo)
    vc = ops.where(between > 0, ops.where(v_lo < v_hi, v_lo, v_hi), v_hi)
    inside = (abs(head_p - centers[:, 0]) - half[:, 0] <= 0.0).all(-1)
    vc = ops.where((before > 0) & ~inside[:, None, None], 0.0 * vc, vc)
    kinds = {"cube": vc, **limit_violations(vel, acc, limits, ops)}
    return {k: ops.relu(ops.amax(v.reshape(B, -1), 1)) for k, v in kinds.items()}


@jitable
def cube_violation(p, centers, half, k) -> float:
    """max over axes of |p − c_k| − h_k (m; ≤ 0 inside)."""
    m = -1e300
    for d in range(3):
        v = abs(p[d] - centers[k, d]) - half[k, d]
        if v > m:
            m = v
    return m


@jitable
def dense_violation(n_pieces, c, T, head, centers, half, prm, st) -> float:
    """Largest violation (≥ 0) of one solution: c (6N, 3), T (N,), head (3, 3), centers, half
    (M, 3); ``prm`` supplies lam, check_samples, the limits and g; st (4, 3) work."""
    lam = prm.lam
    ns = prm.check_samples
    worst = 0.0
    head_in = cube_violation(head[0], centers, half, 0) <= 0.0
    for i in range(n_pieces):
        for j in range(ns + 1):
            s = j / ns
            derivs_at(c, i, s * T[i], st)
            u = i * lam + s * lam  # continuous constraint-point index, point k at u = k + 1
            k_hi = int(math.ceil(u - 1e-9)) - 1
            if k_hi < 0:
                k_hi = 0
            if k_hi > n_pieces * lam - 1:
                k_hi = n_pieces * lam - 1
            vc = cube_violation(st[0], centers, half, k_hi)
            if u - 1.0 < -1e-9:  # before the first constraint point
                if not head_in:
                    vc = 0.0
            elif abs(u - round(u)) > 1e-9 and k_hi >= 1:
                vp = cube_violation(st[0], centers, half, k_hi - 1)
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


@kernel()
def dense_check_batch(n_pieces, coeffs, T, head, centers, half, prm, viol):
    """coeffs (B, 6N, 3), T (B, N), head (B, 3, 3), centers, half (B, M, 3) → viol (B,)
    filled with :func:`dense_violation` (inf where not finite)."""
    for b in range(coeffs.shape[0]):
        if finite(coeffs[b]) and finite(T[b]):
            viol[b] = dense_violation(n_pieces, coeffs[b], T[b], head[b], centers[b],
                                      half[b], prm, np.empty((4, 3)))
        else:
            viol[b] = math.inf
