import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from e2eplan.geometry import (
    BOX_TOL,
    GeometryError,
    World,
    box_circle_lower_bound,
    box_clearance,
    box_distance_columns,
    boxes_intersect,
    ring_frames,
    signed_distance_reference,
)
from e2eplan.geometry.testing import random_world

EMPTY4, EMPTY6 = np.zeros((0, 4)), np.zeros((0, 6))
COL = np.array([[5.0, 5.0, 1.0, 3.0]])
RING = np.array([[5.0, 5.0, 3.0, 0.0, 2.0, 0.25]])  # axis +x


def _box_points(c, h, k, rng):
    """k points per box: the 8 corners, face centres and random points (B, k, 3)."""
    corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
    faces = np.vstack([np.eye(3), -np.eye(3)])
    u = np.concatenate([corners, faces, rng.uniform(-1, 1, (k - 14, 3))])
    return c[:, None, :] + u[None] * h[:, None, :]


def _dense_circle_distance(c, h, rings, n=40_000):
    """Upper bound of the box-circle distance by dense circle samples (B, m), and its error
    bound (m,): the min over the circle is at most R pi / n below the sampled one."""
    centre, _, basis = ring_frames(rings)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    out = np.empty((c.shape[0], rings.shape[0]))
    for j in range(rings.shape[0]):
        pts = centre[j] + rings[j, 4] * (np.cos(t)[:, None] * basis[j, 0]
                                        + np.sin(t)[:, None] * basis[j, 1])
        for s in range(0, c.shape[0], 16):
            e = np.maximum(np.abs(pts[None] - c[s:s + 16, None]) - h[s:s + 16, None], 0.0)
            out[s:s + 16, j] = np.sqrt((e * e).sum(-1)).min(axis=1)
    return out, rings[:, 4] * np.pi / n


@pytest.mark.parametrize("center, half, inflate, expected", [
    ((7.0, 5.0, 1.0), 0.5, 0.0, False),    # 0.5 m beside the side wall
    ((7.0, 5.0, 1.0), 0.5, 0.49, False),
    ((7.0, 5.0, 1.0), 0.5, 0.5, True),     # inflated exactly to touch
    ((5.0, 5.0, 4.0), 0.5, 0.5, True),     # above the top cap, gap 0.5
    ((5.0, 5.0, 4.0), 0.5, 0.49, False),
    ((5.0, 5.0, 1.5), 0.2, 0.0, True),     # inside
    ((5.0, 5.0, 1.5), 3.0, 0.0, True),     # contains the column
])
def test_column_box_hand_cases(center, half, inflate, expected):
    w = World(COL, EMPTY6, [20, 20, 10])
    assert bool(boxes_intersect(w, np.array(center), half, inflate, bounds=False)) == expected


def test_column_box_corner_distance():
    # box corner at (7, 7, 4); the nearest column point is on the top rim toward it
    d = box_distance_columns(COL, np.array([[7.5, 7.5, 4.5]]), np.array([[0.5, 0.5, 0.5]]))
    assert d[0, 0] == pytest.approx(np.hypot(np.hypot(2, 2) - 1.0, 1.0))


def test_bounds_count():
    w = World(EMPTY4, EMPTY6, [10, 10, 4])
    c = np.array([[5, 5, 0.3], [5, 5, 3.7], [5, 5, 2.0]])
    np.testing.assert_array_equal(boxes_intersect(w, c, 0.2, 0.1), [True, True, False])
    np.testing.assert_array_equal(boxes_intersect(w, c, 0.2, 0.1, bounds=False), [False] * 3)
    np.testing.assert_allclose(box_clearance(w, c, 0.2), [0.1, 0.1, 1.8])
    assert np.all(np.isposinf(box_clearance(w, c, 0.2, bounds=False)))


@pytest.mark.parametrize("center, half, inflate, expected", [
    ((5.0, 5.0, 3.0), 0.5, 0.0, False),       # cube in the hole: corners 1.29 m from the circle
    ((5.0, 5.0, 3.0), 1.2, 0.0, False),       # corners 1.2 sqrt2 = 1.70 < R - r
    ((5.0, 5.0, 3.0), 1.3, 0.0, True),        # corners 1.84 > R - r: reaches the tube
    ((5.0, 5.0, 3.0), 0.5, 0.4, False),       # in the hole, gap 2 - 0.5*sqrt2 - 0.25 = 1.04
    ((5.0, 5.0, 3.0), 0.5, 1.05, True),
    ((7.0, 5.0, 3.0), 0.5, 0.0, False),       # on the axis in front of the ring
    ((5.0, 5.0, 5.0), 0.1, 0.0, True),        # on the tube-centre circle
    ((5.0, 5.0, 5.6), 0.3, 0.0, False),       # above the top, gap 0.05
    ((5.0, 5.0, 5.6), 0.3, 0.06, True),
])
def test_ring_box_hand_cases(center, half, inflate, expected):
    w = World(EMPTY4, RING, [20, 20, 10])
    assert bool(boxes_intersect(w, np.array(center), half, inflate, bounds=False)) == expected


def test_ring_box_clearance_in_the_hole():
    w = World(EMPTY4, RING, [20, 20, 10])
    gap = 2.0 - 0.5 * np.sqrt(2.0) - 0.25  # corner of the cube's yz face to the inner surface
    lb = box_clearance(w, np.array([5.0, 5.0, 3.0]), 0.5, bounds=False)
    assert gap - BOX_TOL <= lb <= gap + 1e-12


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), inflate=st.sampled_from([0.0, 0.1, 0.25]))
def test_true_intersections_are_flagged(seed, inflate):
    """Ground truth from points sampled in the boxes: a box with a point within `inflate` of
    an obstacle (exact SDF) intersects, so it must be flagged."""
    rng = np.random.default_rng(seed)
    w = random_world(seed, 6, 6, size=(8.0, 8.0, 4.0))
    c = rng.uniform([0, 0, 0], w.size, (300, 3))
    h = rng.uniform(0.05, 0.8, (300, 3))
    flagged = boxes_intersect(w, c, h, inflate)
    sd = signed_distance_reference(w, _box_points(c, h, 200, rng))
    truly = np.any(sd <= inflate, axis=1)
    assert np.all(flagged[truly])
    assert np.any(truly) and np.any(~flagged)
    clear = box_clearance(w, c, h)
    assert np.all(clear[truly] <= inflate)
    assert np.all(clear <= np.maximum(sd.min(axis=1), 0.0) + 1e-12)  # a lower bound
    np.testing.assert_array_equal(clear <= inflate, flagged)


def test_ring_bounds_against_dense_circle_sampling():
    rng = np.random.default_rng(11)
    rings = np.array([[0.0, 0.0, 0.0, 0.4, 1.5, 0.1], [0.0, 0.0, 0.0, -1.2, 0.8, 0.2]])
    c = rng.uniform(-2.5, 2.5, (150, 3))
    h = rng.uniform(0.0, 0.6, (150, 3))
    dense, err = _dense_circle_distance(c, h, rings)
    centre, _, basis = ring_frames(rings)
    for j in range(2):
        k = c.shape[0]
        lb = box_circle_lower_bound(c, h, np.tile(centre[j], (k, 1)), np.tile(basis[j, 0], (k, 1)),
                                    np.tile(basis[j, 1], (k, 1)), np.full(k, rings[j, 4]),
                                    np.full(k, np.inf), tol=BOX_TOL)
        assert np.all(lb <= dense[:, j] + 1e-12)  # rigorous lower bound
        assert np.all(lb >= dense[:, j] - err[j] - BOX_TOL)  # within tolerance
    w = World(EMPTY4, rings, [10, 10, 10])
    truth = np.maximum(dense - rings[:, 5], 0.0).min(axis=1)
    clear = box_clearance(w, c, h, bounds=False)
    assert np.all(clear <= truth + 1e-12) and np.all(clear >= truth - err.max() - BOX_TOL)
    flagged = boxes_intersect(w, c, h, 0.2, bounds=False)
    assert np.all(flagged[truth <= 0.2 - err.max()])
    assert not np.any(flagged[truth > 0.2 + BOX_TOL])


def test_box_inputs():
    w = random_world(0, 3, 3, size=(8.0, 8.0, 4.0))
    c = np.full((2, 4, 3), 2.0)
    assert boxes_intersect(w, c, 0.3).shape == (2, 4)
    assert boxes_intersect(w, c, np.full((2, 4), 0.3)).shape == (2, 4)
    assert box_clearance(w, c, np.full((2, 4, 3), 0.3)).shape == (2, 4)
    with pytest.raises(GeometryError):
        boxes_intersect(w, c, np.full((3,), 0.3))
    with pytest.raises(GeometryError):
        boxes_intersect(w, c, -0.1)
    with pytest.raises(GeometryError):
        boxes_intersect(w, c, 0.3, inflate=-1.0)
