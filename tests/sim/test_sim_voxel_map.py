"""The classical planner's map: fusion with free-space clearing, incremental inflation, NaN depth,
the trajectory check, and one plan."""

from __future__ import annotations

import numpy as np
import pytest

from e2eplan.frames import yaw_quaternion
from e2eplan.geometry import World, signed_distance
from e2eplan.render import make_renderer
from e2eplan.render.camera import Camera
from e2eplan.sim.planners.base import VehicleState
from e2eplan.sim.planners.classical import ClassicalPlanner
from e2eplan.sim.planners.voxel_map import VoxelMap, ball_offsets
from tests.sim.sim_cases import params

pytest.importorskip("open3d")

WORLD = World(np.array([[6.0, 5.0, 0.5, 4.0]]), np.zeros((0, 6)), np.array([12.0, 10.0, 4.0]))
CAM = Camera()
POSE = (np.array([2.0, 5.0, 1.5]), yaw_quaternion(0.0))


def _map(res=0.15, **kw):
    return VoxelMap(WORLD.size, res, 0.25, 0.0, CAM, max_range=kw.get("max_range", 10.0),
                    pixel_stride=kw.get("stride", 2), log_odds=(0.85, 0.4, -2.0, 3.5))


def _depth():
    with make_renderer("open3d", WORLD, CAM) as r:
        return r.render(*POSE)


def test_fusion_marks_the_surface_and_clears_the_space_before_it():
    m = _map()
    flips = m.fuse(_depth(), *POSE)
    occ = np.argwhere(m.occupied)
    assert flips > 0 and occ.shape[0] > 20
    centres = m.origin + (occ + 0.5) * m.resolution
    sd = signed_distance(WORLD, centres, bounds=True)
    # every occupied voxel contains an observed surface point: its centre is within half a diagonal of it
    assert np.all(np.abs(sd) <= 0.5 * np.sqrt(3) * m.resolution + 1e-6)
    # the straight line from the camera to the column is free, the column's inside unknown
    line = np.stack([np.linspace(2.5, 5.2, 12), np.full(12, 5.0), np.full(12, 1.5)], 1)
    cells = np.floor(line / m.resolution).astype(int)
    assert np.all(m.logodds[cells[:, 0], cells[:, 1], cells[:, 2]] < 0)
    inside = (np.array([6.0, 5.0, 1.5]) / m.resolution).astype(int)
    assert m.logodds[tuple(inside)] == 0


def test_incremental_inflation_equals_brute_force():
    m = _map(res=0.25)
    m.fuse(_depth(), *POSE)
    # look again from elsewhere: voxels flip both ways
    m.fuse(_depth() * 0 + CAM.far, *POSE)  # no return anywhere: clears what the first image marked
    m.fuse(_depth(), *POSE)
    occ = m.logodds > 0
    ball = ball_offsets(m.inflation / m.resolution)
    ref = np.zeros(occ.shape, np.int64)
    for i, j, k in np.argwhere(occ):
        for d in ball:
            a, b, c = i + d[0], j + d[1], k + d[2]
            if 0 <= a < occ.shape[0] and 0 <= b < occ.shape[1] and 0 <= c < occ.shape[2]:
                ref[a, b, c] += 1
    assert np.array_equal(m.count, ref)
    assert np.array_equal(m.blocked, m.static | (ref > 0))
    # the static part: cells too close to the ground and the ceiling
    z = (np.arange(occ.shape[2]) + 0.5) * m.resolution
    assert np.all(m.static[:, :, z < m.threshold]) and not np.any(m.static[:, :, (z > m.threshold) & (z < 4 - m.threshold)])


def test_no_return_clears_and_nan_depth_is_no_return():
    m = _map()
    m.fuse(_depth(), *POSE)
    before = int(m.occupied.sum())
    nan = np.full(CAM.shape, np.nan, dtype=np.float32)
    nan[::2] = np.inf
    for _ in range(3):
        m.fuse(nan, *POSE)
    assert np.all(np.isfinite(m.logodds))
    assert before > 0 and m.occupied.sum() == 0  # the column, seen at 5 m, was cleared within max_range


def test_points_clear_against_brute_force():
    m = _map()
    m.fuse(_depth(), *POSE)
    rng = np.random.default_rng(3)
    pts = rng.uniform([3, 3, 1], [7, 7, 2], size=(200, 3))
    occ_c = m.origin + (np.argwhere(m.occupied) + 0.5) * m.resolution
    radius = 0.25 + 0.5 * np.sqrt(3) * m.resolution
    for p in pts:
        expected = np.min(np.linalg.norm(occ_c - p, axis=1)) >= radius
        assert m.points_clear(p[None], 0.25) == expected
    assert not m.points_clear(np.array([[1.0, 1.0, 0.1]]), 0.25)  # too close to the ground


def test_classical_plan_goes_around_the_column():
    p = params()
    from e2eplan.expert.stage import settings_of

    pl = ClassicalPlanner(settings_of(p), p.record_experts, p.sim.classical, CAM)
    pl.reset(WORLD.size)
    state = VehicleState(time=0.0, position=POSE[0], velocity=np.zeros(3), acceleration=np.zeros(3),
                         quaternion=POSE[1], yaw=0.0)
    out = pl.plan(_depth(), state, np.array([10.0, 5.0, 1.5]))
    assert out.ok, out.reason
    assert set(out.latency_ms) == {"map", "search", "corridor", "optimisation", "verification", "total"}
    assert out.latency_ms["total"] >= sum(v for k, v in out.latency_ms.items() if k != "total") - 1e-6
    tr = out.trajectory
    assert np.allclose(tr.at(0.0), POSE[0]) and np.allclose(tr.at(tr.t_end), [10.0, 5.0, 1.5], atol=1e-6)
    path = tr.samples(0.0, 0.02)
    assert signed_distance(WORLD, path, bounds=True).min() >= 0.25
    assert np.isfinite(out.objective) and out.objective > 0
    assert pl.trajectory_safe(tr, 0.0)


def test_classical_safe_until_is_the_last_clear_map_sample_before_the_first_blocked_one():
    from e2eplan.expert.stage import settings_of
    from e2eplan.sim.planners.base import Trajectory

    p = params()
    pl = ClassicalPlanner(settings_of(p), p.record_experts, p.sim.classical, CAM)
    pl.reset(WORLD.size)
    # the image is fused at its capture pose (camera_position / camera_quaternion), not the state's
    seen = VehicleState(time=0.0, position=np.array([4.0, 5.0, 1.5]), velocity=np.zeros(3), acceleration=np.zeros(3),
                        quaternion=yaw_quaternion(0.0), yaw=0.0, camera_position=POSE[0], camera_quaternion=POSE[1])
    pl.observe(_depth(), seen)
    reference = _map()
    reference.fuse(_depth(), *POSE)
    assert np.array_equal(pl.map.logodds, reference.logodds)
    # straight through the column (x = 6 ± 0.5) at 1 m/s from x = 2, from t0 = 3 s
    c = np.zeros((1, 6, 3))
    c[0, 0], c[0, 1] = (2.0, 5.0, 1.5), (1.0, 0.0, 0.0)
    tr = Trajectory(c, np.array([8.0]), 3.0)
    dt = p.sim.classical.check_dt
    for t_from in (3.0, 4.3):
        until = pl.safe_until(tr, t_from)
        # brute force: each sample alone (the start's two voxels exempt), in order
        times = np.minimum(t_from + dt * np.arange(int(np.ceil((tr.t_end - t_from) / dt)) + 1), tr.t_end)
        pts = np.array([tr.at(t) for t in times])
        start = tr.at(t_from)
        ok = [np.linalg.norm(q - start) <= 2 * pl.map.resolution or pl.map.points_clear(q[None], 0.25) for q in pts]
        first_bad = ok.index(False)
        assert first_bad > 0 and until == pytest.approx(times[first_bad - 1])
        assert 2.0 + (until - 3.0) <= 6.0 - 0.5 - 0.25 + 1e-9  # the verified part keeps the radius from the surface
        assert not pl.trajectory_safe(tr, t_from)
    # a trajectory that stops short of the column is verified to its end
    short = Trajectory(c, np.array([2.5]), 3.0)
    assert pl.safe_until(short, 3.0) == short.t_end and pl.trajectory_safe(short, 3.0)
    assert pl.safe_until(short, 9.0) == 9.0 and not pl.trajectory_safe(short, 9.0)  # nothing left


# ---------------------------------------------------------------- the kernel against a plain reference


def _cells_crossed(a, b, res):
    """The voxels (ix, iy, iz) the segment a → b crosses from a's, b's excluded (the kernel's DDA, in Python)."""
    import math

    i = [int(math.floor(a[k] / res)) for k in range(3)]
    e = [int(math.floor(b[k] / res)) for k in range(3)]
    step, t, dt = [0] * 3, [math.inf] * 3, [math.inf] * 3
    for k in range(3):
        d = b[k] - a[k]
        if d > 0:
            step[k], t[k], dt[k] = 1, ((i[k] + 1) * res - a[k]) / d, res / d
        elif d < 0:
            step[k], t[k], dt[k] = -1, (i[k] * res - a[k]) / d, -res / d
    out = []
    for _ in range(sum(abs(e[k] - i[k]) for k in range(3))):
        if i == e:
            break
        out.append(tuple(i))
        k = (0 if t[0] < t[2] else 2) if t[0] < t[1] else (1 if t[1] < t[2] else 2)
        i[k] += step[k]
        t[k] += dt[k]
    return out, tuple(e)


def _reference_fuse(logodds, m, depth, pose):
    """One image into ``logodds`` by the module docstring's rule, with sets: every used pixel's ray,
    its return's voxel a hit, the voxels before it misses (its end too when it is no return), a hit
    winning over a miss, each voxel once."""
    from e2eplan.render.camera import optical_to_world

    s = m._pix
    rays = CAM.pixel_rays_optical()[s].reshape(-1, 3)
    norm = np.linalg.norm(rays, axis=1)
    d = CAM.sanitize_depth(depth)[s].reshape(-1).astype(np.float64)
    rng = d * norm
    hit = (d < CAM.far * (1.0 - 1e-6)) & (rng <= m.max_range)
    rng = np.minimum(rng, m.max_range)
    dirs = (rays / norm[:, None]) @ optical_to_world(pose[1]).T
    cam = np.asarray(pose[0], dtype=np.float64)
    shape = logodds.shape
    inside = lambda c: all(0 <= c[k] < shape[k] for k in range(3))  # noqa: E731
    hits, misses = set(), set()
    for r in range(rays.shape[0]):
        end = [cam[k] + dirs[r, k] * rng[r] for k in range(3)]
        cells, e = _cells_crossed(cam, end, m.resolution)
        misses.update(c for c in cells if inside(c))
        if inside(e):
            (hits if hit[r] else misses).add(e)
    for c in hits:  # in float64, stored as float32 (as the kernel does)
        logodds[c] = min(float(logodds[c]) + m.l_hit, m.l_max)
    for c in misses - hits:
        logodds[c] = max(float(logodds[c]) - m.l_miss, m.l_min)


def _poses():
    from e2eplan.frames import yaw_quaternion

    return [POSE, (np.array([3.0, 2.5, 2.2]), yaw_quaternion(0.6)), (np.array([9.5, 6.0, 1.0]), yaw_quaternion(2.8))]


def test_fusion_equals_the_plain_reference_image_by_image():
    m = _map(res=0.25, stride=8)
    ref = np.zeros_like(m.logodds)
    nan = np.full(CAM.shape, np.nan, dtype=np.float32)
    with make_renderer("open3d", WORLD, CAM) as r:
        images = [(r.render(*pose), pose) for pose in _poses()] + [(nan, POSE)]
    for depth, pose in images + images[:2]:
        m.fuse(depth, *pose)
        _reference_fuse(ref, m, depth, pose)
        assert np.array_equal(m.logodds, ref)
    assert (ref > 0).sum() > 10 and (ref < 0).sum() > 100  # it saw something and cleared more


def test_a_scan_stamp_that_wraps_updates_like_fresh_marks():
    from e2eplan.sim.planners.voxel_map import MAX_SCAN

    a, b = _map(res=0.25, stride=8), _map(res=0.25, stride=8)
    with make_renderer("open3d", WORLD, CAM) as r:
        images = [(r.render(*pose), pose) for pose in _poses()]
    # image 0 at the first scan and again at the first after the wrap (the same stamps), others between
    for i in range(MAX_SCAN + 5):
        depth, pose = images[0 if i % MAX_SCAN == 0 else 1 + i % 2]
        a.fuse(depth, *pose)
        b.mark[:] = 0  # b: no stamp of an earlier image can survive
        b.fuse(depth, *pose)
        assert np.array_equal(a.logodds, b.logodds), i
    assert a.scan < MAX_SCAN and a.mark.dtype == np.uint8


def test_fuse_refuses_an_image_of_another_shape():
    m = _map()
    with pytest.raises(ValueError, match="shape"):
        m.fuse(np.ones((CAM.height, CAM.width + 1), np.float32), *POSE)
