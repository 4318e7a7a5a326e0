import numpy as np
import pytest

from e2eplan.geometry import GeometryError, World, occupancy_grid, signed_distance_reference
from e2eplan.geometry.occupancy import cell_centres
from e2eplan.geometry.testing import random_world


def _centres(origin, res, shape):
    xs, ys, zs = cell_centres(origin, res, shape)
    return np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), axis=-1)


@pytest.mark.parametrize("inflate, conservative, bounds",
                         [(0.0, False, True), (0.25, False, True), (0.25, True, False)])
def test_matches_signed_distance_at_centres(small_world, inflate, conservative, bounds):
    res = 0.2
    occ, origin = occupancy_grid(small_world, res, inflate, conservative=conservative,
                                 bounds=bounds)
    assert occ.shape == (50, 50, 20) and np.allclose(origin, 0.0)
    thr = inflate + (np.sqrt(3) / 2 * res if conservative else 0.0)
    sd = signed_distance_reference(small_world, _centres(origin, res, occ.shape), bounds=bounds)
    clear = np.abs(sd - thr) > 1e-9
    np.testing.assert_array_equal(occ[clear], (sd < thr)[clear])
    assert 0.02 < occ.mean() < 0.9


def test_conservative_free_cells_are_free_everywhere(small_world):
    res, inflate = 0.25, 0.25
    occ, origin = occupancy_grid(small_world, res, inflate, conservative=True)
    free = np.argwhere(~occ)
    rng = np.random.default_rng(0)
    pick = free[rng.choice(len(free), 4000)]
    p = origin + (pick + rng.uniform(0, 1, (4000, 3))) * res
    assert np.all(signed_distance_reference(small_world, p) >= inflate - 1e-12)


def test_z_range_and_rounding():
    w = World(np.array([[2.0, 2.0, 0.5, 3.0]]), np.zeros((0, 6)), [5.0, 4.1, 6.0])
    occ, origin = occupancy_grid(w, 0.5, 0.0, z_range=(1.0, 4.0), bounds=False)
    assert occ.shape == (10, 9, 6)  # 4.1 m rounds up to 9 cells
    np.testing.assert_allclose(origin, [0.0, 0.0, 1.0])
    # column top at z = 3: centres at z = 1.25 .. 2.75 occupied, 3.25 and above free
    assert occ[4, 4, :4].all() and not occ[4, 4, 4:].any()
    assert occ.sum() == 4 * 4  # the 2 x 2 centres inside the radius, 4 layers


def test_bounds_fill_floor_and_ceiling():
    w = World(np.zeros((0, 4)), np.zeros((0, 6)), [2.0, 2.0, 2.0])
    occ, _ = occupancy_grid(w, 0.5, 0.3)
    np.testing.assert_array_equal(occ.any(axis=(0, 1)), [True, False, False, True])
    assert not occupancy_grid(w, 0.5, 0.3, bounds=False)[0].any()


@pytest.mark.parametrize("kw", [dict(resolution=0.0, inflate=0.1),
                                dict(resolution=0.2, inflate=-0.1),
                                dict(resolution=0.2, inflate=0.1, z_range=(3.0, 1.0))])
def test_bad_parameters_raise(kw):
    with pytest.raises(GeometryError):
        occupancy_grid(random_world(0, 2, 2, size=(5.0, 5.0, 3.0)), **kw)
