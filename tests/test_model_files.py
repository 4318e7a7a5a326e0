"""Model files are never trusted (issue 22, points 1 and 2): every reader verifies the hashes, the
weights' names, shapes, dtypes, finiteness and magnitude and the attributes, and refuses in one line
naming the file and the dataset; provenance records the hash of what was read; run settings that
contradict the model are refused by key, naming what the model was trained with."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
import time

import h5py
import numpy as np
import pytest

from e2eplan.artifacts import _hashes, describe_file, input_record
from e2eplan.config import load_params
from e2eplan.errors import ArtifactError, ConfigError
from tests.support.tiny_art import SMALL

WEIGHT = "weights/encoder.depth.fc.weight"
"""The largest weight of the tiny network (the one tampered with)."""


@pytest.fixture(scope="module")
def art(tiny_art):
    """The suite's tiny worlds, experts, primitives and dataset files and two seeded untrained models
    (model-imitation.h5, model.h5 joint; tests/conftest.py ``tiny_art``): shared, copy before changing."""
    return tiny_art


def _copy(art, tmp_path, *names):
    for n in names or ("model.h5",):
        shutil.copy(art / n, tmp_path / n)
    return tmp_path / (names[0] if names else "model.h5")


def _rehash(f):
    """What a buggy writer would do: store hashes that match the (bad) content."""
    content, objects = _hashes(f)
    f.attrs["content_sha256"] = content
    f.attrs["object_sha256"] = json.dumps(objects, sort_keys=True)


def _edit(fn, rehash=False):
    def tamper(path):
        with h5py.File(path, "r+") as f:
            fn(f)
            if rehash:
                _rehash(f)
    return tamper


def _set(value, index=(0, 0)):
    def fn(f):
        f[WEIGHT][index] = value
    return fn


def _scale(factor):
    def fn(f):
        f[WEIGHT][...] = f[WEIGHT][()] * np.float32(factor)
    return fn


def _retype(f):
    data = f[WEIGHT][()].astype(np.float64)
    del f[WEIGHT]
    f.create_dataset(WEIGHT, data=data)


def _as_group(f):
    del f[WEIGHT]
    f.create_group(WEIGHT)


def _attr(name, value):
    def fn(f):
        f.attrs[name] = value
    return fn


def _config_edit(f):
    cfg = json.loads(f.attrs["config"])
    cfg["common"]["rho"] = 99.0
    f.attrs["config"] = json.dumps(cfg, sort_keys=True)


def _config_garbage(f):
    f.attrs["config"] = "{"
    f.attrs["config_sha256"] = hashlib.sha256(b"{").hexdigest()


def _flip(path, gzip=False):
    if gzip:  # the same values, compressed: the hashes still hold until the chunk is damaged
        with h5py.File(path, "r+") as f:
            data = f[WEIGHT][()]
            del f[WEIGHT]
            f.create_dataset(WEIGHT, data=data, compression="gzip", chunks=data.shape)
    with h5py.File(path, "r") as f:
        ds = f[WEIGHT]
        offset = ds.id.get_offset() if ds.chunks is None else ds.id.get_chunk_info(0).byte_offset
        size = ds.id.get_storage_size() if ds.chunks is None else ds.id.get_chunk_info(0).size
    with open(path, "r+b") as fh:
        fh.seek(offset + size // 3)
        fh.write(b"\xa5" * max(8, size // 3))


def _relabel(path):
    """The imitation model's file relabelled a joint model (its attributes edited in place)."""
    shutil.copy(path.with_name("model-imitation.h5"), path)
    _edit(_attr("mode", "joint"))(path)


TAMPER = [
    ("NaN weight", _edit(_set(np.nan)), WEIGHT),
    ("inf weight", _edit(_set(np.inf)), WEIGHT),
    ("NaN weight, rehashed", _edit(_set(np.nan), rehash=True), f"{WEIGHT}: non-finite"),
    ("weights x1.01", _edit(_scale(1.01)), f"dataset {WEIGHT} changed"),
    ("1e30 weights", _edit(_set(1e30, ...)), WEIGHT),
    ("1e30 weights, rehashed", _edit(_set(1e30, ...), rehash=True), f"{WEIGHT}: |value| up to 1e+30"),
    ("flipped bytes", _flip, f"dataset {WEIGHT} changed"),
    ("corrupt gzip chunk", lambda p: _flip(p, gzip=True), f"dataset {WEIGHT} is unreadable"),
    ("mode relabelled", _relabel, "root attributes changed"),
    ("unknown mode, rehashed", _edit(_attr("mode", "banana"), rehash=True), "'mode' is 'banana'"),
    ("float64 weight", _edit(_retype), f"{WEIGHT}: dtype float64, written as float32"),
    ("float64 weight, rehashed", _edit(_retype, rehash=True), f"{WEIGHT}: dtype float64, written as float32"),
    ("config edited", _edit(_config_edit), "'config' changed since written"),
    ("config not JSON", _edit(_config_garbage), "'config' is not"),
    ("best_epoch not an integer", _edit(_attr("best_epoch", "abc"), rehash=True), "'best_epoch' is 'abc', not an integer"),
    ("history not JSON", _edit(_attr("history", "[{"), rehash=True), "'history' is not JSON"),
    ("weight is a group", _edit(_as_group, rehash=True), f"{WEIGHT} is a group, not a dataset"),
    ("weight missing", _edit(lambda f: f.__delitem__(WEIGHT), rehash=True), f"{WEIGHT}: missing"),
]


def _readers():
    from e2eplan.model.io import load_network, load_trained, read_model_file
    from e2eplan.model.planner import LearnedPlanner
    from e2eplan.sim.planners.learned import load_learned
    from e2eplan.train.checkpoint import load_network as train_load_network

    return {
        "read_model_file": read_model_file,
        "load_network": load_network,
        "load_trained": load_trained,
        "train.checkpoint.load_network": train_load_network,
        "LearnedPlanner.from_files": lambda p: LearnedPlanner.from_files(p, p.with_name("primitives.h5")),
        "sim load_learned": lambda p: load_learned(p, top_k=2, optimize=True),
    }


@pytest.mark.parametrize("case, tamper, needle", TAMPER, ids=[t[0] for t in TAMPER])
def test_every_reader_refuses_a_changed_model_in_one_line(case, tamper, needle, art, tmp_path):
    path = _copy(art, tmp_path, "model.h5", "model-imitation.h5", "primitives.h5")
    tamper(path)
    for name, read in _readers().items():
        with pytest.raises(ArtifactError) as err:
            read(path)
        message = str(err.value)
        assert message.startswith(f"{path}: ") and needle in message and "\n" not in message, (name, message)
    info = describe_file(path)  # inspect finds the same problem, and never raises
    assert info["valid"] is False and any(needle in p for p in info["problems"]), info["problems"]


def test_an_intact_model_loads_with_its_recomputed_hash(art, tmp_path):
    from e2eplan.model.io import load_trained

    path = _copy(art, tmp_path)
    net, mf, common = load_trained(path)
    with h5py.File(path, "r") as f:
        assert mf.content_sha256 == f.attrs["content_sha256"] == _hashes(f)[0]
    assert mf.mode == "joint" and common.pieces * common.lam == net.arch.n_points
    assert all(a.dtype == (bool if n == "primitive_mask" else np.float32) for n, a in mf.arrays.items())


def test_provenance_records_the_hash_of_what_was_read(art, tmp_path):
    path = _copy(art, tmp_path)
    with h5py.File(path, "r") as f:
        stored = str(f.attrs["content_sha256"])
    assert input_record(path)["content_sha256"] == stored
    time.sleep(0.01)
    with h5py.File(path, "r+") as f:  # changed under its stored hash (no reader would accept it)
        f[WEIGHT][0, 0] += 1.0
        recomputed = _hashes(f)[0]
    record = input_record(path)
    assert record["content_sha256"] == recomputed != stored


def test_the_layout_check_matches_the_network_and_allocates_nothing_for_a_huge_claim(art, tmp_path):
    from e2eplan.model.io import expected_layout, parse_architecture, read_model_file
    from e2eplan.model.network import PlannerNet

    mf = read_model_file(art / "model.h5")
    arch = parse_architecture(mf.architecture)
    net = PlannerNet(arch, mf.arrays["primitives"])
    assert expected_layout(arch) == {n: (tuple(t.shape), np.dtype(str(t.dtype).removeprefix("torch.")))
                                     for n, t in net.state_dict().items()}
    path = _copy(art, tmp_path)
    with h5py.File(path, "r+") as f:  # a (rehashed) architecture claiming 4096 x 4096 images
        a = json.loads(f.attrs["architecture"])
        a["height"] = a["width"] = 4096
        f.attrs["architecture"] = json.dumps(a, sort_keys=True)
        _rehash(f)
    t0 = time.perf_counter()
    with pytest.raises(ArtifactError, match=r"weights/encoder\.depth\.fc\.weight: shape \(64, 960\), the architecture expects \(64, 1048576\)"):
        read_model_file(path)
    assert time.perf_counter() - t0 < 5.0


# --------------------------------------------------------------------------- settings against the model


def _common(path):
    from e2eplan.model.io import read_model_file, trained_common

    return trained_common(read_model_file(path))


@pytest.mark.parametrize("override, key, trained", [
    ("common.pieces=5", "common.pieces", "common.pieces=4"),
    ("common.lam=4", "common.lam", "common.lam=5"),
    ("common.camera.hfov_deg=60", "common.camera.hfov_deg", "common.camera.hfov_deg=90.0"),
    ("common.camera.width=80", "common.camera.width", "common.camera.width=160"),
    ("common.camera.height=48", "common.camera.height", "common.camera.height=96"),
    ("common.camera.near=0.3", "common.camera.near", "common.camera.near=0.1"),
    ("common.camera.far=10", "common.camera.far", "common.camera.far=20.0"),
    ("common.horizon=6", "common.horizon", "common.horizon=8.0"),
    ("common.limits.a_max=5", "common.limits.a_max", "common.limits.a_max=8.0"),
    ("common.rho=3", "common.rho", "common.rho="),
])
def test_settings_that_contradict_the_model_are_refused_by_key(override, key, trained, art):
    from e2eplan.model.io import check_settings

    model = _common(art / "model.h5")
    run = load_params(preset="tiny", overrides=[*SMALL, override]).common
    with pytest.raises(ConfigError) as err:
        check_settings(model, run, art / "model.h5")
    message = str(err.value)
    assert f"{override.split('=')[0]}=" in message and key in message and trained in message and str(art / "model.h5") in message
    check_settings(model, load_params(preset="tiny", overrides=SMALL).common, art / "model.h5")  # the model's own: fine


def test_the_speed_limit_and_rho_pass_only_where_the_caller_overrides_them(art):
    from e2eplan.model.io import check_settings

    model = _common(art / "model.h5")
    run = load_params(preset="tiny", overrides=[*SMALL, "common.limits.v_max=2", "common.rho=3"]).common
    with pytest.raises(ConfigError, match="common.limits.v_max"):
        check_settings(model, run, "m.h5")
    check_settings(model, run, "m.h5", allow=("limits.v_max", "common.rho"))
    with pytest.raises(ConfigError, match="common.lam"):
        check_settings(model, dataclasses.replace(run, lam=4), "m.h5", allow=("limits.v_max", "rho"))


def test_the_sim_planner_refuses_contradicting_settings(art):
    from e2eplan.sim.planners.learned import learned_planner

    p = load_params(preset="tiny", overrides=[*SMALL, "common.pieces=5"])
    with pytest.raises(ConfigError, match=r"common\.pieces=5 contradicts the model .*model\.h5: it was trained with common\.pieces=4"):
        learned_planner("learned", p.common, p.bench, art / "model.h5")
    p = load_params(preset="tiny", overrides=[*SMALL, "common.limits.v_max=2"])
    assert learned_planner("learned", p.common, p.bench, art / "model.h5", v_max=2.0).planner.limits.v_max == 2.0  # the bench's sweep
