"""``e2eplan export``: a model file → one ONNX graph that ONNX Runtime runs with the model's
outputs; the model goes through the checked reader (a tampered file is refused), the output is
written atomically and never over the model; bad input is one line on stderr, no traceback."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from e2eplan.cli import main
from e2eplan.model.onnx import OrtNetwork
from tests.onnx.onnx_cases import inputs, torch_outputs, write_model_file

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def model(tmp_path):
    return write_model_file(tmp_path / "model.h5", seed=5)


def _run(capsys, *args):
    capsys.readouterr()
    code = main(list(args))
    return code, capsys.readouterr().err


def _one_line(err, *needles):
    lines = err.strip().splitlines()
    assert len(lines) == 1 and all(n in lines[0] for n in needles), err
    assert "Traceback" not in err


def test_export_writes_a_graph_onnxruntime_runs_with_the_models_outputs(model, tmp_path, capsys):
    path, net = model
    code, err = _run(capsys, "export", "--model", str(path), "--out", str(tmp_path / "out" / "model.onnx"))
    assert code == 0, err
    assert f"wrote {tmp_path / 'out' / 'model.onnx'}" in err
    assert not [p for p in (tmp_path / "out").iterdir() if p.name != "model.onnx"]  # no temporary left
    ort_net = OrtNetwork(tmp_path / "out" / "model.onnx")
    assert ort_net.arch == net.arch
    x = inputs(2, seed=4, arch=net.arch)
    want = torch_outputs(net, *x, 3)
    got = ort_net.run(*x, 3)
    np.testing.assert_array_equal(got[0], want[0])
    for g, w in zip(got[1:], want[1:]):
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-5)


def test_a_missing_model_is_one_line_and_writes_nothing(tmp_path, capsys):
    code, err = _run(capsys, "export", "--model", str(tmp_path / "none.h5"), "--out", str(tmp_path / "m.onnx"))
    assert code == 1
    _one_line(err, "none.h5", "no such file")
    assert not list(tmp_path.iterdir())


def test_a_tampered_model_is_refused_by_the_reader(model, tmp_path, capsys):
    path, _ = model
    with h5py.File(path, "r+") as f:
        ds = f["weights/encoder.depth.fc.weight"]
        w = ds[()]
        w[0, 0] += 0.5
        ds[...] = w
    code, err = _run(capsys, "export", "--model", str(path), "--out", str(tmp_path / "m.onnx"))
    assert code == 1
    _one_line(err, "model.h5", "encoder.depth.fc.weight")
    assert not (tmp_path / "m.onnx").exists()


def test_a_file_that_is_not_a_model_is_refused(tmp_path, capsys):
    (tmp_path / "model.h5").write_bytes(b"\\x89HDF junk")
    code, err = _run(capsys, "export", "--model", str(tmp_path / "model.h5"), "--out", str(tmp_path / "m.onnx"))
    assert code == 1
    _one_line(err, "model.h5")
    assert not (tmp_path / "m.onnx").exists()


def test_an_out_that_is_the_model_or_a_folder_is_a_usage_error(model, tmp_path, capsys):
    path, _ = model
    before = path.read_bytes()
    code, err = _run(capsys, "export", "--model", str(path), "--out", str(path))
    assert code == 2
    _one_line(err, "usage error", "is also an input")
    assert path.read_bytes() == before
    code, err = _run(capsys, "export", "--model", str(path), "--out", str(tmp_path))
    assert code == 2
    _one_line(err, "usage error", "is a directory")


def test_an_existing_output_is_replaced_whole(model, tmp_path, capsys):
    path, _ = model
    out = tmp_path / "m.onnx"
    out.write_bytes(b"old")
    code, err = _run(capsys, "export", "--model", str(path), "--out", str(out))
    assert code == 0, err
    OrtNetwork(out)


def test_a_refused_export_in_a_new_interpreter_is_one_line_exit_2(model, tmp_path):
    """In a new interpreter: a refused export's exit code and its one stderr line, no traceback
    (the export itself and its exit 0 in process: the test above; a new interpreter adds ~3 s)."""
    path, _ = model
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    bad = subprocess.run([sys.executable, "-m", "e2eplan", "export", "--model", str(path), "--out", str(path)],
                         capture_output=True, text=True, env=env)
    assert bad.returncode == 2
    _one_line(bad.stderr, "is also an input")
