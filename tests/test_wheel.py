"""A wheel built from the checkout carries the presets and runs a stage outside the source tree.

(.ci/run goes further: it installs the wheel in a fresh virtual environment and runs the tiny
pipeline with it.)"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_wheel_ships_the_presets_and_runs_a_tiny_stage(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    shutil.copytree(ROOT / "e2eplan", src / "e2eplan", symlinks=True, ignore=ignore)
    shutil.copytree(ROOT / "pipelines", src / "pipelines", ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(tmp_path / "dist"), str(src)],
        capture_output=True, text=True, timeout=300,
    )
    if proc.returncode != 0 and "No module named" in proc.stderr:
        pytest.skip(f"cannot build wheels here: {proc.stderr.strip().splitlines()[-1]}")
    assert proc.returncode == 0, proc.stderr
    (wheel,) = (tmp_path / "dist").glob("e2eplan-*.whl")
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        for preset in sorted((ROOT / "pipelines").glob("*.yaml")):
            assert z.read(f"e2eplan/presets/{preset.name}") == preset.read_bytes()
        assert "e2eplan/cli.py" in names and "e2eplan/render/dataset_io.py" in names
        assert not any("__pycache__" in n or n.startswith("pipelines/") for n in names)
        z.extractall(tmp_path / "site")
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "site"), "DVC_NO_ANALYTICS": "1"}
    code = "import e2eplan.cli, sys; print(e2eplan.cli.__file__); sys.exit(e2eplan.cli.main(sys.argv[1:]))"
    proc = subprocess.run([sys.executable, "-c", code, "gen-worlds", "--preset", "tiny", "--out", "w.h5", "-q"],
                          cwd=run_dir, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().startswith(str(tmp_path / "site"))  # the wheel's code, not the checkout's
    assert (run_dir / "w.h5").stat().st_size > 1000
