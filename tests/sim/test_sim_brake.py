"""The loop's brake (e2eplan.sim.brake): a minimum-jerk stop along the current path that ends at
rest at a path point no later than the verified one, within the tolerance of the path and the
limits; the straight fallback only when the verified part is too short; the 1-D stop profile and
the point-to-polyline distance against direct computations."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from e2eplan.sim.brake import brake_along, polyline_distance, stop_profile, stopping_trajectory
from e2eplan.sim.planners.base import Trajectory
from e2eplan.traj import minco, poly

ACC_MAX, BRAKE_ACC, TOL = 8.0, 4.0, 0.05


def curve(speed: float = 8.0, bend: float = 6.0, seed: int | None = None) -> Trajectory:
    """A 4-piece curved trajectory starting at ``speed`` along +x, bending ``bend`` m sideways."""
    head = np.array([[0.0, 0, 2], [speed, 0, 0], [0, 0, 0]])
    tail = np.array([[4 * speed, 2 * bend, 2.5], [0, 0, 0], [0, 0, 0]])
    q = np.array([[speed, 0.2 * bend, 2.0], [2 * speed, 0.8 * bend, 2.2], [3 * speed, 1.6 * bend, 2.4]])
    if seed is not None:
        q = q + np.random.default_rng(seed).normal(scale=0.3, size=q.shape)
    T = np.full(4, 1.1)
    return Trajectory(minco.coefficients(head, tail, q, T), T, 10.0)


def at(tr: Trajectory, times: np.ndarray, deriv: int = 0) -> np.ndarray:
    """(n, 3) derivative ``deriv`` at simulated times (n,)."""
    return poly.evaluate(tr.coeffs, tr.durations, np.asarray(times) - tr.t0, deriv).reshape(-1, 3)


def dense(tr: Trajectory, n: int = 300, deriv: int = 0) -> np.ndarray:
    return at(tr, np.linspace(tr.t0, tr.t_end, n), deriv)


def arc_length(tr: Trajectory, t0: float, t1: float, n: int = 4000) -> float:
    return float(np.linalg.norm(np.diff(at(tr, np.linspace(t0, t1, n)), axis=0), axis=1).sum())


def _check_path_brake(tr: Trajectory, t: float, t_safe: float):
    b = brake_along(tr, t, t_safe, BRAKE_ACC, ACC_MAX, TOL)
    br = b.trajectory
    # continuous with the reference at its start, at rest at its end
    for k in range(3):
        assert np.allclose(br.at(t, k), tr.at(t, k), atol=1e-7), k
    assert br.t0 == t and np.allclose(br.at(br.t_end, 1), 0, atol=1e-7) and np.allclose(br.at(br.t_end, 2), 0, atol=1e-6)
    path = at(tr, np.linspace(t, t_safe, 800))  # finer than the brake's own sampling
    if b.kind == "path":
        # never off the path by more than the tolerance (its own report agrees); faster than at its
        # start only while the initial tangential acceleration dies out; within the limits
        dev = polyline_distance(dense(br), path).max()
        assert dev <= TOL + 1e-3 and dev <= b.deviation + 5e-3
        v, a = tr.at(t, 1), tr.at(t, 2)
        v0 = np.linalg.norm(v)
        a_t = max(float(a @ v) / max(v0, 1e-9), 0.0)
        assert np.linalg.norm(dense(br, deriv=1), axis=1).max() <= v0 + a_t * (br.t_end - t) / 2 + 0.05
        assert np.linalg.norm(dense(br, deriv=2), axis=1).max() <= 1.02 * max(ACC_MAX, np.linalg.norm(tr.at(t, 2))) + 1e-3
        # at rest on the path, no later than its last verified point: the arc length to it is within D_safe
        end = br.at(br.t_end)
        assert polyline_distance(end[None], path)[0] < 1e-3
        assert b.distance <= b.safe_distance + 1e-9
        assert b.safe_distance == pytest.approx(arc_length(tr, t, t_safe), rel=1e-3, abs=1e-3)
    else:
        # the straight fallback only when even ACC_MAX cannot stop along the verified part
        v0 = np.linalg.norm(tr.at(t, 1))
        assert b.safe_distance < 0.75 * v0 ** 2 / ACC_MAX * 1.5 + 0.05
    return b


def test_a_brake_with_room_stops_at_brake_acc_along_the_curve():
    tr = curve()
    t = 10.6
    b = _check_path_brake(tr, t, tr.t_end)
    v0 = np.linalg.norm(tr.at(t, 1))
    assert b.kind == "path" and b.distance == pytest.approx(0.75 * v0 ** 2 / BRAKE_ACC, rel=1e-9)
    assert b.trajectory.t_end - t == pytest.approx(1.5 * v0 / BRAKE_ACC, rel=0.3)
    # a straight stop from the same state would leave the curve by metres
    straight = stopping_trajectory(tr.derivatives(t, 3), t, BRAKE_ACC)
    path = at(tr, np.linspace(t, tr.t_end, 3000))
    assert polyline_distance(dense(straight), path).max() > 1.0


def test_a_short_verified_part_brakes_harder_and_ends_inside_it():
    tr = curve()
    t = 10.6
    v0 = np.linalg.norm(tr.at(t, 1))
    t_safe = t + 0.9  # about 7 m: less than the 0.75 v²/brake_acc ≈ 12 m, more than 0.75 v²/a_max ≈ 6 m
    b = _check_path_brake(tr, t, t_safe)
    assert b.kind == "path" and b.distance == pytest.approx(b.safe_distance, rel=1e-9)
    peak = np.linalg.norm(dense(b.trajectory, deriv=2), axis=1).max()
    assert BRAKE_ACC * 1.2 < peak <= ACC_MAX * 1.02
    assert v0 > 7.0


def test_too_short_a_verified_part_falls_back_to_the_straight_stop_and_says_so():
    tr = curve()
    t = 10.6
    b = brake_along(tr, t, t + 0.2, BRAKE_ACC, ACC_MAX, TOL)
    assert b.kind == "straight"
    v0 = np.linalg.norm(tr.at(t, 1))
    # as hard as allowed: the straight stop's length at a_max
    assert np.linalg.norm(b.trajectory.at(b.trajectory.t_end) - tr.at(t)) == pytest.approx(0.75 * v0 ** 2 / ACC_MAX, rel=0.02)
    assert b.deviation > 0


def test_a_brake_from_rest_holds_the_position():
    tr = Trajectory(np.zeros((1, 6, 3)) + np.array([1.0, 2.0, 3.0]) * (np.arange(6) == 0)[:, None], np.array([5.0]), 0.0)
    b = brake_along(tr, 1.0, 1.0, BRAKE_ACC, ACC_MAX, TOL)
    assert b.kind == "path" and b.deviation < 1e-9
    assert np.allclose(dense(b.trajectory), [1.0, 2.0, 3.0])


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), speed=st.floats(1.0, 8.0), bend=st.floats(-8.0, 8.0),
       s_from=st.floats(0.0, 0.7), s_len=st.floats(0.0, 1.0))
def test_brakes_along_random_curves(seed, speed, bend, s_from, s_len):
    tr = curve(speed, bend, seed)
    total = tr.t_end - tr.t0
    t = tr.t0 + s_from * total
    t_safe = t + s_len * (tr.t_end - t)
    _check_path_brake(tr, t, t_safe)


def test_a_reference_accelerating_above_acc_max_still_brakes_along_its_path():
    # hypothesis found it: at 6.7 m/s with 8.6 m/s² along the path (|a| 8.9 > ACC_MAX), no stop profile
    # capped at ACC_MAX exists, so the brake went straight although 8.5 m of verified path were left
    tr = curve(6.0, 0.0, 174)
    t = tr.t0 + 0.6875 * (tr.t_end - tr.t0)
    assert np.linalg.norm(tr.at(t, 2)) > ACC_MAX
    assert _check_path_brake(tr, t, tr.t_end).kind == "path"


def test_stop_profile_meets_its_boundary_conditions():
    c = stop_profile(7.0, -1.5, 9.0, 2.3)
    T = 2.3
    s = lambda k, x: sum(np.prod(range(n, n - k, -1)) * c[n] * x ** (n - k) for n in range(k, 6))  # noqa: E731
    assert [s(0, 0), s(1, 0), s(2, 0)] == pytest.approx([0.0, 7.0, -1.5])
    assert [s(0, T), s(1, T), s(2, T)] == pytest.approx([9.0, 0.0, 0.0], abs=1e-9)
    # zero initial acceleration and D = v0 T / 2: the quartic v0 T (σ − σ³ + σ⁴/2)
    c0 = stop_profile(4.0, 0.0, 4.0, 2.0)
    assert c0 == pytest.approx([0, 4.0, 0, -4.0 / 4.0, 4.0 / 16.0, 0], abs=1e-9)


def test_polyline_distance_against_brute_force():
    rng = np.random.default_rng(3)
    path = np.cumsum(rng.normal(size=(12, 3)), axis=0)
    pts = rng.normal(scale=3.0, size=(50, 3))
    u = np.linspace(0, 1, 4001)
    fine = np.concatenate([a + u[:, None] * (b - a) for a, b in zip(path[:-1], path[1:])])
    brute = np.linalg.norm(pts[:, None] - fine[None], axis=2).min(axis=1)
    assert np.allclose(polyline_distance(pts, path), brute, atol=1e-3)
    assert np.allclose(polyline_distance(pts, path[:1]), np.linalg.norm(pts - path[0], axis=1))
