"""Occupancy grid, corridors (free against the exact geometry, connected) and point assignment."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from e2eplan.expert.corridor import assign_points, boxes_overlap, box_margin, path_points
from e2eplan.expert.grid import build_grid, nearest_free
from e2eplan.expert.planner import CorridorProblem, corridor_problem
from e2eplan.expert.stage import settings_of
from e2eplan.geometry import World, boxes_intersect, signed_distance
from e2eplan.world.io import read_worlds


@pytest.fixture(scope="module")
def world_and_grid(worlds_file, fast_params):
    world = read_worlds(worlds_file)[0].world
    cfg = fast_params.record_experts
    return world, build_grid(world, cfg.resolution, fast_params.common.drone_radius, cfg.grid_margin)


def test_grid_free_cells_are_conservative(world_and_grid, fast_params):
    world, grid = world_and_grid
    rng = np.random.default_rng(0)
    free = np.argwhere(~grid.occ)
    cells = free[rng.integers(len(free), size=5000)]
    p = grid.origin + (cells + rng.uniform(0, 1, cells.shape)) * grid.resolution
    clearance = signed_distance(world, p, bounds=True)
    assert clearance.min() > fast_params.common.drone_radius + fast_params.record_experts.grid_margin
    occupied = np.argwhere(grid.occ)
    occupied = occupied[rng.integers(len(occupied), size=5000)]
    centre = grid.center_of(occupied)
    beyond = np.any(centre[:, :2] + 0.5 * grid.resolution > world.size[:2], axis=1)
    assert np.all((signed_distance(world, centre) < grid.threshold + 1e-9) | beyond)


def test_nearest_free_prefers_the_closest_cell(world_and_grid):
    world, grid = world_and_grid
    col = world.columns[0]
    p = np.array([col[0], col[1], 1.5])  # inside a column
    cell = nearest_free(grid, p, 3.0)
    assert cell is not None and grid.is_free(cell)
    d = np.linalg.norm(grid.center_of(cell) - p)
    free = np.argwhere(~grid.occ)
    assert d <= np.linalg.norm(grid.center_of(free) - p, axis=1).min() + 1e-12
    assert nearest_free(grid, p, 0.1) is None


def _random_problems(world, grid, params, n, seed):
    cfg, st_ = params.record_experts, settings_of(params)
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        a = rng.uniform([1, 1, 1], [world.size[0] - 1, world.size[1] - 1, 3])
        b = a + rng.normal(size=3) * [4, 4, 0.5]
        b = np.clip(b, [1, 1, 1], [world.size[0] - 1, world.size[1] - 1, 3])
        if not grid.is_free(grid.cell_of(a)):
            continue
        pr = corridor_problem(world, grid, cfg, st_, a, b)
        if isinstance(pr, CorridorProblem):
            out.append((a, pr))
    return out


def test_corridors_are_free_and_connected(world_and_grid, fast_params):
    world, grid = world_and_grid
    r = fast_params.common.drone_radius
    for start, pr in _random_problems(world, grid, fast_params, 25, 1):
        cor = pr.corridor
        assert not np.any(boxes_intersect(world, cor.center, cor.half, inflate=r, bounds=True))
        if len(cor) > 1:
            assert np.all(boxes_overlap(cor.center[:-1], cor.half[:-1], cor.center[1:], cor.half[1:]) > 0)
        # start in the first box, goal in the last, the box sequence of the points well formed
        assert np.all(np.abs(start - cor.center[0]) <= cor.half[0] + 1e-9)
        assert np.all(np.abs(pr.goal - cor.center[-1]) <= cor.half[-1] + 1e-9)
        b = pr.box_index
        assert b[0] in (0, 1) and b[-1] == len(cor) - 1 and set(np.diff(b)) <= {0, 1}
        assert np.all(cor.half <= fast_params.record_experts.box_max_half + 1e-9)


def test_corridor_boxes_hold_the_path(world_and_grid, fast_params):
    world, grid = world_and_grid
    for _, pr in _random_problems(world, grid, fast_params, 10, 2):
        # every vertex of the shortened path lies in some box, and box b holds its chain run
        v = grid.center_of(pr.vertices)
        inside_v = np.all(np.abs(v[:, None] - pr.corridor.center[None]) <= pr.corridor.half[None] + 1e-9, axis=-1)
        assert inside_v.any(axis=1).all()
        cor = pr.corridor
        assert cor.first[0] == 0 and np.array_equal(cor.first[1:], cor.last[:-1])
        assert np.all(cor.last > cor.first) or len(cor) == 1


@settings(max_examples=50, deadline=None)
@given(P=st.integers(1, 24), B=st.integers(1, 25), seed=st.integers(0, 10**6))
def test_assign_points_is_monotone_without_skips(P, B, seed):
    if B > P + 1:
        with pytest.raises(ValueError):
            assign_points(np.zeros((P, B)))
        return
    margin = np.random.default_rng(seed).normal(size=(P, B))
    b = assign_points(margin)
    assert b.shape == (P,) and b[0] in (0, 1) and b[-1] == B - 1
    assert set(np.diff(b).tolist()) <= {0, 1}


def test_assign_points_follows_the_path():
    # three boxes along x; points at uniform arc length go to the boxes that hold them deepest
    center = np.array([[1.0, 0, 0], [3.5, 0, 0], [5.5, 0, 0]])
    half = np.array([[1.5, 1, 1], [1.1, 1, 1], [1.0, 1, 1]])
    pts = path_points(np.array([[0.0, 0, 0], [6.0, 0, 0]]), 6)
    assert np.allclose(pts[:, 0], [1, 2, 3, 4, 5, 6])
    b = assign_points(box_margin(pts, center, half))
    assert b.tolist() == [0, 0, 1, 1, 2, 2]
