"""The map-free depth gate (e2eplan.model.gate): frames, projection edge cases, the fast path against
the exact reference, and trajectories against exact scene geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from e2eplan.frames import planning_to_world, quaternion_to_rotation, yaw_quaternion
from e2eplan.model.gate import (
    BLOCKED,
    FREE,
    PARTIAL,
    UNKNOWN,
    DepthGate,
    GateSettings,
    footprint_min_reference,
    footprints,
    optical_from_planning,
    optical_from_world,
    sample_positions,
    sample_times,
)
from e2eplan.render.camera import R_BODY_OPTICAL
from e2eplan.traj import poly
from tests.model.gate_scenes import (
    CAM,
    R0,
    Scene,
    blocky_depth,
    check_optical,
    distances,
    flat,
    gate_with,
    hover,
    line_coeffs,
    measured_points,
    quat_axis,
    random_poly,
    random_scene,
    random_trajectories,
    render,
)

SEEDS = st.integers(0, 2**32 - 1)
FEW = settings(max_examples=25, deadline=None)


# ---------------------------------------------------------------------------------------- frames


def test_optical_from_world_known_points():
    # facing world +y: straight ahead (0, 3, 0) → (0, 0, 3); body left is world −x
    R, t = optical_from_world(np.array([1.0, 2.0, 3.0]), yaw_quaternion(math.pi / 2))
    np.testing.assert_allclose(R @ np.array([1.0, 5.0, 3.0]) + t, [0, 0, 3], atol=1e-12)
    np.testing.assert_allclose(R @ np.array([0.0, 5.0, 3.5]) + t, [-1, -0.5, 3], atol=1e-12)
    # nose pitched straight down (+90° about body y): a point 2 m below is 2 m ahead
    R, t = optical_from_world(np.zeros(3), quat_axis([0, 1, 0], math.pi / 2))
    np.testing.assert_allclose(R @ np.array([0.0, 0.0, -2.0]) + t, [0, 0, 2], atol=1e-12)
    # rolled +90° about body x: body left (+y) is world up, so a point above appears at small u
    R, t = optical_from_world(np.zeros(3), quat_axis([1, 0, 0], math.pi / 2))
    np.testing.assert_allclose(R @ np.array([3.0, 0.0, 1.0]) + t, [-1, 0, 3], atol=1e-12)


@FEW
@given(seed=SEEDS)
def test_optical_from_world_matches_the_cameras_world_rays(seed):
    rng = np.random.default_rng(seed)
    q, c = rng.normal(size=4), rng.normal(size=3) * 5
    R, t = optical_from_world(c, q)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    s = rng.uniform(0.5, 10.0)
    rays_world = CAM.pixel_rays_world(q).reshape(-1, 3)[::97]
    rays_optical = CAM.pixel_rays_optical().reshape(-1, 3)[::97]
    np.testing.assert_allclose((c + s * rays_world) @ R.T + t, s * rays_optical, atol=1e-9)
    # the direct composition world → body → optical
    p = rng.normal(size=3) * 5
    body = quaternion_to_rotation(q / np.linalg.norm(q)).T @ (p - c)
    np.testing.assert_allclose(R @ p + t, R_BODY_OPTICAL.T @ body, atol=1e-9)


@FEW
@given(seed=SEEDS)
def test_optical_from_planning_composes_world(seed):
    rng = np.random.default_rng(seed)
    cap_p, cap_q = rng.normal(size=3) * 3, rng.normal(size=4)  # rolled and pitched in general
    o, yaw = rng.normal(size=3) * 3, rng.uniform(-4, 4)
    p_plan = rng.normal(size=(5, 3)) * 4
    R, t = optical_from_planning(cap_p, cap_q, o, yaw)
    Rw, tw = optical_from_world(cap_p, cap_q)
    np.testing.assert_allclose(p_plan @ R.T + t, planning_to_world(p_plan, o, yaw) @ Rw.T + tw, atol=1e-9)


def test_optical_from_planning_level_camera_at_the_frame():
    yaw = 0.7
    R, t = optical_from_planning(np.array([2.0, -1.0, 1.5]), yaw_quaternion(yaw), np.array([2.0, -1.0, 1.5]), yaw)
    np.testing.assert_allclose(R @ np.array([3.0, 1.0, 0.5]) + t, [-1.0, -0.5, 3.0], atol=1e-12)


def test_pose_input_is_refused_in_one_line():
    with pytest.raises(ValueError, match="quaternion"):
        optical_from_world(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match="frame_yaw"):
        optical_from_planning(np.zeros(3), yaw_quaternion(0.0), np.zeros(3), float("nan"))


# ------------------------------------------------------------------------- projection edge cases


@FEW
@given(seed=SEEDS)
def test_footprint_covers_the_spheres_image_tightly(seed):
    rng = np.random.default_rng(seed)
    z = rng.uniform(R0 + CAM.near, 12.0)
    p = np.array([rng.uniform(-1.2, 1.2) * z, rng.uniform(-0.8, 0.8) * z, z])
    lo, hi, ok = footprints(CAM, p, R0)
    assert ok
    d = rng.normal(size=(4000, 3))
    uv = CAM.project(p + R0 * d / np.linalg.norm(d, axis=1, keepdims=True))
    size = np.array([CAM.width, CAM.height])
    seen = np.clip(np.floor(uv), -1, size)  # the pixel each surface point falls in (clipped like lo, hi)
    assert np.all(seen >= lo) and np.all(seen <= hi)
    assert np.all(seen.min(axis=0) <= lo + 1) and np.all(seen.max(axis=0) >= hi - 1)  # no slack beyond a pixel


def test_sample_outside_behind_and_too_close_are_unknown():
    g = gate_with(flat(CAM.far))
    z = 4.0
    x_edge = (0.0 - CAM.cx) / CAM.fx * z  # the sphere centre on the left image border
    assert g.sample_status(np.array([x_edge + 0.1, 0.0, z])) == PARTIAL  # straddles u = 0, centre in view
    assert g.sample_status(np.array([x_edge - 0.1, 0.0, z])) == UNKNOWN  # straddles u = 0, centre out of view
    assert g.sample_status(np.array([x_edge + 0.4, 0.0, z])) == FREE  # fully inside (r/z·fx ≈ 5 px)
    y_edge = (CAM.height - CAM.cy) / CAM.fy * z
    assert g.sample_status(np.array([0.0, y_edge - 0.1, z])) == PARTIAL  # straddles the bottom row
    assert g.sample_status(np.array([0.0, y_edge + 0.1, z])) == UNKNOWN
    assert g.sample_status(np.array([0.0, 0.0, -1.0])) == UNKNOWN  # behind
    small = gate_with(flat(CAM.far), radius=0.05)  # small enough to fit the view at the near plane
    assert small.sample_status(np.array([0.0, 0.0, CAM.near + 0.05 - 1e-6])) == UNKNOWN  # z − r < near
    assert small.sample_status(np.array([0.0, 0.0, CAM.near + 0.05 + 1e-6])) == FREE


def test_wall_in_front_free_iff_the_sphere_is_in_front_of_it():
    d = 5.0
    g = gate_with(flat(d))
    assert g.sample_status(np.array([0.3, -0.2, d - R0])) == FREE  # touching: z + r = d
    assert g.sample_status(np.array([0.3, -0.2, d - R0 + 1e-6])) == BLOCKED
    assert g.sample_status(np.array([0.0, 0.0, d + 2.0])) == BLOCKED  # hidden behind the wall


@FEW
@given(x=st.floats(-0.6, 0.6), y=st.floats(-0.35, 0.35), z=st.floats(0.4, 9.0), d=st.floats(0.5, 19.0))
def test_wall_rule_for_any_sample_in_view(x, y, z, d):
    g = gate_with(flat(d))
    p = np.array([x * z, y * z, z])
    lo, hi, _ = footprints(CAM, p, R0)
    inside = np.all(lo >= 0) and np.all(hi < [CAM.width, CAM.height])
    behind = z + R0 > float(np.float32(d))
    if z - R0 < CAM.near:
        expected = UNKNOWN
    elif inside:
        expected = BLOCKED if behind else FREE
    else:  # partly out of view: blocked by the visible part, else partial (centre in view) or unknown
        uc, vc = CAM.fx * x + CAM.cx, CAM.fy * y + CAM.cy
        centre_in = 0 <= uc < CAM.width and 0 <= vc < CAM.height
        expected = BLOCKED if behind else (PARTIAL if centre_in else UNKNOWN)
    assert g.sample_status(p) == expected


def test_no_return_pixels_vouch_up_to_far_only():
    g = gate_with(flat(CAM.far))
    assert g.sample_status(np.array([0.0, 0.0, CAM.far - R0])) == FREE
    assert g.sample_status(np.array([0.0, 0.0, CAM.far - R0 + 1e-3])) == UNKNOWN  # beyond range, not blocked
    depth = flat(CAM.far)
    depth[:, : CAM.width // 2] = 10.0  # a return on the left half
    g.set_image(depth)
    assert g.sample_status(np.array([-3.0, 0.0, CAM.far - 0.1])) == BLOCKED  # behind a return
    assert g.sample_status(np.array([3.0, 0.0, CAM.far - 0.1])) == UNKNOWN


def test_unknown_near_is_unsafe_far_is_allowed_and_own_place_is_exempt():
    g = gate_with(flat(CAM.far), unknown_range=2.0, self_radius=0.3)
    cases = {(0.0, 0.0, -1.0): (False, False), (0.0, 0.0, -3.0): (True, True),
             (0.0, 0.0, 0.1): (True, False), (0.25, 0.0, -0.1): (True, False), (0.0, 0.0, -0.5): (False, False),
             (0.0, 0.0, 1.5): (True, False)}  # the last is free (in view)
    for p, (safe, unknown) in cases.items():
        r = check_optical(g, *hover(np.array(p)))
        assert (bool(r.safe[0]), bool(r.unknown[0])) == (safe, unknown), p
        assert r.safe_until[0] == (1.0 if safe else 0.0)


def test_partly_visible_blocked_sample_is_unsafe_even_far_away():
    depth = flat(CAM.far)
    depth[:, :4] = 3.0  # a post at the left border
    g = gate_with(depth, unknown_range=2.0)
    z = 5.0
    p = np.array([(0.0 - CAM.cx) / CAM.fx * z, 0.0, z])  # straddles u = 0, behind the post
    assert g.sample_status(p) == BLOCKED
    assert not check_optical(g, *hover(p)).safe[0]


def test_orientation_left_is_small_u_and_up_is_small_v():
    for p_body, axis in ((np.array([5.0, 2.0, 0.0]), "u"), (np.array([5.0, 0.0, 1.5]), "v")):
        depth, visible = render(CAM, Scene([(R_BODY_OPTICAL.T @ p_body, 0.5)], []))
        vs, us = np.nonzero(depth < CAM.far)
        assert visible[0] and len(us)
        assert (us.max() < CAM.cx) if axis == "u" else (vs.max() < CAM.cy)
        g = gate_with(depth, unknown_range=1e3, self_radius=0.0)
        R, t = R_BODY_OPTICAL.T, np.zeros(3)  # body frame → optical
        start = np.array([1.0, 0.0, 0.0])
        toward = line_coeffs(start, p_body, 2.0)
        mirror = line_coeffs(start, p_body * np.array([1, -1, -1]), 2.0)
        r = g.check(np.stack([toward[0], mirror[0]]), np.stack([toward[1], mirror[1]]), R, t)
        assert r.safe.tolist() == [False, True]


# ------------------------------------------------------------------------ fast path vs reference


@FEW
@given(seed=SEEDS, radius=st.floats(0.05, 1.5))
def test_fast_minimum_never_exceeds_the_exact_one(seed, radius):
    rng = np.random.default_rng(seed)
    g = gate_with(blocky_depth(rng), radius=radius)
    z = rng.uniform(0.0, 15.0, 400)
    p = np.stack([rng.uniform(-1.3, 1.3, 400) * z, rng.uniform(-0.9, 0.9, 400) * z, z], -1)
    lo, hi, _ = footprints(CAM, p, radius)
    fast, exact = g.footprint_min(lo, hi), footprint_min_reference(g.depth, lo, hi)
    assert np.all(fast <= exact)
    assert np.mean(fast == exact) > 0.9
    s_fast, s_exact = g.sample_status(p), g.sample_status(p, reference=True)
    assert not np.any((s_fast == FREE) & (s_exact != FREE))
    assert np.mean(s_fast == s_exact) > 0.95


def test_fast_minimum_is_exact_for_footprints_inside_the_image():
    rng = np.random.default_rng(3)
    g = gate_with(blocky_depth(rng))
    z = rng.uniform(0.4, 15.0, 3000)
    p = np.stack([rng.uniform(-0.9, 0.9, 3000) * z, rng.uniform(-0.5, 0.5, 3000) * z, z], -1)
    lo, hi, ok = footprints(CAM, p, R0)
    inside = ok & np.all(lo >= 0, -1) & np.all(hi < [CAM.width, CAM.height], -1)
    assert inside.mean() > 0.8
    np.testing.assert_array_equal(g.footprint_min(lo, hi)[inside], footprint_min_reference(g.depth, lo, hi)[inside])


# -------------------------------------------------------------------- trajectories against geometry


@settings(max_examples=15, deadline=None)
@given(seed=SEEDS)
def test_a_safe_trajectory_clears_what_the_camera_sees(seed):
    rng = np.random.default_rng(seed)
    scene = random_scene(rng)
    depth, visible = render(CAM, scene)
    g = gate_with(depth, unknown_range=1e3, self_radius=0.0)  # every sample must be FREE
    cloud = measured_points(CAM, depth)
    for coeffs, T in random_trajectories(rng, scene):
        r = check_optical(g, coeffs[None], T[None])
        times, _, _ = sample_times(T[None], 0.0, g.settings.dt, 0.0)
        p = poly.evaluate(coeffs, T, times[0])
        dist = distances(scene, p)  # (n_obstacles, S)
        inside = (dist < 0).any(axis=0)
        if inside.any():  # through an obstacle: verified only up to the sample before it
            first_in = int(np.argmax(inside))
            assert not r.safe[0]
            assert r.safe_until[0] <= (times[0, first_in - 1] if first_in else 0.0)
        if not r.safe[0]:
            continue
        near = np.linalg.norm(p[:, None, :] - cloud[None], axis=-1).min(axis=1)
        assert np.all(near >= R0 - 1e-9)  # exact: no measured point inside any sample
        tol = 2.0 * np.linalg.norm(p, axis=-1) / CAM.fx  # between pixel centres: about a pixel at range
        assert np.all(dist[visible] >= R0 - tol)


@pytest.mark.parametrize("seed", range(4))
def test_geometry_cases_are_not_vacuous(seed):
    rng = np.random.default_rng(100 + seed)
    scene = random_scene(rng)
    depth, _ = render(CAM, scene)
    g = gate_with(depth, unknown_range=1e3, self_radius=0.0)
    trajs = random_trajectories(rng, scene, n=30)
    safe = [bool(check_optical(g, c[None], T[None]).safe[0]) for c, T in trajs]
    assert 0 < sum(safe) < len(safe)


def test_the_end_point_is_checked():
    g = gate_with(flat(5.0), unknown_range=1e3, self_radius=0.0)
    # z(1.00) = 4.69 is free; only the end (1.03 s, off the 0.04 grid, z = 4.8) is behind the wall
    c, T = line_coeffs(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 4.8]), 1.03)
    r = check_optical(g, c[None], T[None])
    assert not r.safe[0] and r.safe_until[0] == pytest.approx(1.0)
    c, T = line_coeffs(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 4.7]), 1.03)
    r = check_optical(g, c[None], T[None])
    assert r.safe[0] and r.safe_until[0] == pytest.approx(1.03)


# ------------------------------------------------------------------------------------ safe_until


@FEW
@given(seed=SEEDS, t_from=st.floats(0.0, 4.0), horizon=st.sampled_from([0.0, 0.5, 1.3]))
def test_samples_are_the_grid_and_the_end_evaluated_per_candidate(seed, t_from, horizon):
    rng = np.random.default_rng(seed)
    k, N, dt = 5, 4, 0.04
    coeffs, T = rng.normal(size=(k, N, 6, 3)), rng.uniform(0.1, 1.0, (k, N))
    times, start, end = sample_times(T, t_from, dt, horizon)
    total = T.sum(1)
    np.testing.assert_allclose(start, np.minimum(t_from, total))
    np.testing.assert_allclose(end, total if horizon == 0 else np.minimum(total, start + horizon))
    for i in range(k):
        distinct = np.unique(times[i])
        np.testing.assert_allclose(distinct[:-1], start[i] + dt * np.arange(len(distinct) - 1), atol=1e-12)
        assert distinct[-1] == end[i] and end[i] - distinct[-2 if len(distinct) > 1 else -1] <= dt + 1e-12
    p = sample_positions(coeffs, T, times)
    for i in range(k):
        np.testing.assert_allclose(p[i], poly.evaluate(coeffs[i], T[i], times[i]), atol=1e-12)


@FEW
@given(seed=SEEDS)
def test_safe_until_batching_horizon_t_from_and_radius(seed):
    rng = np.random.default_rng(seed)
    scene = random_scene(rng)
    depth, _ = render(CAM, scene)
    trajs = [random_poly(rng, np.array([0.0, 0.0, rng.uniform(0.5, 2.0)]), pieces=3, scale=3.0) for _ in range(6)]
    coeffs, T = np.stack([c for c, _ in trajs]), np.stack([t for _, t in trajs])
    g = gate_with(depth, unknown_range=3.0, self_radius=0.3)
    full = check_optical(g, coeffs, T)
    for i in range(len(trajs)):  # batching = one at a time
        one = check_optical(g, coeffs[i:i + 1], T[i:i + 1])
        assert (one.safe[0], one.safe_until[0], one.unknown[0]) == (full.safe[i], full.safe_until[i], full.unknown[i])
    np.testing.assert_array_equal(full.safe_until[full.safe], T.sum(1)[full.safe])
    assert np.all(full.safe_until <= T.sum(1)) and np.all(full.safe_until >= 0)
    # a horizon on the grid: the same verdict up to it
    h = 0.04 * 20
    short = DepthGate(CAM, GateSettings(unknown_range=3.0, horizon=h))
    short.set_image(depth)
    rs = check_optical(short, coeffs, T)
    cut = ~full.safe & (full.safe_until < h - 1e-9)  # the first unsafe sample is within the horizon
    np.testing.assert_allclose(rs.safe_until[cut], full.safe_until[cut])
    assert np.all(rs.safe[~cut]) and np.allclose(rs.safe_until[~cut], np.minimum(h, T.sum(1)[~cut]))
    # from a later grid time before the first unsafe sample: the same safe_until
    later = check_optical(g, coeffs, T, t_from=0.2)
    ok = full.safe_until >= 0.2
    np.testing.assert_allclose(later.safe_until[ok], full.safe_until[ok])
    # a smaller radius never verifies less
    small = DepthGate(CAM, GateSettings(radius=0.1, unknown_range=3.0))
    small.set_image(depth)
    assert np.all(check_optical(small, coeffs, T).safe_until >= full.safe_until)


def test_first_checked_sample_unsafe_gives_t_from():
    g = gate_with(flat(2.0), unknown_range=1e3, self_radius=0.0)
    c, T = line_coeffs(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 3.0]), 2.0)
    r = check_optical(g, c[None], T[None])
    assert not r.safe[0] and r.safe_until[0] == pytest.approx(0.72)  # z = 1.72 + 0.25 ≤ 2 at t = 0.72; 0.76 is not
    assert check_optical(g, c[None], T[None], t_from=1.0).safe_until[0] == 1.0


# ----------------------------------------------------------------------------------------- memory


def test_memory_resolves_unknown_from_older_frames_only_to_free():
    camera_world = np.zeros(3)
    ahead, turned = optical_from_world(camera_world, yaw_quaternion(0.0)), optical_from_world(camera_world, yaw_quaternion(math.pi / 3))
    p_world = np.array([3.0, -1.5, 0.0])  # in view looking ahead, far right of the view turned 60° left
    c, T = hover(p_world)

    def verdict_after(memory, frames):
        g = DepthGate(CAM, GateSettings(unknown_range=5.0, memory=memory))
        for depth, pose in frames:
            g.push(depth, *pose)
        return bool(g.check(c, T, *frames[-1][1]).safe[0])  # trajectory in the world, the newest pose

    open_, wall = flat(CAM.far), flat(2.0)
    assert not verdict_after(1, [(open_, ahead), (open_, turned)])  # unknown in the newest, 3.4 m away
    assert verdict_after(2, [(open_, ahead), (open_, turned)])  # the older frame saw it free
    assert not verdict_after(2, [(wall, ahead), (open_, turned)])  # the older frame saw it blocked
    assert not verdict_after(2, [(open_, ahead), (wall, ahead), (open_, turned)])  # the free frame was dropped
    assert verdict_after(3, [(open_, ahead), (wall, ahead), (open_, turned)])
    assert verdict_after(1, [(open_, ahead)])
    assert not verdict_after(3, [(open_, ahead), (open_, turned), (wall, ahead)])  # the newest's BLOCKED stays
    g = DepthGate(CAM, GateSettings(unknown_range=5.0, memory=2))
    g.push(open_, *ahead)
    g.push(open_, *turned)
    g.set_image(open_)  # forgets the frames
    assert not g.check(c, T, *turned).safe[0]
    with pytest.raises(ValueError, match="push"):
        g.push(open_, np.eye(3), np.zeros(2))


# -------------------------------------------------------------------------------------- bad input


def test_bad_input_is_refused_in_one_line():
    with pytest.raises(ValueError, match="dt"):
        DepthGate(CAM, GateSettings(dt=0.0))
    with pytest.raises(ValueError, match="radius"):
        DepthGate(CAM, GateSettings(radius=-1.0))
    with pytest.raises(ValueError, match="memory"):
        DepthGate(CAM, GateSettings(memory=0))
    g = DepthGate(CAM, GateSettings())
    c, T = hover(np.array([0.0, 0.0, 2.0]))
    with pytest.raises(ValueError, match="set_image"):
        check_optical(g, c, T)
    with pytest.raises(ValueError, match="96, 160"):
        g.set_image(np.ones((10, 10), np.float32))
    g.set_image(flat(5.0))
    with pytest.raises(ValueError, match="coeffs"):
        check_optical(g, c[0], T[0])
    with pytest.raises(ValueError, match="finite"):
        check_optical(g, c * np.nan, T)
    with pytest.raises(ValueError, match="durations"):
        check_optical(g, c, -T)
    with pytest.raises(ValueError, match="pose"):
        g.check(c, T, np.eye(2), np.zeros(3))
    with pytest.raises(ValueError, match="samples"):
        check_optical(gate_with(flat(5.0), dt=1e-9), c, T)
    depth = flat(5.0)
    depth[0, 0] = np.nan  # no return, never NaN out
    g.set_image(depth)
    assert check_optical(g, c, T).safe[0]


def test_partial_samples_pass_near_the_vehicle_only_with_partial_view():
    """A sphere 0.8 m ahead, slightly above the axis, cannot fit the 62° vertical view whole: with
    partial_view (default) its free visible part verifies it; without, it is unknown near → unsafe."""
    p = np.array([0.0, -0.3, 0.8])  # optical: y up is negative
    for partial_view, safe in ((True, True), (False, False)):
        g = gate_with(flat(CAM.far), partial_view=partial_view)
        assert g.sample_status(p) == PARTIAL
        from e2eplan.model.gate import verdict

        res = verdict(np.array([[PARTIAL]], np.int8), np.array([[np.linalg.norm(p)]]), np.zeros((1, 1)), np.zeros(1), np.ones(1), g.settings)
        assert bool(res.safe[0]) is safe and bool(res.unknown[0]) is safe
    depth = flat(CAM.far)
    depth[: CAM.height // 2] = 0.9  # a return in the visible upper part, just behind the sphere's front
    g = gate_with(depth)
    assert g.sample_status(p) == BLOCKED
