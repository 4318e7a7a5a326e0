"""The verification of a trajectory catches each kind of defect."""

import numpy as np
import pytest

from e2eplan.expert.verify import constraint_points, continuity_error, verify_trajectory
from e2eplan.geometry import World
from e2eplan.opt.config import Limits
from e2eplan.traj.minco import coefficients

WORLD = World(np.array([[5.0, 3.0, 0.5, 6.0]]), np.zeros((0, 6)), np.array([10.0, 10.0, 4.0]))
LIMITS = Limits()


def _straight(y=0.0, duration=6.0):
    head = np.array([[1.0, 1.0 + y, 1.5], [0, 0, 0], [0, 0, 0]])
    tail = np.array([[9.0, 1.0 + y, 1.5], [0, 0, 0], [0, 0, 0]])
    q = np.linspace(head[0], tail[0], 5)[1:-1]
    T = np.full(4, duration / 4)
    return head, tail, coefficients(head, tail, q, T), T


def _check(head, tail, c, T, center=None, half=None):
    pts = constraint_points(c, T, 5)
    if center is None:
        center, half = pts.copy(), np.full_like(pts, 0.5)
    return verify_trajectory(WORLD, c, T, head, tail, center, half, LIMITS, lam=5, drone_radius=0.25)


def test_good_trajectory_passes():
    assert _check(*_straight()) is None


def test_continuity_defect_is_caught():
    head, tail, c, T = _straight()
    c = c.copy()
    c[2, 0, 0] += 0.01  # position jump at the joint between pieces 1 and 2
    assert continuity_error(c, T, head, tail) > 1e-3
    assert _check(head, tail, c, T) == "continuity"
    c2 = _straight()[2].copy()
    c2[1, 4, 1] += 1e-3  # a snap-only change breaks C⁴ at the joint
    assert _check(head, tail, c2, T) == "continuity"


def test_point_outside_its_box_is_caught():
    head, tail, c, T = _straight()
    pts = constraint_points(c, T, 5)
    center = pts.copy()
    center[7, 1] += 0.6
    assert _check(head, tail, c, T, center, np.full_like(pts, 0.5)) == "outside_boxes"


def test_limits_are_caught():
    head, tail, c, T = _straight(duration=2.0)  # 8 m in 2 s: peak speed ≈ 7.5 m/s
    assert _check(head, tail, c, T) == "limits"


def test_collision_is_caught():
    assert _check(*_straight(y=2.0)) == "collision"  # through the column at (5, 3)
    head, tail, c, T = _straight()
    low = head.copy(), tail.copy()
    low[0][0, 2] = low[1][0, 2] = 0.2  # too close to the ground
    q = np.linspace(low[0][0], low[1][0], 5)[1:-1]
    c = coefficients(low[0], low[1], q, T)
    assert _check(low[0], low[1], c, T) == "collision"


def test_non_finite_is_refused():
    head, tail, c, T = _straight()
    c = c.copy()
    c[0, 3, 0] = np.nan
    assert _check(head, tail, c, T) == "continuity"
