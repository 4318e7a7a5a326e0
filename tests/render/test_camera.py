"""The camera model (DESIGN §2) against hand-computed pixels, and depth sanitising."""

from __future__ import annotations

import numpy as np
import pytest

from e2eplan.errors import ConfigError
from e2eplan.frames import yaw_quaternion
from e2eplan.render.camera import (
    R_BODY_OPTICAL,
    Camera,
    camera_from_attrs,
    optical_to_world,
)
from tests.support.render_synthetic import params


def test_default_intrinsics_by_hand():
    cam = Camera()
    # 160 px over 90°: fx = 80 / tan(45°) = 80
    assert cam.fx == pytest.approx(80.0) and cam.fy == pytest.approx(80.0)
    assert (cam.cx, cam.cy) == (80.0, 48.0)
    np.testing.assert_allclose(cam.intrinsics(), [[80, 0, 80], [0, 80, 48], [0, 0, 1]])
    assert cam.vfov_deg == pytest.approx(2 * np.degrees(np.arctan(48 / 80)))
    assert set(cam.attrs()) == {"width", "height", "hfov_deg", "near", "far", "fx", "fy", "cx", "cy"}
    assert camera_from_attrs(cam.attrs()) == cam


def test_pixel_rays_by_hand():
    cam = Camera()
    rays = cam.pixel_rays_optical()
    assert rays.shape == (96, 160, 3)
    np.testing.assert_allclose(rays[0, 0], [-79.5 / 80, -47.5 / 80, 1.0])  # top-left: left and up
    np.testing.assert_allclose(rays[95, 159], [79.5 / 80, 47.5 / 80, 1.0])  # bottom-right
    np.testing.assert_allclose(rays[48, 80], [0.5 / 80, 0.5 / 80, 1.0])  # just right of and below the axis
    # body frame: optical z = body x, optical x = body -y, optical y = body -z
    np.testing.assert_allclose(R_BODY_OPTICAL @ [0, 0, 1], [1, 0, 0])
    np.testing.assert_allclose(R_BODY_OPTICAL @ [1, 0, 0], [0, -1, 0])
    np.testing.assert_allclose(R_BODY_OPTICAL @ [0, 1, 0], [0, 0, -1])
    body = cam.pixel_rays_body()
    np.testing.assert_allclose(body[0, 0], [1.0, 79.5 / 80, 47.5 / 80])  # top-left looks left (+y) and up (+z)


def test_project_inverts_the_rays():
    cam = Camera(width=64, height=40, hfov_deg=70.0)
    rays = cam.pixel_rays_optical()
    uv = cam.project(rays * 3.7)
    u, v = np.meshgrid(np.arange(64) + 0.5, np.arange(40) + 0.5)
    np.testing.assert_allclose(uv[..., 0], u, atol=1e-9)
    np.testing.assert_allclose(uv[..., 1], v, atol=1e-9)
    assert np.all(cam.project(np.array([[0.0, 0.0, -1.0]])) == -1.0)


def test_world_rays_follow_the_attitude():
    cam = Camera()
    yaw = np.pi / 2  # heading north
    np.testing.assert_allclose(optical_to_world(yaw_quaternion(yaw)) @ [0, 0, 1], [0, 1, 0], atol=1e-12)
    rays = cam.pixel_rays_world(yaw_quaternion(yaw))
    # the optical-axis component of every ray is 1 (z-depth = ray parameter)
    np.testing.assert_allclose(rays @ np.array([0.0, 1.0, 0.0]), 1.0)
    # u grows to the right of the heading: body -y = world +x when heading north
    assert rays[48, 159, 0] > 0 > rays[48, 0, 0]
    # v grows down
    assert rays[95, 80, 2] < 0 < rays[0, 80, 2]
    with pytest.raises(ValueError):
        optical_to_world(np.zeros(4))


def test_sanitize_depth_no_return_and_clipping():
    cam = Camera(near=0.1, far=20.0)
    raw = np.array([[np.nan, np.inf, -np.inf, 0.0], [-1.0, 0.05, 5.0, 25.0]])
    out = cam.sanitize_depth(raw)
    assert out.dtype == np.float32
    np.testing.assert_array_equal(out, np.array([[20, 20, 20, 20], [20, 0.1, 5, 20]], dtype=np.float32))


def test_depth_from_ray_length():
    cam = Camera()
    t = np.full(cam.shape, 10.0)
    z = cam.depth_from_ray_length(t)
    assert z[0, 0] == pytest.approx(10.0 / np.sqrt(1 + (79.5 / 80) ** 2 + (47.5 / 80) ** 2))
    assert np.all(z <= 10.0)


@pytest.mark.parametrize(
    "override, word",
    [("common.camera.near=30", "near"), ("common.camera.far=70", "far"), ("common.camera.width=0", "width"),
     ("common.camera.hfov_deg=180", "hfov_deg"), ("render_dataset.renderer=opengl", "renderer"),
     ("render_dataset.chunk_images=32", "chunk_images"), ("render_dataset.dropout=1.5", "dropout")],
)
def test_bad_camera_and_stage_settings_refused(override, word):
    with pytest.raises(ConfigError, match=word):
        params(override)


def test_import_has_no_renderer_side_effects():
    """e2eplan.config imports the camera and the config: neither loads PyBullet or Open3D."""
    import subprocess
    import sys

    code = ("import sys, e2eplan.config, e2eplan.render, e2eplan.render.dataset_io, e2eplan.render.base; "
            "print(int('pybullet' in sys.modules), int('open3d' in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["0", "0"]
