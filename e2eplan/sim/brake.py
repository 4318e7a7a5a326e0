"""Stopping trajectories of the closed loop (world frame): hover, the straight stop, and the brake
along the current trajectory's path inside its verified part (DESIGN §9: never fly out an
unverified plan).

:func:`brake_along` (the loop's brake when a replan fails and the current trajectory is not
verified to its end): from the reference state (p, v, a) at the brake's start, the arc length s(τ)
follows a 1-D minimum-jerk stop (s(0) = 0, s'(0) = ‖v‖, s''(0) = a·v̂, s(T) = D, s'(T) = s''(T) = 0),
and a MINCO trajectory (:func:`e2eplan.traj.minco.coefficients`) from (p, v, a) through the path
points at s(τᵢ), τᵢ = iT/M, to rest at the path point at arc length D. D is the stop's natural
distance at ``brake_acc`` (0.75‖v‖²/brake_acc: the profile's peak deceleration is 1.5‖v‖/T with
T = 2D/‖v‖), shortened to the verified arc length D_safe when that is shorter (a harder stop, up to
``acc_max``). The result is accepted when its dense samples stay within ``tol`` of the sampled path
up to the stop point (point to polyline), its speed never exceeds the start's and its acceleration stays within
max(acc_max, ‖a‖); M grows (×2, up to :data:`MAX_PIECES`) until it does. Otherwise — or when even
``acc_max`` cannot stop within D_safe — the straight stop (:func:`stopping_trajectory`) at the
deceleration that would stop within D_safe (clamped to [brake_acc, acc_max]), and the result says so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from e2eplan.sim.planners.base import Trajectory
from e2eplan.traj import minco, poly

BRAKE_KINDS = ("path", "straight")
"""How a brake was built: along the path, or the straight fallback."""

MAX_PIECES = 64
"""Most MINCO pieces of a brake along the path."""

PATH_DT = 0.01
"""Sampling step (s) of the path a brake follows."""

CHECK_SAMPLES = 24
"""Dense samples per piece of the brake's acceptance check."""

T_MIN = 0.5
"""Shortest stop (s), as :func:`stopping_trajectory`'s."""


def hover_trajectory(position: np.ndarray, t0: float, duration: float) -> Trajectory:
    """Holding ``position`` (3,) from t0 for ``duration`` s (one constant piece)."""
    c = np.zeros((1, 6, 3))
    c[0, 0] = position
    return Trajectory(coeffs=c, durations=np.array([float(duration)]), t0=float(t0))


def stopping_trajectory(head: np.ndarray, t0: float, brake_acc: float) -> Trajectory:
    """A one-piece minimum-jerk stop from ``head`` (3, 3) rows p, v, a to rest at p + v·T/2 (straight).

    From (p, v, 0), p(s) = p + vT(s − s³ + s⁴/2), s = t/T, whose largest deceleration is 1.5‖v‖/T:
    T = max(1.5‖v‖/brake_acc, 0.5 s) keeps it at brake_acc.
    """
    head = np.asarray(head, dtype=np.float64)
    speed = float(np.linalg.norm(head[1]))
    T = max(1.5 * speed / brake_acc, T_MIN)
    tail = np.zeros((3, 3))
    tail[0] = head[0] + 0.5 * T * head[1]
    coeffs = minco.coefficients(head, tail, np.zeros((0, 3)), np.array([T]))
    return Trajectory(coeffs=coeffs, durations=np.array([T]), t0=float(t0))


@dataclass(frozen=True)
class Brake:
    """A brake and how it was built."""

    trajectory: Trajectory
    """World frame, from the brake's start to rest."""
    kind: str
    """One of :data:`BRAKE_KINDS`."""
    deviation: float
    """Largest distance (m) of its dense samples from the sampled path it brakes along (up to its
    stop point for 'path'; the verified part for 'straight')."""
    distance: float
    """Arc length (m) of the path to the stop (the straight stop's length for 'straight')."""
    safe_distance: float
    """Verified arc length D_safe (m) of the path from the brake's start."""


def stop_profile(v0: float, a0: float, D: float, T: float) -> np.ndarray:
    """(6,) ascending coefficients of the 1-D quintic s(τ) on [0, T] with s(0) = 0, s'(0) = v0,
    s''(0) = a0, s(T) = D, s'(T) = s''(T) = 0 (the minimum-jerk stop at distance D)."""
    A = np.array([[T ** 3, T ** 4, T ** 5], [3 * T ** 2, 4 * T ** 3, 5 * T ** 4], [6 * T, 12 * T ** 2, 20 * T ** 3]])
    b = np.array([D - v0 * T - 0.5 * a0 * T ** 2, -v0 - a0 * T, -a0])
    return np.concatenate([[0.0, v0, 0.5 * a0], np.linalg.solve(A, b)])


def _profile_ok(c: np.ndarray, T: float, acc_cap: float) -> tuple[bool, float]:
    """Whether s(τ) never moves backwards (s' ≥ 0) on [0, T] → (ok, peak |s''|)."""
    tau = np.linspace(0.0, T, 65)
    pw = tau[:, None] ** np.arange(6)
    ds = (pw[:, :5] * np.arange(1, 6)) @ c[1:]
    dds = (pw[:, :4] * np.array([2.0, 6.0, 12.0, 20.0])) @ c[2:]
    peak = float(np.abs(dds).max())
    return bool(ds.min() >= -1e-6 * max(1.0, abs(c[1]))) and peak <= acc_cap * (1 + 1e-9), peak


def _choose_duration(v0: float, a0: float, D: float, acc_cap: float) -> tuple[float, np.ndarray] | None:
    """A duration T of the stop at distance D (T = 2D/v0 first, the stop of zero initial
    acceleration; then the feasible one of least peak deceleration on a grid of 0.5–3× that), or None."""
    base = max(2.0 * D / max(v0, 1e-9), T_MIN) if v0 > 1e-9 else T_MIN
    best = None
    for f in np.concatenate([[1.0], np.linspace(0.5, 3.0, 26)]):
        T = base * float(f)
        c = stop_profile(v0, a0, D, T)
        ok, peak = _profile_ok(c, T, acc_cap)
        if ok and f == 1.0:
            return T, c
        if ok and (best is None or peak < best[0]):
            best = (peak, T, c)
    return None if best is None else (best[1], best[2])


def polyline_distance(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """(S,) distance of each point (S, 3) to the polyline through ``path`` (M, 3) (a point when M = 1)."""
    points, path = np.asarray(points, np.float64), np.asarray(path, np.float64)
    if path.shape[0] == 1:
        return np.linalg.norm(points - path[0], axis=1)
    a, b = path[:-1], path[1:]
    ab = b - a
    L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    u = np.clip(np.einsum("sij,ij->si", points[:, None] - a[None], ab) / L2, 0.0, 1.0)
    closest = a[None] + u[..., None] * ab[None]
    return np.linalg.norm(points[:, None] - closest, axis=2).min(axis=1)


def _dense(traj: Trajectory, deriv: int) -> np.ndarray:
    return poly.sample_pieces(traj.coeffs, traj.durations, np.linspace(0.0, 1.0, CHECK_SAMPLES + 1), deriv).reshape(-1, 3)


def brake_along(traj: Trajectory, t: float, t_safe: float, brake_acc: float, acc_max: float, tol: float) -> Brake:
    """The brake from ``traj``'s state at time t along its path, at rest no later than its point at
    ``t_safe`` (see the module docstring)."""
    head = traj.derivatives(t, 3)
    p0, v, a = head
    v0 = float(np.linalg.norm(v))
    t_s = float(min(max(t_safe, t), traj.t_end))
    n = max(1, int(np.ceil((t_s - t) / PATH_DT)))
    times = np.minimum(t + PATH_DT * np.arange(n + 1), t_s) if t_s > t else np.array([t])
    path = poly.evaluate(traj.coeffs, traj.durations, times - traj.t0, 0).reshape(-1, 3)
    S = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    D_safe = float(S[-1])
    a_t = float(a @ v / v0) if v0 > 1e-9 else 0.0
    D_nat = 0.5 * v0 * max(1.5 * v0 / brake_acc, T_MIN)
    D = min(D_nat, D_safe)
    a_cap = max(acc_max, float(np.linalg.norm(a)))
    # the stop profile may start at the reference's acceleration even where it exceeds acc_max (its cap is a_cap, as the check's below)
    choice = _choose_duration(v0, a_t, D, a_cap) if v0 > 1e-9 else (T_MIN, stop_profile(0.0, 0.0, 0.0, T_MIN))
    if choice is not None:
        T, c = choice
        tau = np.linspace(0.0, T, 65)
        v_peak = max(v0, float((((tau[:, None] ** np.arange(5)) * np.arange(1, 6)) @ c[1:]).max()))  # the profile's top speed
        M = max(2, int(np.ceil(T / 0.3)))
        tail = np.zeros((3, 3))
        tail[0] = _at_length(path, S, D)
        upto = np.concatenate([path[S < D], tail[:1]])  # the path to the stop point: what the brake must follow
        while M <= MAX_PIECES:
            tau = T * np.arange(1, M) / M
            s_i = (tau[:, None] ** np.arange(6)) @ c
            q = np.stack([_at_length(path, S, x) for x in s_i]) if M > 1 else np.zeros((0, 3))
            cand = Trajectory(minco.coefficients(head, tail, q, np.full(M, T / M)), np.full(M, T / M), float(t))
            dev = float(polyline_distance(_dense(cand, 0), upto).max())
            speed = float(np.linalg.norm(_dense(cand, 1), axis=1).max())
            acc = float(np.linalg.norm(_dense(cand, 2), axis=1).max())
            if dev <= tol and speed <= v_peak * 1.02 + 1e-3 and acc <= a_cap * 1.02 + 1e-3:
                return Brake(cand, "path", dev, D, D_safe)
            M *= 2
    # the straight stop, as hard as stopping within D_safe needs (its length is 0.75 v0²/acc)
    need = 0.75 * v0 ** 2 / max(D_safe, 1e-9) if v0 > 1e-9 else brake_acc
    stop = stopping_trajectory(head, t, float(min(max(need, brake_acc), acc_max)))
    dev = float(polyline_distance(_dense(stop, 0), path).max())
    return Brake(stop, "straight", dev, float(np.linalg.norm(stop.at(stop.t_end) - p0)), D_safe)


def _at_length(path: np.ndarray, S: np.ndarray, s: float) -> np.ndarray:
    """(3,) the point at arc length s of the polyline ``path`` (M, 3) with cumulative lengths S (M,)."""
    s = float(min(max(s, 0.0), S[-1]))
    j = int(np.clip(np.searchsorted(S, s, side="right") - 1, 0, max(len(S) - 2, 0)))
    if len(S) == 1 or S[j + 1] <= S[j]:
        return path[j].copy()
    u = (s - S[j]) / (S[j + 1] - S[j])
    return (1 - u) * path[j] + u * path[j + 1]
