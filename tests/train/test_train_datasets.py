"""Several datasets trained on together (``train --dataset A --dataset B``): concatenated in
order, refused by name when their camera, library or worlds differ, and splits stay by world."""

import numpy as np
import pytest

from e2eplan.errors import ArtifactError
from e2eplan.expert.io import read_experts
from e2eplan.primitives.io import read_primitives
from e2eplan.render.dataset_io import NO_EXPERT_ROW, read_dataset
from e2eplan.render.stage import sample_labels, write_samples
from e2eplan.train import data as tdata
from tests.support.render_synthetic import train_params


def _extra(tiny_data, out, *, splits=None, overrides=()):
    """A second dataset as aggregate writes one: the experts' train rows, expert = -1 (or the
    rows of ``splits``' worlds with split forced to train)."""
    table, _ = read_experts(tiny_data["experts"])
    lib = read_primitives(tiny_data["primitives"])
    rows = np.flatnonzero(np.isin(table.split, splits if splits is not None else [0]))
    t = table.take(rows)
    data = sample_labels(t, lib.assignment[rows])
    data["expert"] = np.full(len(t), NO_EXPERT_ROW, np.int64)
    data["split"] = np.zeros(len(t), np.int8)
    p = train_params("build_primitives.k=3", *overrides)
    return write_samples(p, out, data, tiny_data["worlds"], k=lib.k, config={"test": 1},
                         inputs={"worlds": tiny_data["worlds"], "primitives": tiny_data["primitives"]}, quiet=True)


def _check(tiny_data, datasets):
    lib = read_primitives(tiny_data["primitives"])
    tdata.check_datasets(datasets, lib, tiny_data["worlds"], pieces=4, lam=5, horizon=8.0)


def test_two_datasets_concatenate_in_order(tiny_data, tmp_path):
    extra = _extra(tiny_data, tmp_path / "extra.h5")
    _check(tiny_data, [tiny_data["dataset"], extra])
    both, worlds = tdata.read_inputs([tiny_data["dataset"], extra], tiny_data["worlds"])
    a, b = read_dataset(tiny_data["dataset"]), read_dataset(extra)
    assert len(both) == len(a) + len(b) and len(worlds) == 3
    for name in ("depth", "velocity", "goal", "label_points", "label_primitive", "world", "split", "expert"):
        assert np.array_equal(getattr(both, name), np.concatenate([getattr(a, name), getattr(b, name)])), name
    single, _ = tdata.read_inputs(tiny_data["dataset"], tiny_data["worlds"])
    assert np.array_equal(single.depth, a.depth)  # one path: the dataset as before


def test_a_camera_mismatch_is_refused_by_name(tiny_data, tmp_path):
    extra = _extra(tiny_data, tmp_path / "wide.h5", overrides=("common.camera.hfov_deg=100",))
    with pytest.raises(ArtifactError) as exc:
        _check(tiny_data, [tiny_data["dataset"], extra])
    assert "hfov_deg" in str(exc.value) and "wide.h5" in str(exc.value) and "\n" not in str(exc.value)


def test_a_dataset_of_another_library_is_refused(tiny_data, tmp_path):
    from tests.support.render_synthetic import make_primitives

    other = make_primitives(tiny_data["experts"], tmp_path / "p4.h5", k=4)
    table, _ = read_experts(tiny_data["experts"])
    lib4 = read_primitives(other)
    data = sample_labels(table, lib4.assignment)
    ds4 = write_samples(train_params("build_primitives.k=4"), tmp_path / "d4.h5", data, tiny_data["worlds"], k=4, config={},
                        inputs={"worlds": tiny_data["worlds"], "primitives": other}, quiet=True)
    with pytest.raises(ArtifactError) as exc:
        _check(tiny_data, [tiny_data["dataset"], ds4])
    assert "K" in str(exc.value) and "\n" not in str(exc.value)


def test_train_samples_of_a_val_or_test_world_are_refused(tiny_data, tmp_path):
    forged = _extra(tiny_data, tmp_path / "forged.h5", splits=[1, 2])  # val and test worlds' rows marked train
    _check(tiny_data, [tiny_data["dataset"], forged])  # the file checks pass; the split rule is by world
    with pytest.raises(ArtifactError) as exc:
        tdata.read_inputs([tiny_data["dataset"], forged], tiny_data["worlds"])
    assert "splits stay by world" in str(exc.value) and "forged.h5" in str(exc.value)


def test_no_val_samples_in_the_union_is_refused(tiny_data, tmp_path):
    extra = _extra(tiny_data, tmp_path / "extra.h5")
    with pytest.raises(ArtifactError) as exc:
        _check(tiny_data, [extra])
    assert "no val samples" in str(exc.value)


def test_the_same_dataset_twice_is_refused(tiny_data, tmp_path):
    import shutil

    copy = tmp_path / "copy.h5"
    shutil.copy(tiny_data["dataset"], copy)
    with pytest.raises(ArtifactError) as exc:
        _check(tiny_data, [tiny_data["dataset"], copy])
    assert "the same dataset" in str(exc.value) and "copy.h5" in str(exc.value)
