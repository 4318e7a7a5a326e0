"""The penalty terms of the corridor objective, each written once with its gradient.

Every term is a smoothed one-sided function of a violation at one trajectory sample
(GCOPTER's smoothed L1 ℓ, C²; :func:`smoothed_l1`), returned with its gradient in the sample's
position, velocity or acceleration:

- :func:`cube_penalty`: Σ_axes ℓ(p − c − h) + ℓ(c − p − h), the sample inside the box (c, h);
- :func:`norm_limit_penalty`: ℓ(‖v‖ − limit), the speed and the acceleration limits;
- :func:`thrust_penalty`: ℓ(‖f‖ − f_max) + ℓ(f_min − ‖f‖), f = a + g e_z;
- :func:`tilt_penalty`: ℓ(cos θ_max ‖f‖ − f_z), the thrust axis within θ_max of world z;

‖·‖ is the smooth norm √(·+ε) (:data:`~e2eplan.opt.constants.NORM_EPS`). The between-points
term is :func:`cube_penalty` at the samples between two constraint points, each against the
cube of the nearer point (:func:`between_owner`).

The vectorised bodies take the package's :class:`~e2eplan.ops.Ops` namespace: the
one objective (:mod:`e2eplan.opt.objective`, numpy or torch) calls them; the numba kernels use the
scalar twins (``*_s``, jitable), which the tests hold equal to the vectorised bodies and to
finite differences.
"""

from __future__ import annotations

import math

import numpy as np

from e2eplan.ops import Ops
from e2eplan.opt.config import penalty_limits
from e2eplan.opt.constants import NORM_EPS
from e2eplan.traj._jit import jitable


# ---------------------------------------------------------------------------- vectorised


def smoothed_l1(x, mu: float, ops: Ops):
    """ℓ(x) and ℓ'(x): 0 (x ≤ 0), (μ − x/2)(x/μ)³ (0 < x < μ), x − μ/2 (x ≥ μ); C²."""
    xc = ops.clip(x, 0.0, mu)
    r = xc / mu
    return (mu - 0.5 * xc) * r * r * r + ops.relu(x - mu), r * r * (3.0 - 2.0 * r)


def smooth_norm(v, ops: Ops):
    """(..., 3) → (...,) √(v·v + ε)."""
    return ops.sqrt((v * v).sum(-1) + NORM_EPS)


def cube_penalty(p, center, half, mu: float, ops: Ops):
    """p, center, half (..., 3) → (Σ_axes ℓ(p − c − h) + ℓ(c − p − h) (...,), ∂/∂p (..., 3))."""
    off = p - center
    v_hi, g_hi = smoothed_l1(off - half, mu, ops)
    v_lo, g_lo = smoothed_l1(-off - half, mu, ops)
    return (v_hi + v_lo).sum(-1), g_hi - g_lo


def norm_limit_penalty(v, limit: float, mu: float, ops: Ops):
    """v (..., 3) → (ℓ(‖v‖ − limit) (...,), ∂/∂v (..., 3)): speed or acceleration above its limit."""
    n = smooth_norm(v, ops)
    val, d = smoothed_l1(n - limit, mu, ops)
    return val, (d / n)[..., None] * v


def _thrust(a, g: float, ops: Ops):
    f = ops.stack([a[..., 0], a[..., 1], a[..., 2] + g], -1)
    return f, smooth_norm(f, ops)


def thrust_penalty(a, g: float, f_min: float, f_max: float, mu: float, ops: Ops):
    """a (..., 3) → (ℓ(‖f‖ − f_max) + ℓ(f_min − ‖f‖) (...,), ∂/∂a (..., 3)), f = a + g e_z."""
    f, fn = _thrust(a, g, ops)
    v_hi, d_hi = smoothed_l1(fn - f_max, mu, ops)
    v_lo, d_lo = smoothed_l1(f_min - fn, mu, ops)
    return v_hi + v_lo, ((d_hi - d_lo) / fn)[..., None] * f


def tilt_penalty(a, g: float, cos_tilt: float, mu: float, ops: Ops):
    """a (..., 3) → (ℓ(cos θ_max ‖f‖ − f_z) (...,), ∂/∂a (..., 3)), f = a + g e_z."""
    f, fn = _thrust(a, g, ops)
    val, d = smoothed_l1(cos_tilt * fn - f[..., 2], mu, ops)
    grad = (cos_tilt * d / fn)[..., None] * f
    return val, ops.stack([grad[..., 0], grad[..., 1], grad[..., 2] - d], -1)


def between_owner(u):
    """Cube of a sample between constraint points k − 1 and k, at fraction u ∈ (0, 1) of the
    way: (use cube k − 1, use cube k) = (u ≤ ½, u ≥ ½), the nearer point's cube (both at ½).

    Why the nearer cube and not the union of the two: the union is a min of two penalties, not
    smooth where they cross (a kink in J and a jump in its Hessian, which the implicit
    derivative differentiates); the nearer cube is fixed by u alone, so J stays C² in x. It
    asks the sample at u = ½ to lie in both cubes, i.e. the curve to cross between them there,
    which a chain of overlapping cubes allows; it is stricter than the dense check (the union),
    so a solution it accepts passes the check."""
    return u <= 0.5, u >= 0.5


def limit_penalties(vel, acc, limits, weights, mu: float, ops: Ops):
    """The four limit terms, weighted and summed: vel, acc (..., 3) → (value (...,), ∂/∂v,
    ∂/∂a (..., 3)); ``weights`` = (w_speed, w_acc, w_thrust, w_tilt); ``limits`` a
    :class:`~e2eplan.opt.config.Limits`."""
    from e2eplan.traj.flatness import GRAVITY

    w_v, w_a, w_f, w_t = weights
    pv, gv = norm_limit_penalty(vel, limits.v_max, mu, ops)
    pa, ga = norm_limit_penalty(acc, limits.a_max, mu, ops)
    pf, gf = thrust_penalty(acc, GRAVITY, limits.thrust_min, limits.thrust_max, mu, ops)
    pt, gt = tilt_penalty(acc, GRAVITY, math.cos(math.radians(limits.tilt_max_deg)), mu, ops)
    return (w_v * pv + w_a * pa + w_f * pf + w_t * pt, w_v * gv,
            w_a * ga + w_f * gf + w_t * gt)


# ---------------------------------------------------------------------------- scalar twins


@jitable
def smoothed_l1_s(x: float, mu: float):
    """Scalar :func:`smoothed_l1`: (ℓ(x), ℓ'(x))."""
    if x <= 0.0:
        return 0.0, 0.0
    if x >= mu:
        return x - 0.5 * mu, 1.0
    r = x / mu
    return (mu - 0.5 * x) * r * r * r, r * r * (3.0 - 2.0 * r)


@jitable
def cube_axis_s(p: float, c: float, h: float, mu: float):
    """One axis of :func:`cube_penalty`: (ℓ(p − c − h) + ℓ(c − p − h), ∂/∂p)."""
    v_hi, g_hi = smoothed_l1_s(p - c - h, mu)
    v_lo, g_lo = smoothed_l1_s(c - p - h, mu)
    return v_hi + v_lo, g_hi - g_lo


@jitable
def cube_axis_sides_s(p: float, c: float, h: float, mu: float):
    """One axis of :func:`cube_penalty` with both sides' slopes: (value, ℓ'(p − c − h),
    ℓ'(c − p − h)). The partials of the value: ∂/∂p = hi − lo, ∂/∂c = lo − hi, ∂/∂h = −hi − lo
    (the cube terms of the implicit derivative, :func:`e2eplan.opt.kernels.param_grad_jvp`)."""
    v_hi, g_hi = smoothed_l1_s(p - c - h, mu)
    v_lo, g_lo = smoothed_l1_s(c - p - h, mu)
    return v_hi + v_lo, g_hi, g_lo


@jitable
def norm_limit_s(x: float, y: float, z: float, limit: float, mu: float):
    """Scalar :func:`norm_limit_penalty`: (value, ∂/∂x, ∂/∂y, ∂/∂z)."""
    n = math.sqrt(x * x + y * y + z * z + NORM_EPS)
    val, d = smoothed_l1_s(n - limit, mu)
    c = d / n
    return val, c * x, c * y, c * z


@jitable
def thrust_s(ax: float, ay: float, az: float, g: float, f_min: float, f_max: float, mu: float):
    """Scalar :func:`thrust_penalty`: (value, ∂/∂a_x, ∂/∂a_y, ∂/∂a_z)."""
    fz = az + g
    fn = math.sqrt(ax * ax + ay * ay + fz * fz + NORM_EPS)
    v_hi, d_hi = smoothed_l1_s(fn - f_max, mu)
    v_lo, d_lo = smoothed_l1_s(f_min - fn, mu)
    c = (d_hi - d_lo) / fn
    return v_hi + v_lo, c * ax, c * ay, c * fz


@jitable
def tilt_s(ax: float, ay: float, az: float, g: float, cos_tilt: float, mu: float):
    """Scalar :func:`tilt_penalty`: (value, ∂/∂a_x, ∂/∂a_y, ∂/∂a_z)."""
    fz = az + g
    fn = math.sqrt(ax * ax + ay * ay + fz * fz + NORM_EPS)
    val, d = smoothed_l1_s(cos_tilt * fn - fz, mu)
    c = cos_tilt * d / fn
    return val, c * ax, c * ay, c * fz - d


# ---------------------------------------------------------------------------- second derivatives
# The curvature of each scalar twin along a direction u, for the exact directional derivative
# of the gradient that the implicit backward needs (:func:`e2eplan.opt.kernels.param_grad_jvp`);
# each is held equal to central differences of its twin's gradient by tests/opt/test_penalties.py.


@jitable
def smoothed_l1_dd_s(x: float, mu: float) -> float:
    """ℓ''(x) of :func:`smoothed_l1_s`: 6r(1 − r)/μ, r = x/μ, on (0, μ), else 0."""
    if x <= 0.0 or x >= mu:
        return 0.0
    r = x / mu
    return 6.0 * r * (1.0 - r) / mu


@jitable
def cube_axis_dd_s(p: float, c: float, h: float, mu: float):
    """One axis of the cube penalty: (ℓ''(p − c − h), ℓ''(c − p − h)), the two sides'
    curvatures (∂²/∂p² = hi + lo, ∂²/∂p∂c = −hi − lo, ∂²/∂p∂h = lo − hi)."""
    return smoothed_l1_dd_s(p - c - h, mu), smoothed_l1_dd_s(c - p - h, mu)


@jitable
def norm_limit_hvp_s(x: float, y: float, z: float, limit: float, mu: float, ux: float,
                     uy: float, uz: float):
    """∇²(:func:`norm_limit_s`)·u: (ℓ''/n² − ℓ'/n³)(v·u) v + (ℓ'/n) u, n the smooth norm."""
    n = math.sqrt(x * x + y * y + z * z + NORM_EPS)
    _, d = smoothed_l1_s(n - limit, mu)
    dd = smoothed_l1_dd_s(n - limit, mu)
    a = (dd / n - d / (n * n)) / n * (x * ux + y * uy + z * uz)
    b = d / n
    return a * x + b * ux, a * y + b * uy, a * z + b * uz


@jitable
def thrust_hvp_s(ax: float, ay: float, az: float, g: float, f_min: float, f_max: float,
                 mu: float, ux: float, uy: float, uz: float):
    """∇²(:func:`thrust_s`)·u in a: (D₂/‖f‖² − D₁/‖f‖³)(f·u) f + (D₁/‖f‖) u with
    D₁ = ℓ'(‖f‖ − f_max) − ℓ'(f_min − ‖f‖), D₂ = ℓ''(‖f‖ − f_max) + ℓ''(f_min − ‖f‖)."""
    fz = az + g
    fn = math.sqrt(ax * ax + ay * ay + fz * fz + NORM_EPS)
    _, d_hi = smoothed_l1_s(fn - f_max, mu)
    _, d_lo = smoothed_l1_s(f_min - fn, mu)
    d1 = d_hi - d_lo
    d2 = smoothed_l1_dd_s(fn - f_max, mu) + smoothed_l1_dd_s(f_min - fn, mu)
    a = (d2 / fn - d1 / (fn * fn)) / fn * (ax * ux + ay * uy + fz * uz)
    b = d1 / fn
    return a * ax + b * ux, a * ay + b * uy, a * fz + b * uz


@jitable
def tilt_hvp_s(ax: float, ay: float, az: float, g: float, cos_tilt: float, mu: float,
               ux: float, uy: float, uz: float):
    """∇²(:func:`tilt_s`)·u in a: ℓ''(s)(∇s·u)∇s + ℓ'(s) cos θ (u/‖f‖ − (f·u) f/‖f‖³),
    s = cos θ ‖f‖ − f_z, ∇s = cos θ f/‖f‖ − e_z."""
    fz = az + g
    fn = math.sqrt(ax * ax + ay * ay + fz * fz + NORM_EPS)
    sv = cos_tilt * fn - fz
    _, d = smoothed_l1_s(sv, mu)
    dd = smoothed_l1_dd_s(sv, mu)
    sx, sy, sz = cos_tilt * ax / fn, cos_tilt * ay / fn, cos_tilt * fz / fn - 1.0
    a = dd * (sx * ux + sy * uy + sz * uz)
    fu = (ax * ux + ay * uy + fz * uz) / (fn * fn * fn)
    b = d * cos_tilt
    return (a * sx + b * (ux / fn - fu * ax), a * sy + b * (uy / fn - fu * ay),
            a * sz + b * (uz / fn - fu * fz))


# ---------------------------------------------------------------------------- sample grid


@jitable
def sample_role(i: int, j: int, samples: int, lam: int):
    """Role of penalty sample j (1..K, K = ``samples``, a multiple of λ) of piece i, at
    t = (j/K)·T_i: → (k, point, prev, this). The sample lies in the part of piece i that ends
    at constraint point k = iλ + m − 1 (m = 1..λ); ``point``: it is that point; otherwise it
    belongs, as a between-points sample, to cube k − 1 when ``prev`` and to cube k when ``this``
    (:func:`between_owner`; k − 1 = −1 is the start, see :func:`prev_cube`)."""
    per = samples // lam
    m = (j - 1) // per + 1
    r = j - (m - 1) * per
    k = i * lam + m - 1
    return k, r == per, 2 * r <= per, 2 * r >= per


@jitable
def prev_cube(k: int, head_in: bool) -> int:
    """Cube of the ``prev`` side of a between-points sample before point k, or −1 for none:
    k − 1, or before the first point (k = 0) cube 0 when the start lies in it (the dense
    check's rule) and none otherwise."""
    if k >= 1:
        return k - 1
    return 0 if head_in else -1


def sample_grid(n_pieces: int, samples: int, lam: int):
    """The roles of the N·K penalty samples as arrays, from :func:`sample_role` (plain numpy;
    the grid is small): → (point, this, prev, prev_start (N, K) 0/1 weights, k, k − 1
    (N, K) cube indices, k − 1 clipped at 0). A sample is a constraint point of cube k
    (``point``), or a between-points sample of cube k (``this``) and of cube k − 1 (``prev``);
    ``prev_start`` marks the samples whose previous point is the start (cube 0, used only when
    the start lies in it, :func:`prev_cube`)."""
    k = np.empty((n_pieces, samples), dtype=np.int64)
    point, this, prev, prev_start = (np.zeros((n_pieces, samples)) for _ in range(4))
    for i in range(n_pieces):
        for j in range(1, samples + 1):
            kk, is_point, p, t = sample_role(i, j, samples, lam)
            k[i, j - 1] = kk
            if is_point:
                point[i, j - 1] = 1.0
            else:
                this[i, j - 1] = float(t)
                (prev if kk >= 1 else prev_start)[i, j - 1] = float(p)
    return point, this, prev, prev_start, k, np.maximum(k - 1, 0)


def head_inside(head_p, center0, half0):
    """(…, 3) start position, first cube's centre and half extents → (…,) bool: the start lies
    in the first cube (the true cube, no margin; numpy or torch)."""
    return (abs(head_p - center0) - half0 <= 0.0).all(-1)


def corridor_penalties(pos, vel, acc, head_p, centers, half, limits, options, lam: int,
                       ops: Ops) -> dict:
    """The penalty terms of J, batched: pos, vel, acc (B, N, K, 3) at the penalty samples
    t = (j/K)·T_i (K = options.limit_samples); head_p (B, 3) the start; centers, half (B, M, 3)
    the true cubes (shrunk by cube_margin here); ``limits`` the true limits (tightened by
    limit_margin here, :func:`~e2eplan.opt.config.penalty_limits`) → (B,) each: ``cube`` (the constraint points),
    ``between`` (the between-points samples), ``limits`` (all samples). numpy or torch."""
    B, N, K, _ = pos.shape
    point, this, prev, prev_start, k, kp = (ops.const(a, pos)
                                            for a in sample_grid(N, K, lam))
    h = half - options.cube_margin
    mu = options.smoothing_cube
    pen_k, _ = cube_penalty(pos, centers[:, k], h[:, k], mu, ops)
    out = {"cube": options.weight_cube * (point * pen_k).sum((-1, -2))}
    if options.weight_between > 0.0:
        pen_kp, _ = cube_penalty(pos, centers[:, kp], h[:, kp], mu, ops)
        inside = head_inside(head_p, centers[:, 0], half[:, 0])
        w_prev = prev + prev_start * (inside[:, None, None] * 1.0)
        out["between"] = options.weight_between * (this * pen_k + w_prev * pen_kp).sum((-1, -2))
    else:
        out["between"] = 0.0 * out["cube"]
    weights = (options.weight_speed, options.weight_acc, options.weight_thrust,
               options.weight_tilt)
    dyn, _, _ = limit_penalties(vel, acc, penalty_limits(limits, options), weights,
                                options.smoothing_dyn, ops)
    out["limits"] = dyn.sum((-1, -2))
    return out
