"""The fast path's pieces against their references: the sparse LU of A(T) gives the very
numbers of the banded one, the compiled warm start equals :func:`planner.warm_start`, and a
small (serial) batch equals a large (parallel) one."""

import numpy as np
import pytest

from e2eplan.opt import Limits, SolverOptions, kernels, plan_in_cubes_batch, planner, rows
from e2eplan.traj import banded, minco
from tests.opt.corridors import feasible_corridor


@pytest.mark.parametrize("n_pieces", [1, 2, 4, 7])
def test_sparse_lu_equals_banded_exactly(n_pieces):
    rng = np.random.default_rng(n_pieces)
    T = rng.uniform(0.05, 4.0, n_pieces)
    ab = np.empty((6 * n_pieces, 2 * minco.BAND + 1))
    minco.fill_system(T, ab)
    ref = ab.copy()
    banded.factor(ref, minco.BAND, minco.BAND)
    count, index = minco.lu_pattern(n_pieces)
    minco.factor_sparse(ab, count, index)
    assert np.array_equal(ab, ref)
    rhs = rng.normal(size=(6 * n_pieces, 3))
    for fast, slow in ((minco.solve_sparse, banded.solve),
                       (minco.solve_transposed_sparse, banded.solve_transposed)):
        a, b = rhs.copy(), rhs.copy()
        fast(ab, count, index, a)
        slow(ref, minco.BAND, minco.BAND, b)
        assert np.array_equal(a, b)


@pytest.mark.parametrize("seed", range(4))
def test_compiled_warm_start_equals_numpy(seed):
    head, tail, centers, half, _, _ = feasible_corridor(seed, boxes=seed % 2 == 1)
    options = SolverOptions()
    hb, tb, cb, _, lam = planner.prepare_batch(head[None], tail[None], centers[None],
                                               half[None], 4)
    x_ref = planner.pack_x(*planner.warm_start(hb, tb, cb, 4, options), options)[0]
    x = np.empty(13)
    kernels.warm_start_x(4, hb[0], tb[0], cb[0], planner.pack_params(Limits(), options, 10.0,
                                                                     lam),
                         options.init_speed, options.init_duration_min, x)
    assert np.allclose(x, x_ref, rtol=1e-13, atol=1e-13)


def test_serial_small_batch_equals_parallel_batch():
    n = rows.SERIAL_BATCH_MAX + 1
    probs = [feasible_corridor(s) for s in range(n)]
    head, tail, centers, half = (np.stack(a) for a in zip(*[p[:4] for p in probs]))
    big = plan_in_cubes_batch(head, tail, centers, half)
    small = plan_in_cubes_batch(head[:3], tail[:3], centers[:3], half[:3])
    assert np.array_equal(small.cost, big.cost[:3])
    assert np.array_equal(small.coeffs, big.coeffs[:3])
    assert np.array_equal(small.iterations, big.iterations[:3])
