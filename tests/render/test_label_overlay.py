"""The label overlay of ``inspect dataset.h5 --sample N``: planning frame → camera pixels."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from e2eplan.frames import flatness_quaternion
from e2eplan.render.camera import Camera
from e2eplan.render.preview import (
    CUBE_EDGES,
    cube_corners,
    depth_points_planning,
    planning_to_optical,
    planning_yaw_of_attitude,
)

finite = st.floats(-6.0, 6.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(ax=finite, ay=finite, az=st.floats(-5.0, 6.0), yaw=st.floats(-3.1, 3.1))
def test_planning_yaw_is_recovered_from_the_flatness_attitude(ax, ay, az, yaw):
    q = flatness_quaternion(np.array([ax, ay, az]), yaw)
    got = float(planning_yaw_of_attitude(q))
    assert abs(np.angle(np.exp(1j * (got - yaw)))) < 1e-7


def test_a_point_ahead_of_an_untilted_camera_projects_to_the_image_centre():
    cam = Camera()
    q = flatness_quaternion(np.zeros(3), 0.7)
    p_opt = planning_to_optical(np.array([[5.0, 0.0, 0.0]]), np.array([3.0, 4.0, 1.5]), q)
    np.testing.assert_allclose(p_opt, [[0.0, 0.0, 5.0]], atol=1e-12)
    np.testing.assert_allclose(cam.project(p_opt), [[cam.cx, cam.cy]], atol=1e-9)
    # left in the planning frame (+y) is left in the image (smaller u), up (+z) is up (smaller v)
    uv = cam.project(planning_to_optical(np.array([[5.0, 1.0, 0.0], [5.0, 0.0, 1.0]]), np.zeros(3), q))
    assert uv[0, 0] < cam.cx and uv[1, 1] < cam.cy


@settings(max_examples=25, deadline=None)
@given(ax=finite, ay=finite, yaw=st.floats(-3.1, 3.1), d=st.floats(0.5, 15.0))
def test_depth_returns_round_trip_through_the_planning_frame(ax, ay, yaw, d):
    cam = Camera(width=32, height=20)
    q = flatness_quaternion(np.array([ax, ay, 0.0]), yaw)
    position = np.array([1.0, -2.0, 1.2])
    depth = np.full((cam.height, cam.width), d, dtype=np.float32)
    depth[0, 0] = cam.far  # no return: left out
    cloud = depth_points_planning(depth, cam, position, q)
    assert cloud.shape == (cam.height * cam.width - 1, 3)
    p_opt = planning_to_optical(cloud, position, q)
    np.testing.assert_allclose(p_opt[:, 2], d, rtol=1e-5)  # z-depth back
    v, u = np.divmod(np.arange(1, cam.height * cam.width), cam.width)
    np.testing.assert_allclose(cam.project(p_opt), np.stack([u + 0.5, v + 0.5], -1), atol=1e-3)


def test_cube_corners_and_edges():
    corners = cube_corners(np.array([[1.0, 2.0, 3.0]]), np.array([0.5]))
    assert corners.shape == (1, 8, 3)
    np.testing.assert_allclose(corners[0].min(0), [0.5, 1.5, 2.5])
    np.testing.assert_allclose(corners[0].max(0), [1.5, 2.5, 3.5])
    assert len(CUBE_EDGES) == 12
    lengths = [np.linalg.norm(corners[0, a] - corners[0, b]) for a, b in CUBE_EDGES]
    np.testing.assert_allclose(lengths, 1.0)
