"""opt.rows: row ranges and batches over threads (the result does not depend on the thread count)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from e2eplan.opt import plan_in_cubes_batch, rows
from e2eplan.opt.planner import polish_batch
from tests.opt.corridors import feasible_corridor


@given(st.integers(0, 200), st.integers(1, 16))
def test_row_ranges_cover_the_rows_in_order_in_near_equal_parts(n, parts):
    r = rows.row_ranges(n, parts)
    assert [i for lo, hi in r for i in range(lo, hi)] == list(range(n))
    assert all(hi > lo for lo, hi in r) and len(r) == min(parts, n)
    sizes = [hi - lo for lo, hi in r]
    assert not sizes or max(sizes) - min(sizes) <= 1


def _batch(n):
    probs = [feasible_corridor(s) for s in range(n)]
    return [np.stack(a) for a in zip(*[p[:4] for p in probs])]


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_the_thread_count_does_not_change_a_plan_or_a_polish(monkeypatch, threads):
    head, tail, centers, half = _batch(rows.SERIAL_BATCH_MAX + 5)
    monkeypatch.setattr(rows, "thread_count", lambda: 1)
    ref = plan_in_cubes_batch(head, tail, centers, half)
    ref_polish = polish_batch(np.hstack([ref.q.reshape(len(head), -1), np.zeros((len(head), 4))]),
                              head, tail, centers, half)
    monkeypatch.setattr(rows, "thread_count", lambda: threads)
    got = plan_in_cubes_batch(head, tail, centers, half)
    got_polish = polish_batch(np.hstack([got.q.reshape(len(head), -1), np.zeros((len(head), 4))]),
                              head, tail, centers, half)
    for a, b in zip((ref.coeffs, ref.T, ref.cost, ref.iterations, ref.status),
                    (got.coeffs, got.T, got.cost, got.iterations, got.status)):
        assert np.array_equal(a, b)
    for a, b in zip(ref_polish, got_polish):
        assert np.array_equal(a, b)


def test_an_error_in_one_range_is_raised_after_all_ranges_ran(monkeypatch):
    monkeypatch.setattr(rows, "thread_count", lambda: 3)
    done = []

    def kernel(lo, hi, out):
        if lo == 4:
            raise ValueError("range 4")
        out[lo:hi] = 1
        done.append(lo)

    out = np.zeros(12)
    with pytest.raises(ValueError, match="range 4"):
        rows.run_rows(kernel, 12, out)
    assert sorted(done) == [0, 8] and out[:4].all() and out[8:].all() and not out[4:8].any()


def test_the_thread_count_is_numbas_runtime_setting():
    import numba

    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        assert rows.thread_count() == 1
    finally:
        numba.set_num_threads(before)
    assert rows.thread_count() == before >= 1


def test_reading_the_thread_count_after_open3d_prints_nothing():
    """open3d loads an older libtbb; numba's threading layer, started by the thread count, would
    warn about it on stderr in every stage process (rows.thread_count puts OpenMP first)."""
    import subprocess
    import sys

    code = "import open3d\nfrom e2eplan.opt import rows\nassert rows.thread_count() >= 1\n"
    proc = subprocess.run([sys.executable, "-W", "error::numba.core.errors.NumbaWarning", "-c", code],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "TBB" not in proc.stderr, proc.stderr
