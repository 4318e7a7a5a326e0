"""Both depth renderers: a known scene, the exact geometry, each other, the TinyRenderer facts."""

from __future__ import annotations

import numpy as np
import pytest

from e2eplan.errors import E2eplanError
from e2eplan.frames import flatness_quaternion, rotation_to_quaternion, yaw_quaternion
from e2eplan.geometry import World, ray_cast
from e2eplan.render.base import RENDERERS, make_renderer
from e2eplan.render.camera import Camera
from e2eplan.render.pybullet_renderer import CLEAR_DEPTH, linearise_depth
from e2eplan.world.io import read_worlds

CAM = Camera()


def empty_world(ceiling: float = 6.0) -> World:
    return World(columns=np.zeros((0, 4)), rings=np.zeros((0, 6)), size=[30.0, 30.0, ceiling])


def roll_quaternion(roll: float, yaw: float = 0.0) -> np.ndarray:
    c, s = np.cos(roll), np.sin(roll)
    Rx = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    cy, sy = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rotation_to_quaternion(Rz @ Rx)


def exact_depth(world: World, cam: Camera, position: np.ndarray, q: np.ndarray) -> np.ndarray:
    """z-depth (H, W) from the exact ray cast: t · (unit ray · optical axis), clipped as the camera does."""
    rays = cam.pixel_rays_world(q)  # optical-axis component 1
    norm = np.linalg.norm(rays, axis=-1)
    t = ray_cast(world, np.broadcast_to(position, rays.shape), rays / norm[..., None], np.inf)
    return cam.sanitize_depth(t / norm)


@pytest.fixture(scope="module")
def world(pipeline):
    return read_worlds(pipeline["worlds"])[1].world


@pytest.fixture(scope="module")
def poses(world):
    """Poses inside the world: level, yawed, and tilted by a flatness attitude."""
    rng = np.random.default_rng(3)
    out = []
    for i in range(6):
        p = np.array([rng.uniform(2, 6), rng.uniform(8, 22), rng.uniform(1.0, 3.0)])
        yaw = rng.uniform(-0.7, 0.7)
        a = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-2, 2)]) if i % 2 else np.zeros(3)
        out.append((p, flatness_quaternion(a, yaw)))
    return out


@pytest.fixture(scope="module")
def images(world, poses):
    out = {}
    for kind in RENDERERS:
        with make_renderer(kind, world, CAM) as r:
            out[kind] = np.stack([r.render(p, q) for p, q in poses])
    return out


@pytest.mark.parametrize("kind", RENDERERS)
def test_column_straight_ahead(kind):
    """One column of radius 0.5 at 10 m along x: its near face is 9.5 m away."""
    world = World(columns=[[15.0, 10.0, 0.5, 6.0]], rings=np.zeros((0, 6)), size=[30, 30, 6])
    with make_renderer(kind, world, CAM) as r:
        depth = r.render([5.0, 10.0, 1.5], yaw_quaternion(0.0))
    assert depth.shape == (96, 160) and depth.dtype == np.float32
    centre = depth[47:49, 79:81]
    np.testing.assert_allclose(centre, 9.5, atol=0.02)
    # the column spans ±atan(0.5/10) about the axis: ≈ ±4 px; beyond it the far ground/ceiling
    row = depth[40]
    assert np.all(row[76:84] < 10.0) and row[70] > 10.0 and row[90] > 10.0


@pytest.mark.parametrize("kind", RENDERERS)
def test_left_obstacle_appears_left(kind):
    """A column to the body's left (+y) shows up in the left half of the image (u < W/2)."""
    world = World(columns=[[15.0, 14.0, 0.5, 6.0]], rings=np.zeros((0, 6)), size=[30, 30, 6])
    with make_renderer(kind, world, CAM) as r:
        depth = r.render([5.0, 10.0, 3.0], yaw_quaternion(0.0))
    cols = np.flatnonzero(depth[48] < 12.0)
    assert cols.size and cols.max() < 80
    assert abs(cols.mean() - (80 - 80 * 4 / 10)) < 3  # u ≈ cx − fx·y/x


@pytest.mark.parametrize("kind", RENDERERS)
@pytest.mark.parametrize("roll", [0.0, np.pi / 2, -np.pi / 2])
def test_ground_plane_pixel_centres(kind, roll):
    """The ground seen level (rows) and rolled ±90° (columns) matches the pixel-centre rays to < 2 mm.

    This pins TinyRenderer's half-pixel offsets on both axes: a half-pixel error would be ≥ 5 cm here.
    """
    world = empty_world(ceiling=200.0)
    p, q = np.array([5.0, 10.0, 1.5]), roll_quaternion(roll)
    with make_renderer(kind, world, CAM) as r:
        depth = r.render(p, q)
    exact = exact_depth(world, CAM, p, q)
    seen = exact < 19.0
    assert seen.mean() > 0.3
    assert np.abs(depth - exact)[seen].max() < 2e-3


def test_tinyrenderer_clear_value_is_no_return():
    """Pixels that see no triangle hold TinyRenderer's clear value, 1 − 2⁻²⁴ for a 0.1 m near plane.

    Camera near 0.2 → render near plane 0.1 m. Far outside the area and looking away from it, the
    upper half sees nothing; the lower half sees the ground. (With a 0.05 m near plane the clear
    value reads 1.0 instead: the renderer treats every buffer value ≥ 1 − 2⁻²⁴ as no return.)
    """
    cam = Camera(near=0.2)
    world = empty_world(ceiling=6.0)
    with make_renderer("pybullet", world, cam) as r:
        q = yaw_quaternion(np.pi)
        buf = r.depth_buffer([-500.0, 10.0, 1.5], q)
        depth = r.render([-500.0, 10.0, 1.5], q)
        horizon = r.render([5.0, 10.0, 1.5], yaw_quaternion(0.0))[48]
    assert np.all(buf[:40] == CLEAR_DEPTH) and CLEAR_DEPTH == np.float32(1 - 2**-24)
    assert np.all(depth[:40] == np.float32(cam.far))
    assert np.all(depth[buf >= CLEAR_DEPTH] == np.float32(cam.far))
    assert np.all(horizon == np.float32(cam.far))  # ground and ceiling beyond 20 m at the horizon


def test_linearise_depth():
    n, f = 0.05, 20.0
    z = np.array([0.05, 1.0, 10.0, 19.99])
    d = (f / (f - n)) * (1 - n / z)  # OpenGL window depth of z
    np.testing.assert_allclose(linearise_depth(d, n, f), z, rtol=1e-9)
    assert np.all(np.isinf(linearise_depth(np.array([CLEAR_DEPTH, 1.0], dtype=np.float32), n, f)))
    assert np.isfinite(linearise_depth(np.float32(d[-1]), n, f))


@pytest.mark.parametrize("kind", RENDERERS)
def test_forward_acceleration_pitches_the_camera_down(kind):
    """Accelerating forward tilts the thrust (body z) forward: the camera looks down, the horizon rises."""
    world = empty_world(ceiling=200.0)
    with make_renderer(kind, world, CAM) as r:
        level = r.render([5.0, 10.0, 1.5], flatness_quaternion(np.zeros(3), 0.0))
        tilted = r.render([5.0, 10.0, 1.5], flatness_quaternion(np.array([4.0, 0.0, 0.0]), 0.0))
    first_ground = lambda d: int(np.flatnonzero(d[:, 80] < CAM.far)[0])  # noqa: E731
    assert first_ground(tilted) < first_ground(level) - 10


def test_renderers_agree(images):
    diff = np.abs(images["pybullet"] - images["open3d"])
    median, p90, p99, p999 = np.percentile(diff, [50, 90, 99, 99.9])
    print(f"\npybullet vs open3d over {diff.size} px: median {median * 1000:.3f} mm, p90 {p90 * 1000:.2f} mm, "
          f"p99 {p99 * 1000:.2f} mm, p99.9 {p999 * 1000:.1f} mm, > 5 cm: {np.mean(diff > 0.05) * 100:.3f} %, "
          f"max {diff.max():.2f} m")
    assert median < 1e-3
    assert p90 < 1e-2
    assert np.mean(diff > 0.05) < 0.03  # silhouette edges only


def test_renderers_match_exact_ray_cast(world, poses, images):
    """Away from silhouette edges both renderers give the exact z-depth within the tessellation error."""
    rng = np.random.default_rng(0)
    errors = {k: [] for k in RENDERERS}
    for i, (p, q) in enumerate(poses[:4]):
        ref = images["open3d"][i]
        pad = np.pad(ref, 1, mode="edge")
        win = np.stack([pad[dv:dv + 96, du:du + 160] for dv in range(3) for du in range(3)])
        smooth = (win.max(0) - win.min(0)) < 0.1
        v, u = np.nonzero(smooth)
        pick = rng.choice(v.size, 100, replace=False)
        v, u = v[pick], u[pick]
        rays = CAM.pixel_rays_world(q)[v, u]  # (100, 3), optical-axis component 1
        norm = np.linalg.norm(rays, axis=-1)
        t = ray_cast(world, np.broadcast_to(p, rays.shape), rays / norm[:, None], np.inf)
        exact = CAM.sanitize_depth(t / norm)  # z-depth = t · (unit ray · optical axis) = t / |ray|
        for k in RENDERERS:
            errors[k].append(np.abs(images[k][i][v, u] - exact))
    for k, e in errors.items():
        e = np.concatenate(e)
        print(f"\n{k} vs exact ray_cast on {e.size} smooth pixels: median {np.median(e) * 1000:.2f} mm, max {e.max() * 1000:.1f} mm")
        assert np.median(e) < 5e-3
        assert e.max() < 0.05


def test_unknown_renderer_and_bad_pose_refused():
    with pytest.raises(E2eplanError, match="unknown renderer 'opengl'"):
        make_renderer("opengl", empty_world())
    with make_renderer("open3d", empty_world()) as r:
        with pytest.raises(ValueError, match="position_world"):
            r.render([np.nan, 0, 1], yaw_quaternion(0.0))
        with pytest.raises(ValueError, match="quaternion"):
            r.render([1, 1, 1], np.zeros(4))


def test_small_camera_and_close_is_idempotent():
    cam = Camera(width=33, height=21, hfov_deg=60.0, near=0.2, far=8.0)
    world = World(columns=[[6.0, 10.0, 0.5, 6.0]], rings=np.zeros((0, 6)), size=[30, 30, 6])
    out = {}
    for kind in RENDERERS:
        r = make_renderer(kind, world, cam)
        out[kind] = r.render([2.0, 10.0, 3.0], yaw_quaternion(0.0))
        r.close()
        r.close()
    assert out["pybullet"].shape == (21, 33)
    np.testing.assert_allclose(out["pybullet"][10, 16], 3.5, atol=0.02)  # odd width: the centre pixel is on the axis
    assert np.median(np.abs(out["pybullet"] - out["open3d"])) < 1e-3
    assert out["open3d"].max() == np.float32(8.0)


def test_pybullet_frustum_culling_leaves_the_image_unchanged():
    """Culled (hidden) bodies lie wholly outside the view: the images are bit-identical."""
    import numpy as np

    from e2eplan.config import load_params
    from e2eplan.frames import flatness_quaternion
    from e2eplan.render.camera import Camera
    from e2eplan.render.pybullet_renderer import PyBulletDepthRenderer
    from e2eplan.world.generate import generate_world

    world = generate_world(load_params(overrides=["gen_worlds.width=30", "gen_worlds.length=30"]).gen_worlds, 0)
    rng = np.random.default_rng(1)
    plain = PyBulletDepthRenderer(world, Camera(), cull=False)
    culled = PyBulletDepthRenderer(world, Camera(), cull=True)
    hidden = 0
    for _ in range(25):
        pos = np.array([rng.uniform(1, 29), rng.uniform(1, 29), rng.uniform(0.5, 4.0)])
        q = flatness_quaternion(rng.normal(0, 3, 3), rng.uniform(-np.pi, np.pi))
        np.testing.assert_array_equal(plain.render(pos, q), culled.render(pos, q))
        hidden += int((~culled._shown).sum())
    assert hidden > 0  # the culling did hide something
    plain.close()
    culled.close()
