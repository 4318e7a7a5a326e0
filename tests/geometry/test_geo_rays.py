import numpy as np
import pytest

from e2eplan.geometry import (
    RAY_TOL,
    GeometryError,
    World,
    ray_cast,
    ray_cast_reference,
    signed_distance_nearest,
    signed_distance_reference,
)
from e2eplan.geometry.testing import random_world, uniform_points

EMPTY4, EMPTY6 = np.zeros((0, 4)), np.zeros((0, 6))
COL_WORLD = World(np.array([[5.0, 5.0, 1.0, 3.0]]), EMPTY6, [20, 20, 10])
RING_WORLD = World(EMPTY4, np.array([[5.0, 5.0, 3.0, 0.0, 2.0, 0.25]]), [20, 20, 10])
BOX_WORLD = World(EMPTY4, EMPTY6, [10, 10, 4])


def _both(world, o, d, max_dist=np.inf, bounds=False):
    a = ray_cast(world, np.array(o, float), np.array(d, float), max_dist, bounds=bounds)
    b = ray_cast_reference(world, np.array(o, float), np.array(d, float), max_dist,
                           bounds=bounds)
    np.testing.assert_allclose(a, b, atol=1e-12)
    return float(a)


@pytest.mark.parametrize("o, d, expected", [
    ((0, 5, 1.5), (1, 0, 0), 4.0),          # side wall
    ((0, 5, 1.5), (2, 0, 0), 4.0),          # direction normalised
    ((5, 5, 10), (0, 0, -1), 7.0),          # top cap along the axis
    ((5.5, 5, -5), (0, 0, 1), 5.0),         # bottom cap from below
    ((0, 6, 1.5), (1, 0, 0), 5.0),          # tangent to the side
    ((0, 5, 4.0), (1, 0, 0), np.inf),       # passes above
    ((5.2, 5, 1), (0, 1, 0), 0.0),          # starts inside
    # toward (5, 5, 3): over the rim at (4, 5, 3.8), then onto the top cap at the axis
    ((0, 5, 7), (5, 0, -4), np.sqrt(41.0)),
])
def test_column_hand_cases(o, d, expected):
    assert _both(COL_WORLD, o, d) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("o, d, expected", [
    ((0, 5, 3), (1, 0, 0), np.inf),         # through the hole along the axis
    ((0, 5, 5), (1, 0, 0), 4.75),           # into the top of the tube
    ((5, 5, -10), (0, 0, 1), 10.75),        # from below, outer surface of the bottom
    ((5, 5, 3), (0, 0, 1), 1.75),           # from the centre, inner surface of the top
    ((5, 5, 3), (0, 1, 0), 1.75),           # from the centre, sideways in the ring plane
    ((5, 5, 5), (1, 0, 0), 0.0),            # inside the tube
])
def test_ring_hand_cases(o, d, expected):
    got = _both(RING_WORLD, o, d)
    if np.isinf(expected):
        assert np.isinf(got)
    else:
        assert expected - 1e-3 <= got <= expected + 1e-12  # never beyond the true hit


@pytest.mark.parametrize("o, d, expected", [
    ((1, 1, 2), (0, 0, -1), 2.0), ((1, 1, 2), (0, 0, 1), 2.0), ((1, 1, 1), (1, 0, 1),
                                                                3 * np.sqrt(2.0)),
    ((1, 1, 2), (1, 0, 0), 20.0), ((1, 1, -1), (1, 0, 0), 0.0), ((1, 1, 4.5), (0, 0, -1), 0.0),
])
def test_ground_ceiling_and_max_dist(o, d, expected):
    assert _both(BOX_WORLD, o, d, max_dist=20.0, bounds=True) == pytest.approx(expected)


@pytest.mark.parametrize("bounds", [True, False])
def test_hits_lie_on_the_surface_and_the_way_is_free(bounds):
    w = random_world(9, 25, 25, size=(20.0, 20.0, 5.0))
    rng = np.random.default_rng(9)
    o = uniform_points(rng, w, 3000, margin=0.0)
    d = rng.normal(size=(3000, 3))
    t = ray_cast(w, o, d, 25.0, bounds=bounds)
    np.testing.assert_allclose(t, ray_cast_reference(w, o, d, 25.0, bounds=bounds), atol=1e-9)
    u = d / np.linalg.norm(d, axis=1, keepdims=True)
    start = signed_distance_reference(w, o, bounds=bounds)
    assert np.all(t[start <= 0] == 0.0) and np.all(t[start > 1e-9] > 0)
    hit = (t < 25.0) & (start > 0)
    sd_hit = signed_distance_reference(w, o[hit] + t[hit, None] * u[hit], bounds=bounds)
    assert np.all(np.abs(sd_hit) <= RAY_TOL + 1e-9)
    assert np.mean(hit) > 0.1
    _, ids = signed_distance_nearest(w, o[hit] + t[hit, None] * u[hit], bounds=bounds)
    assert np.sum(ids >= w.columns.shape[0]) > 20  # rings are hit too
    frac = np.linspace(0.0, 1.0, 40, endpoint=False)
    free = start > 0
    way = o[free, None] + (t[free, None] * frac)[..., None] * u[free, None]  # (K, 40, 3)
    assert np.all(signed_distance_reference(w, way, bounds=bounds) > -1e-9)


def test_camera_sized_batch_shape():
    w = random_world(2, 30, 30, size=(20.0, 20.0, 5.0))
    o = np.broadcast_to([1.0, 10.0, 2.0], (96, 160, 3))
    d = np.random.default_rng(0).normal(size=(96, 160, 3))
    t = ray_cast(w, o, d, 20.0)
    assert t.shape == (96, 160) and np.all((t >= 0) & (t <= 20.0))


def test_bad_rays_raise():
    with pytest.raises(GeometryError):
        ray_cast(BOX_WORLD, np.zeros((2, 3)), np.array([[1.0, 0, 0], [0, 0, 0]]))
    with pytest.raises(GeometryError):
        ray_cast(BOX_WORLD, np.zeros((2, 3)), np.ones((3, 3)))
    with pytest.raises(GeometryError):
        ray_cast(BOX_WORLD, np.zeros((2, 3)), np.ones((2, 3)), max_dist=0.0)
