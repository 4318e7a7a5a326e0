import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from e2eplan.errors import E2eplanError
from e2eplan.geometry import (
    CEILING_ID,
    GROUND_ID,
    GeometryError,
    World,
    build_sdf_index,
    sd_ceiling,
    sd_columns,
    sd_ground,
    sd_rings,
    signed_distance,
    signed_distance_and_grad,
    signed_distance_nearest,
    signed_distance_reference,
)
from e2eplan.geometry.testing import random_world, uniform_points

COL = np.array([[5.0, 5.0, 1.0, 3.0]])  # centre (5, 5), radius 1, height 3
RING = np.array([[5.0, 5.0, 3.0, 0.0, 2.0, 0.25]])  # axis +x, R 2, r 0.25
RING_Y = np.array([[5.0, 5.0, 3.0, np.pi / 2, 2.0, 0.25]])  # axis +y


@pytest.mark.parametrize("p, expected", [
    ((8.0, 5.0, 1.5), 2.0),                   # beside the side wall
    ((5.0, 5.0, 5.0), 2.0),                   # above the top cap, on the axis
    ((5.0, 5.0, -1.0), 1.0),                  # below the bottom cap
    ((9.0, 5.0, 7.0), 5.0),                   # off the rim: 3-4-5
    ((6.0, 5.0, 1.5), 0.0),                   # on the side
    ((5.0, 5.0, 3.0), 0.0),                   # on the top cap
    ((5.0, 5.0, 1.5), -1.0),                  # on the axis at mid-height: radial wins
    ((5.5, 5.0, 2.8), -0.2),                  # inside, near the top
    ((5.0, 5.6, 1.0), -0.4),                  # inside, near the side
])
def test_column_hand_cases(p, expected):
    assert sd_columns(COL, np.array(p))[0] == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("p, expected", [
    ((5.0, 5.0, 3.0), 2.0 - 0.25),                      # ring centre (in the hole)
    ((8.0, 5.0, 3.0), np.sqrt(4 + 9) - 0.25),           # on the axis, 3 m in front
    ((5.0, 5.0, 5.0), -0.25),                           # on the tube-centre circle (top)
    ((5.0, 7.0, 3.0), -0.25),                           # tube-centre circle (side)
    ((5.0, 8.0, 3.0), 0.75),                            # in the ring plane, outside
    ((5.0, 5.0, 5.25), 0.0),                            # on the outer surface
    ((5.0, 5.0, 4.75), 0.0),                            # on the inner surface
    ((5.1, 5.0, 1.0), -0.15),                           # inside the tube, off plane
])
def test_ring_hand_cases(p, expected):
    assert sd_rings(RING, np.array(p))[0] == pytest.approx(expected, abs=1e-12)


def test_ring_yaw_turns_the_axis():
    # yaw 90 deg: axis +y, so the x offset is in the ring plane
    p = np.array([[5.0, 8.0, 3.0], [7.0, 5.0, 3.0]])
    np.testing.assert_allclose(sd_rings(RING_Y, p)[:, 0], [np.sqrt(13) - 0.25, -0.25],
                               atol=1e-12)


def test_bounds_and_flag():
    w = World(np.zeros((0, 4)), np.zeros((0, 6)), [10, 10, 4])
    p = np.array([[1.0, 1.0, 0.5], [1.0, 1.0, 3.0], [1.0, 1.0, -0.5], [1.0, 1.0, 4.5]])
    np.testing.assert_allclose(sd_ground(p), [0.5, 3.0, -0.5, 4.5])
    np.testing.assert_allclose(sd_ceiling(4.0, p), [3.5, 1.0, 4.5, -0.5])
    np.testing.assert_allclose(signed_distance(w, p), [0.5, 1.0, -0.5, -0.5])
    assert np.all(np.isposinf(signed_distance(w, p, bounds=False)))
    _, ids = signed_distance_nearest(w, p)
    np.testing.assert_array_equal(ids, [GROUND_ID, CEILING_ID, GROUND_ID, CEILING_ID])


def test_world_min_picks_the_nearest():
    w = World(COL, RING + [[0, 0, 0, 0, 0, 0]], [20, 20, 10])
    p = np.array([[5.0, 5.0, 5.0]])  # top of column at 2.0, on the ring's circle at -0.25
    d, ids = signed_distance_nearest(w, p)
    assert d[0] == pytest.approx(-0.25) and ids[0] == 1
    assert signed_distance(w, np.array([9.0, 9.0, 9.5]))[()] == pytest.approx(0.5)  # ceiling


@pytest.mark.parametrize("bounds", [True, False])
def test_fast_path_equals_reference(big_world, bounds):
    rng = np.random.default_rng(7)
    p = uniform_points(rng, big_world, 50_000, margin=2.0)  # some outside the index box
    np.testing.assert_allclose(signed_distance(big_world, p, bounds=bounds),
                               signed_distance_reference(big_world, p, bounds=bounds),
                               rtol=0, atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), n_col=st.integers(0, 8), n_ring=st.integers(0, 8),
       cell=st.sampled_from([None, 0.3, 1.7]))
def test_index_is_exact_for_any_world_and_cell(seed, n_col, n_ring, cell):
    w = random_world(seed, n_col, n_ring, size=(8.0, 6.0, 4.0))
    rng = np.random.default_rng(seed)
    p = uniform_points(rng, w, 400, margin=1.0)
    for bounds in (True, False):
        index = build_sdf_index(w, bounds=bounds, cell=cell)
        d, _ = signed_distance_nearest(w, p, bounds=bounds, index=index)
        np.testing.assert_allclose(d, signed_distance_reference(w, p, bounds=bounds),
                                   rtol=0, atol=1e-12)


def test_cache_follows_in_place_edits():
    w = World(COL.copy(), RING.copy(), [20, 20, 10])
    p = np.array([[6.2, 5.0, 1.0]])
    assert signed_distance(w, p)[0] == pytest.approx(0.2)
    w.columns[0, 2] += 0.3
    assert signed_distance(w, p)[0] == pytest.approx(-0.1)


def test_grad_matches_finite_differences(small_world):
    rng = np.random.default_rng(2)
    p = uniform_points(rng, small_world, 3000, margin=0.3)
    d, g = signed_distance_and_grad(small_world, p)
    eps = 1e-6
    fd = np.stack([(signed_distance(small_world, p + eps * e) -
                    signed_distance(small_world, p - eps * e)) / (2 * eps)
                   for e in np.eye(3)], axis=-1)
    ok = np.all(np.isfinite(fd), axis=1)
    err = np.linalg.norm(fd - g, axis=1)[ok]
    # kinks (ties, axis, edges) give a few mismatches; the bulk must agree
    assert np.mean(err < 1e-5) > 0.99
    np.testing.assert_allclose(np.linalg.norm(g, axis=1), 1.0, atol=1e-12)


def test_grad_on_axis_and_centre_is_finite_unit():
    w = World(COL, RING + [[10, 0, 0, 0, 0, 0]], [30, 30, 10])
    p = np.array([[5.0, 5.0, 1.5], [15.0, 5.0, 3.0], [15.0, 5.0, 5.0]])
    d, g = signed_distance_and_grad(w, p, bounds=False)
    assert np.all(np.isfinite(g))
    np.testing.assert_allclose(np.linalg.norm(g, axis=1), 1.0)
    np.testing.assert_allclose(d, [-1.0, 1.75, -0.25])


@pytest.mark.parametrize("bad", [np.zeros((4, 2)), np.array([[0.0, np.nan, 1.0]]), 3.0])
def test_bad_points_raise(small_world, bad):
    with pytest.raises(GeometryError):
        signed_distance(small_world, bad)
    assert issubclass(GeometryError, E2eplanError)


def test_shape_is_kept(small_world):
    p = np.full((2, 5, 3), 1.0)
    assert signed_distance(small_world, p).shape == (2, 5)
    assert signed_distance_and_grad(small_world, p)[1].shape == (2, 5, 3)
