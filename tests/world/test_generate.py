"""gen-worlds: schema, determinism across worker counts, obstacles inside the area with gaps."""

import hashlib

import numpy as np
import pytest

from e2eplan.config import load_params
from e2eplan.world import stage
from e2eplan.world.config import GenWorldsConfig
from e2eplan.world.generate import _segment_distance, assign_splits, generate_world
from e2eplan.world.io import read_worlds


def _params(tmp_path, *extra):
    return load_params(preset="tiny", overrides=list(extra), cwd=tmp_path)


def test_worker_count_does_not_change_bytes(tmp_path):
    p = _params(tmp_path, "gen_worlds.count=5")
    a = stage.main(p, tmp_path / "a.h5", workers=1, quiet=True)
    b = stage.main(p, tmp_path / "b.h5", workers=2, quiet=True)
    assert hashlib.sha256(a.read_bytes()).digest() == hashlib.sha256(b.read_bytes()).digest()


def test_seed_changes_worlds(tmp_path):
    a = read_worlds(stage.main(_params(tmp_path), tmp_path / "a.h5", quiet=True))
    b = read_worlds(stage.main(_params(tmp_path, "gen_worlds.seed=1"), tmp_path / "b.h5", quiet=True))
    assert not np.array_equal(a[0].world.columns, b[0].world.columns)


def test_schema_and_splits(tmp_path):
    recs = read_worlds(stage.main(_params(tmp_path, "gen_worlds.count=10"), tmp_path / "w.h5", quiet=True))
    assert [r.name for r in recs] == sorted(r.name for r in recs)
    splits = [r.split for r in recs]
    assert splits.count("test") >= 1 and splits.count("val") >= 1 and splits.count("train") >= 6
    for r in recs:
        assert r.world.columns.shape[1] == 4 and r.world.rings.shape[1] == 6
        np.testing.assert_allclose(r.world.size, [30.0, 30.0, 6.0])


@pytest.mark.parametrize("index", range(4))
def test_obstacles_respect_band_ceiling_and_gaps(index):
    cfg = GenWorldsConfig(column_density=0.05, ring_density=0.02, min_gap=1.0)
    w = generate_world(cfg, index)
    W, L, H = w.size
    band = cfg.edge_band
    x, y, r, h = w.columns.T
    assert np.all(x - r >= band - 1e-9) and np.all(x + r <= W - band + 1e-9)
    assert np.all(y - r >= band - 1e-9) and np.all(y + r <= L - band + 1e-9)
    assert np.all(h <= H)
    rx, ry, rz, yaw, R, rt = w.rings.T
    reach = R + rt
    assert np.all(rz - reach >= cfg.ring_clearance - 1e-9) and np.all(rz + reach <= H - cfg.ring_clearance + 1e-9)
    # pairwise footprint gaps: columns against columns
    if len(x) > 1:
        d = np.hypot(x[:, None] - x[None], y[:, None] - y[None]) - r[:, None] - r[None]
        np.fill_diagonal(d, np.inf)
        assert d.min() >= cfg.min_gap - 1e-9
    # rings against columns (footprint segment vs disc)
    for i in range(len(rx)):
        e1 = np.array([-np.sin(yaw[i]), np.cos(yaw[i])]) * reach[i]
        c = np.array([rx[i], ry[i]])
        pts = np.stack([x, y], -1)
        if len(pts):
            gap = _segment_distance(c - e1, c + e1, pts, pts) - rt[i] - r
            assert gap.min() >= cfg.min_gap - 1e-9
    assert len(x) > 10  # the density produced a real world


def test_segment_distance_cases():
    a0, a1 = np.array([0.0, 0.0]), np.array([2.0, 0.0])
    b0 = np.array([[1.0, 1.0], [1.0, -1.0], [3.0, 0.0], [4.0, 4.0]])
    b1 = np.array([[1.0, 3.0], [1.0, 1.0], [5.0, 0.0], [4.0, 4.0]])
    np.testing.assert_allclose(_segment_distance(a0, a1, b0, b1), [1.0, 0.0, 1.0, np.hypot(2, 4)])


def test_split_fractions_are_deterministic():
    a = assign_splits(20, 0.15, 0.15, seed=3)
    assert a == assign_splits(20, 0.15, 0.15, seed=3)
    assert a.count("test") == 3 and a.count("val") == 3
    assert assign_splits(20, 0.15, 0.15, seed=4) != a


def test_reader_refuses_non_finite_obstacles(tmp_path):
    import h5py

    from e2eplan.errors import ArtifactError

    path = stage.main(_params(tmp_path), tmp_path / "w.h5", quiet=True)
    with h5py.File(path, "r+") as f:
        name = sorted(f["worlds"])[0]
        f["worlds"][name]["columns"][0, 0] = np.nan
    with pytest.raises(ArtifactError, match="non-finite"):
        read_worlds(path)
