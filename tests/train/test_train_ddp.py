"""DDP: torchrun with 2 processes (gloo) gives the single-process model at equal global batch."""

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
import yaml

from e2eplan.config import to_dict
from e2eplan.train.io import read_model_file
from tests.support.render_synthetic import train_params


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("torchrun") is None, reason="torchrun not installed")
def test_two_processes_match_one(tmp_path, tiny_data):
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump(to_dict(train_params("train.imitation.epochs=2", "train.imitation.batch=4"))))
    args = ["train", "--dataset", str(tiny_data["dataset"]), "--primitives", str(tiny_data["primitives"]),
            "--worlds", str(tiny_data["worlds"]), "--params", str(params), "-q"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    one = subprocess.run([sys.executable, "-m", "e2eplan", *args, "--out", str(tmp_path / "one.h5")],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert one.returncode == 0, one.stderr
    two = subprocess.run(["torchrun", "--standalone", "--nproc_per_node", "2", "-m", "e2eplan", *args, "--out", str(tmp_path / "two.h5")],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert two.returncode == 0, two.stdout + two.stderr
    a, b = read_model_file(tmp_path / "one.h5"), read_model_file(tmp_path / "two.h5")
    assert sorted(a.arrays) == sorted(b.arrays)
    for name in a.arrays:
        np.testing.assert_allclose(b.arrays[name], a.arrays[name], rtol=1e-4, atol=1e-5, err_msg=name)
    # the per-epoch losses agree too, and training moved (the comparison is not between two initialisations)
    assert [h["train"]["loss"] for h in a.history] == pytest.approx([h["train"]["loss"] for h in b.history], rel=1e-4)
    assert a.history[0]["train"]["loss"] != a.history[1]["train"]["loss"]
