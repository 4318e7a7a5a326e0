"""Artifact round trip, byte-identical reruns, atomic writes, schema/version refusal."""

import hashlib
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

from e2eplan.artifacts import (
    DatasetSpec,
    Schema,
    content_sha256,
    describe_file,
    open_artifact,
    register_schema,
    write_artifact,
    write_dataset,
)
from e2eplan.errors import ArtifactError

TOY = register_schema(Schema(name="e2eplan/test-toy", version=3, datasets={"x": DatasetSpec("f", ("M", 2))}))


def _write(path, value=1.0, config=None):
    with write_artifact(path, TOY, config=config or {"a": 1}) as f:
        write_dataset(f, "x", np.full((4, 2), value))
        f.attrs["note"] = "hello"
    return path


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_round_trip_and_provenance(tmp_path):
    src = _write(tmp_path / "a.h5")
    with write_artifact(tmp_path / "b.h5", TOY, config={"b": [1, 2]}, inputs={"src": src}) as f:
        write_dataset(f, "x", np.zeros((1, 2)))
    with open_artifact(tmp_path / "b.h5", TOY) as f:
        assert f.attrs["schema"] == "e2eplan/test-toy"
        assert int(f.attrs["schema_version"]) == 3
        assert '"b":[1,2]' in f.attrs["config"]
        assert f.attrs["content_sha256"] == content_sha256(f)
        with h5py.File(src) as g:
            assert g.attrs["content_sha256"] in f.attrs["inputs"]
    info = describe_file(tmp_path / "b.h5")
    assert info["valid"], info["problems"]
    assert info["datasets"]["x"] == {"shape": [1, 2], "dtype": "float64"}


def test_byte_identical_rerun(tmp_path):
    a = _write(tmp_path / "a.h5")
    b = _write(tmp_path / "b.h5")
    assert _sha(a) == _sha(b)
    c = _write(tmp_path / "c.h5", value=2.0)
    assert _sha(a) != _sha(c)


def test_content_hash_detects_tampering(tmp_path):
    a = _write(tmp_path / "a.h5")
    with h5py.File(a, "r+") as f:
        f["x"][0, 0] = 42.0
    info = describe_file(a)
    assert not info["valid"]
    assert any("content_sha256 mismatch" in p for p in info["problems"])


def test_failed_write_leaves_nothing(tmp_path):
    target = tmp_path / "a.h5"
    with pytest.raises(RuntimeError):
        with write_artifact(target, TOY, config={}) as f:
            write_dataset(f, "x", np.zeros((2, 2)))
            raise RuntimeError("boom")
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []


def test_killed_writer_leaves_no_final_file(tmp_path):
    target = tmp_path / "killed.h5"
    code = textwrap.dedent(
        f"""
        import os, numpy as np
        from e2eplan.artifacts import Schema, write_artifact, write_dataset
        S = Schema(name="e2eplan/test-toy", version=3)
        with write_artifact({str(target)!r}, S, config={{}}) as f:
            write_dataset(f, "x", np.zeros((1000, 2)))
            os._exit(9)  # killed mid-write: no cleanup, no rename
        """
    )
    proc = subprocess.run([sys.executable, "-c", code])
    assert proc.returncode == 9
    assert not target.exists()


def test_schema_and_version_refusal(tmp_path):
    a = _write(tmp_path / "a.h5")
    other = Schema(name="e2eplan/other", version=1)
    with pytest.raises(ArtifactError, match=r"a\.h5: wrong schema: expected e2eplan/other, found e2eplan/test-toy"):
        open_artifact(a, other)
    newer = Schema(name="e2eplan/test-toy", version=4)
    with pytest.raises(ArtifactError, match="expected 4, found 3"):
        open_artifact(a, newer)


def test_missing_truncated_and_foreign_files(tmp_path):
    with pytest.raises(ArtifactError, match="no such file"):
        open_artifact(tmp_path / "nope.h5", TOY)
    a = _write(tmp_path / "a.h5")
    cut = tmp_path / "cut.h5"
    cut.write_bytes(a.read_bytes()[:600])
    with pytest.raises(ArtifactError, match="truncated or corrupt"):
        open_artifact(cut, TOY)
    plain = tmp_path / "plain.h5"
    with h5py.File(plain, "w") as f:
        f["x"] = 1
    with pytest.raises(ArtifactError, match="not an e2eplan artifact"):
        open_artifact(plain, TOY)


def test_validation_reports_shape_problems(tmp_path):
    with write_artifact(tmp_path / "bad.h5", TOY, config={}) as f:
        write_dataset(f, "x", np.zeros((3, 5)))
    info = describe_file(tmp_path / "bad.h5")
    assert not info["valid"]
    assert any("axis 1 has 5, expected 2" in p for p in info["problems"])


def test_require_built_from_names_the_file_and_the_input(tmp_path):
    from e2eplan.artifacts import require_built_from

    src, other = _write(tmp_path / "src.h5", 1.0), _write(tmp_path / "other.h5", 2.0)
    with write_artifact(tmp_path / "made.h5", TOY, config={}, inputs={"src": src}) as f:
        write_dataset(f, "x", np.zeros((1, 2)))
    made = tmp_path / "made.h5"
    require_built_from(made, TOY, "src", src, TOY, "built from")  # the very input: passes
    with pytest.raises(ArtifactError, match=r"made\.h5: built from another src file \(.*src\.h5, content_sha256 \w{12}\), not .*other\.h5"):
        require_built_from(made, TOY, "src", other, TOY, "built from")
    with pytest.raises(ArtifactError, match=r"other\.h5: not the src the toy .*made\.h5 was built from \(content hash"):
        require_built_from(made, TOY, "src", other, TOY, "built from", named_by="toy")
    with pytest.raises(ArtifactError, match=r"made\.h5: records no seed input; cannot tell whether it was built from"):
        require_built_from(made, TOY, "seed", src, TOY, "built from")
    require_built_from(made, TOY, "seed", other, TOY, "built from", required=False)  # nothing recorded, not required


def test_require_same_library_checks_k_n_points_then_values():
    from e2eplan.artifacts import require_same_library

    lib = np.arange(2 * 3 * 3, dtype=np.float64).reshape(2, 3, 3)
    require_same_library("m.h5", "the model", lib + 1e-7, "p.h5", lib)
    with pytest.raises(ArtifactError, match=r"m\.h5: incompatible K of the model against the library's: expected 2, found 1"):
        require_same_library("m.h5", "the model", lib[:1], "p.h5", lib)
    with pytest.raises(ArtifactError, match=r"incompatible Nλ of the model against the library's: expected 3, found 2"):
        require_same_library("m.h5", "the model", lib[:, :2], "p.h5", lib)
    with pytest.raises(ArtifactError, match=r"m\.h5: the model was trained with another primitive library than p\.h5"):
        require_same_library("m.h5", "the model", lib + 0.1, "p.h5", lib)
