"""Frames and selections of the train data: planning yaw, local obstacles, seen primitives."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from e2eplan.frames import flatness_quaternion, planning_to_world
from e2eplan.geometry import World
from e2eplan.geometry.sdf import signed_distance_reference
from e2eplan.render.camera import Camera
from e2eplan.train.data import local_obstacles, planning_yaw, region_radius, seen_primitives


@settings(max_examples=50, deadline=None)
@given(st.floats(-np.pi + 1e-6, np.pi - 1e-6), st.lists(st.floats(-8, 8), min_size=3, max_size=3))
def test_planning_yaw_inverts_the_flatness_attitude(yaw, acc):
    q = flatness_quaternion(np.array(acc), yaw)
    assert abs(np.angle(np.exp(1j * (planning_yaw(q[None])[0] - yaw)))) < 1e-9


def test_local_obstacles_keep_every_signed_distance():
    rng = np.random.default_rng(0)
    cols = np.column_stack([rng.uniform(0, 40, 30), rng.uniform(0, 40, 30), rng.uniform(0.2, 1, 30), rng.uniform(1, 6, 30)])
    rings = np.column_stack([rng.uniform(0, 40, 8), rng.uniform(0, 40, 8), rng.uniform(1.5, 4, 8), rng.uniform(-3, 3, 8),
                             rng.uniform(0.8, 1.5, 8), rng.uniform(0.05, 0.2, 8)])
    world = World(columns=cols, rings=rings, size=np.array([40.0, 40.0, 6.0]))
    pos, yaw = np.array([20.0, 18.0, 2.0]), 0.7
    local = local_obstacles(world, pos, yaw, radius=8.0)
    assert 0 < local.n_obstacles < world.n_obstacles  # far obstacles were dropped
    p_plan = rng.uniform([-4, -4, -1.5], [4, 4, 3.5], (500, 3))
    p_world = planning_to_world(p_plan, pos, yaw)
    p_local = p_plan + np.array([0.0, 0.0, pos[2]])
    d_world = signed_distance_reference(world, p_world)
    d_local = signed_distance_reference(local, p_local)
    near = d_world < 8.0 - 4 * np.sqrt(3)  # within the radius every obstacle that matters was kept
    np.testing.assert_allclose(d_local[near], d_world[near], atol=1e-9)


def test_seen_primitives_follow_the_field_of_view():
    ends = np.array([[8, 0, 0], [5, 5.2, 0], [5, -4.9, 1], [-1, 0.5, 0], [0.1, 8, 0]], dtype=float)
    prims = np.repeat(ends[:, None], 20, 1) * np.linspace(0.05, 1, 20)[None, :, None]
    cam = Camera()
    assert seen_primitives(prims, cam).tolist() == [True, False, True, False, False]
    assert seen_primitives(prims, cam, margin_deg=2.0).tolist() == [True, True, True, False, False]


def test_region_radius_covers_every_reachable_cube():
    prims = np.zeros((2, 20, 3))
    prims[1, -1] = [8.0, 0.0, 0.0]
    r = region_radius(prims, max_offset=1.0, h_max=2.0, drone_radius=0.25)
    assert r >= 8.0 + np.sqrt(3) * 3.0 + 0.25
