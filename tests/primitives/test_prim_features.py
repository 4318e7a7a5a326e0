"""The planning-frame transform, the end-distance normalisation, nearest labels and the k-means core."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from e2eplan.frames import planning_to_world, world_to_planning
from e2eplan.primitives.features import nearest_primitive, primitive_features, rms_distance, squared_distances
from e2eplan.primitives.library import build_library, canonical_order

coord = st.floats(-100, 100, allow_nan=False, allow_infinity=False)
yaws = st.floats(-10, 10, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(points=arrays(np.float64, (3, 6, 3), elements=coord), origin=arrays(np.float64, (3, 3), elements=coord),
       yaw=arrays(np.float64, (3,), elements=yaws))
def test_planning_frame_round_trip(points, origin, yaw):
    plan = world_to_planning(points, origin, yaw)
    np.testing.assert_allclose(planning_to_world(plan, origin, yaw), points, atol=1e-9)
    # a rigid motion: distances to the origin and heights above it are kept
    np.testing.assert_allclose(np.linalg.norm(plan, axis=-1), np.linalg.norm(points - origin[:, None], axis=-1), atol=1e-9)
    np.testing.assert_allclose(plan[..., 2], points[..., 2] - origin[:, None, 2], atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(yaw=yaws, d=st.floats(0.1, 50), origin=arrays(np.float64, (3,), elements=coord))
def test_heading_is_planning_x(yaw, d, origin):
    ahead = origin + d * np.array([np.cos(yaw), np.sin(yaw), 0.0])
    left = origin + d * np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    plan = world_to_planning(np.stack([ahead, left])[None], origin[None], np.array([yaw]))[0]
    np.testing.assert_allclose(plan, [[d, 0, 0], [0, d, 0]], atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(points=arrays(np.float64, (4, 5, 3), elements=st.floats(-20, 20)), origin=arrays(np.float64, (4, 3), elements=coord),
       yaw=arrays(np.float64, (4,), elements=yaws), horizon=st.floats(0.5, 30))
def test_normalisation_keeps_directions_and_puts_end_at_horizon(points, origin, yaw, horizon):
    world = points + origin[:, None]
    ends = np.linalg.norm(points[:, -1], axis=-1)
    feats = primitive_features(world, origin, yaw, horizon)
    plan = world_to_planning(world, origin, yaw)
    ok = ends > 1e-3
    np.testing.assert_allclose(np.linalg.norm(feats[ok, -1], axis=-1), horizon, rtol=1e-9)
    np.testing.assert_allclose(feats[~ok], plan[~ok], atol=1e-9)  # degenerate chains stay unscaled
    # every point keeps its direction from the origin: a positive uniform scale per chain
    scale = horizon / np.maximum(ends, 1e-3)
    np.testing.assert_allclose(feats[ok], plan[ok] * scale[ok, None, None], rtol=1e-9, atol=1e-9)
    cross = np.cross(feats, plan)
    np.testing.assert_allclose(cross, 0.0, atol=1e-6 * max(1.0, horizon) * 400)
    assert np.all(np.einsum("mpd,mpd->mp", feats, plan) >= -1e-9)


def test_features_do_not_depend_on_where_or_which_way_the_robot_stands():
    rng = np.random.default_rng(1)
    chain = np.cumsum(rng.normal(0, 1, (1, 20, 3)), axis=1)
    a = primitive_features(planning_to_world(chain, np.array([[3.0, 4.0, 1.0]]), np.array([0.3])),
                           np.array([[3.0, 4.0, 1.0]]), np.array([0.3]), 8.0)
    b = primitive_features(planning_to_world(chain, np.array([[-7.0, 2.0, 5.0]]), np.array([2.9])),
                           np.array([[-7.0, 2.0, 5.0]]), np.array([2.9]), 8.0)
    np.testing.assert_allclose(a, b, atol=1e-9)
    assert abs(np.linalg.norm(a[0, -1]) - 8.0) < 1e-9


def test_nearest_primitive_is_brute_force_argmin():
    rng = np.random.default_rng(2)
    x, c = rng.normal(size=(300, 20, 3)), rng.normal(size=(7, 20, 3))
    labels, d2 = nearest_primitive(x, c)
    brute = np.array([[np.sum((xi - ck) ** 2) for ck in c] for xi in x])
    np.testing.assert_array_equal(labels, brute.argmin(1))
    np.testing.assert_allclose(d2, brute.min(1), rtol=1e-12)
    np.testing.assert_allclose(squared_distances(x, c, chunk_floats=100), brute, rtol=1e-12)  # chunking
    np.testing.assert_allclose(rms_distance(d2, 20), np.sqrt(brute.min(1) / 20))


def test_build_library_recovers_separated_clusters_in_canonical_order():
    rng = np.random.default_rng(3)
    centres = rng.normal(0, 10, (4, 6, 3))
    sizes = np.array([50, 30, 30, 10])
    x = np.concatenate([c + rng.normal(0, 0.05, (n, 6, 3)) for c, n in zip(centres, sizes)])
    train = np.arange(len(x))
    lib = build_library(x, x, train, 4, n_init=3, seed=0)
    np.testing.assert_array_equal(lib.counts, [50, 30, 30, 10])
    assert np.all(np.diff(lib.counts) <= 0)
    # the two size-30 clusters are ordered by their coordinates
    flat = lib.primitives.reshape(4, -1)
    assert tuple(flat[1]) < tuple(flat[2])
    np.testing.assert_array_equal(canonical_order(lib.primitives, lib.counts), np.arange(4))
    # each primitive is the mean of its members, each label the nearest primitive
    for k in range(4):
        np.testing.assert_allclose(lib.primitives[k], x[lib.assignment == k].mean(0), atol=1e-12)
    np.testing.assert_array_equal(lib.assignment, nearest_primitive(x, lib.primitives)[0])
    assert abs(lib.inertia - lib.squared_distance.sum()) < 1e-9
