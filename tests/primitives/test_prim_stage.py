"""The build-primitives stage: artifact, labels, determinism, bad input, only-train library, picture."""

from __future__ import annotations

import dataclasses
import logging

import h5py
import numpy as np
import pytest

from e2eplan.artifacts import describe_file
from e2eplan.config import Params, build
from e2eplan.errors import ArtifactError, ConfigError
from e2eplan.expert.io import read_experts
from e2eplan.primitives import stage
from e2eplan.primitives.config import BuildPrimitivesConfig
from e2eplan.primitives.io import read_primitives
from e2eplan.primitives.plot import save_library_png
from tests.primitives.prim_synthetic import make_table, save_table
from tests.support.pictures import colour, ink, read_png


def params(k: int = 8, **kw) -> Params:
    return Params(build_primitives=BuildPrimitivesConfig(k=k, n_init=4, **kw))


@pytest.fixture(scope="module")
def built(experts_path, tmp_path_factory):
    out = tmp_path_factory.mktemp("prims") / "primitives.h5"
    stage.main(params(), experts_path, out, quiet=True)
    return out


def test_artifact_matches_schema_and_summary(built):
    info = describe_file(built)
    assert info["valid"], info["problems"]
    s = info["summary"]
    assert s["k"] == 8 and s["n_points"] == 20 and s["trajectories"] == 400
    assert s["smallest_cluster"] >= 1 and s["largest_cluster"] >= s["smallest_cluster"]
    assert 0 < s["mean_rms_distance_m"] < 2.0 and s["inertia"] > 0
    assert "experts" in info["inputs"] and info["inputs"]["experts"]["content_sha256"]
    with h5py.File(built) as f:
        assert f.attrs["normalisation"] == "end_distance" and int(f.attrs["pieces"]) * int(f.attrs["lam"]) == 20
        assert f["primitives"].shape == (8, 20, 3)


def test_labels_are_the_nearest_primitive_of_every_row(built, experts_path):
    lib = read_primitives(built)
    table, _ = read_experts(experts_path)
    feats = lib.features(table.points, table.start_state[:, 0], table.start_yaw)
    d2 = ((feats[:, None] - lib.primitives[None]) ** 2).sum(axis=(2, 3))
    np.testing.assert_array_equal(lib.assignment, d2.argmin(1))
    np.testing.assert_allclose(lib.distance, np.sqrt(d2.min(1) / 20), rtol=1e-12)
    train = table.split == 0
    np.testing.assert_array_equal(lib.counts, np.bincount(lib.assignment[train], minlength=8))
    assert np.all(np.diff(lib.counts) <= 0)
    assert abs(lib.inertia - d2.min(1)[train].sum()) < 1e-9 * lib.inertia
    assert set(np.unique(table.split[~train])) == {1, 2}  # val and test rows are labelled too
    # the primitives themselves end near the horizon (means of chains ending at exactly D)
    ends = np.linalg.norm(lib.primitives[:, -1], axis=-1)
    assert np.all(ends <= 8.0 + 1e-9) and np.all(ends > 6.0)


def test_same_bytes_on_rerun(built, experts_path, tmp_path):
    again = tmp_path / "again.h5"
    stage.main(params(), experts_path, again, quiet=True)
    assert again.read_bytes() == built.read_bytes()


def test_another_seed_or_k_changes_the_library(built, experts_path, tmp_path):
    other = tmp_path / "k5.h5"
    stage.main(params(k=5), experts_path, other, quiet=True)
    assert read_primitives(other).primitives.shape == (5, 20, 3)
    assert other.read_bytes() != built.read_bytes()


def test_only_train_rows_build_the_library(built, tmp_path):
    table = make_table(0, 400)
    held_out = table.split != 0
    other = make_table(99, 400)
    for name in ("points", "start_state", "start_yaw"):
        getattr(table, name)[held_out] = getattr(other, name)[held_out]
    changed = save_table(tmp_path / "changed.h5", table)
    out = tmp_path / "p.h5"
    stage.main(params(), changed, out, quiet=True)
    a, b = read_primitives(built), read_primitives(out)
    np.testing.assert_array_equal(a.primitives, b.primitives)
    np.testing.assert_array_equal(a.counts, b.counts)
    np.testing.assert_array_equal(a.assignment[~held_out], b.assignment[~held_out])
    assert a.inertia == b.inertia
    assert not np.array_equal(a.distance[held_out], b.distance[held_out])  # the held-out rows did change


def test_k_larger_than_the_train_rows_is_refused(tmp_path):
    path = save_table(tmp_path / "few.h5", make_table(1, 30, split_p=(0.5, 0.25, 0.25)))
    n_train = int(np.sum(read_experts(path)[0].split == 0))
    with pytest.raises(ConfigError) as err:
        stage.main(params(k=n_train + 1), path, tmp_path / "p.h5", quiet=True)
    msg = str(err.value)
    assert "build_primitives.k" in msg and f"{n_train} train-split" in msg and "\n" not in msg
    assert not (tmp_path / "p.h5").exists()


def test_duplicate_trajectories_do_not_count_as_distinct(tmp_path):
    table = make_table(2, 40, split_p=(1.0, 0.0, 0.0))
    table = table.take(np.repeat(np.arange(3), 14)[:40])
    path = save_table(tmp_path / "dups.h5", table)
    with pytest.raises(ConfigError, match=r"build_primitives.k = 4 exceeds the 3 distinct"):
        stage.main(params(k=4), path, tmp_path / "p.h5", quiet=True)


def test_small_dataset_warns_once(tmp_path, caplog):
    path = save_table(tmp_path / "small.h5", make_table(3, 60, split_p=(1.0, 0.0, 0.0)))
    with caplog.at_level(logging.WARNING, logger="e2eplan.primitives"):
        stage.main(params(k=8), path, tmp_path / "p.h5", quiet=True)
    warnings = [r.getMessage() for r in caplog.records if "fewer than 10 per primitive" in r.getMessage()]
    assert len(warnings) == 1 and "60 train trajectories" in warnings[0] and "\n" not in warnings[0]
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="e2eplan.primitives"):
        stage.main(params(k=8, warn_per_primitive=5), path, tmp_path / "q.h5", quiet=True)
    assert not [r for r in caplog.records if "fewer than" in r.getMessage()]


def test_mismatched_n_lambda_is_refused_by_name(tmp_path):
    path = save_table(tmp_path / "experts.h5", make_table(4, 50, pieces=3, lam=4), pieces=3, lam=4)
    with pytest.raises(ArtifactError) as err:
        stage.main(params(), path, tmp_path / "p.h5", quiet=True)
    assert str(err.value) == f"{path}: incompatible Nλ (pieces*lam): expected 20, found 12"


def test_same_n_lambda_but_other_pieces_or_horizon_is_refused(tmp_path):
    path = save_table(tmp_path / "e.h5", make_table(4, 50, pieces=5, lam=4), pieces=5, lam=4)
    with pytest.raises(ArtifactError, match=r"incompatible pieces: expected 4, found 5"):
        stage.main(params(), path, tmp_path / "p.h5", quiet=True)
    path = save_table(tmp_path / "h.h5", make_table(4, 50, horizon=6.0), horizon=6.0)
    with pytest.raises(ArtifactError, match=r"incompatible horizon: expected 8.0, found 6.0"):
        stage.main(params(), path, tmp_path / "p.h5", quiet=True)


def test_library_compatibility_check_and_wrong_schema(built, experts_path):
    lib = read_primitives(built)
    lib.require_compatible(pieces=4, lam=5, horizon=8.0)
    with pytest.raises(ArtifactError, match=r"incompatible Nλ \(pieces\*lam\): expected 12, found 20"):
        lib.require_compatible(pieces=3, lam=4)
    with pytest.raises(ArtifactError, match=r"wrong schema: expected e2eplan/primitives, found e2eplan/experts"):
        read_primitives(experts_path)


def test_config_ranges_are_checked():
    with pytest.raises(ConfigError, match=r"build_primitives.k: must be >= 1"):
        build(Params, {"build_primitives": {"k": 0}})
    with pytest.raises(ConfigError, match=r"build_primitives.n_init: must be >= 1"):
        build(Params, {"build_primitives": {"n_init": 0}})
    assert build(Params, {"build_primitives": {"k": 12}}).build_primitives.k == 12
    assert dataclasses.asdict(BuildPrimitivesConfig())["k"] == 100


def test_library_png(built, tmp_path):
    png = tmp_path / "library.png"
    save_library_png(built, png)
    img = read_png(png)
    assert img.shape[:2] == (550, 1210)  # 11 x 5 in at 110 dpi: the view from above and from the side
    for view in ((0.13, 0.40, 0.13, 0.90), (0.46, 0.74, 0.13, 0.90)):
        assert colour(img, view) > 0.002  # the primitives' curves, coloured by their train counts
    assert colour(img, (0.785, 0.80, 0.25, 0.78)) > 0.5  # the colour bar
    assert ink(img, (0.0, 0.08, 0.9, 1.0)) == 0.0  # a white margin
