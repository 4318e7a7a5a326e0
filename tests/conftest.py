"""Fixtures the whole suite shares, built once per session and only when a test asks for them.

- ``tiny_art``: the tiny preset (2 expert episodes per world, k = 3) through gen-worlds,
  record-experts, build-primitives and render-dataset, in this process, and two seeded untrained
  models on its library (model-imitation.h5, model.h5 joint) as ``e2eplan train`` writes them:
  the fault, model-file and CLI tests.
- ``rendered_data``: ``tests.support.render_synthetic.tiny_rendered_data`` (3 worlds of 30 m, one
  per split, straight experts, k = 3, rendered): the train, bench and aggregate tests take a copy.
- ``tiny_stage_inputs``: a writable copy of ``tiny_art``'s inputs and other experts: test_cli's table.

Both folders are shared: a test never writes into them. A test that changes a file copies it
first (``copy_inputs``); the folders are made read-only (root ignores that) and their files are
hashed again at the end of the session: a file added, changed or removed fails there, by name.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import stat
from pathlib import Path

import pytest

os.environ.setdefault("DVC_NO_ANALYTICS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")


def pytest_collection_modifyitems(config, items):
    """Leave the ``bench`` tests out unless ``-m`` names them (``-m bench``), so that the suite
    (``pytest``) and its fast lane (``pytest -m 'not slow'``) both skip them; the ``slow`` ones first."""
    if "bench" not in (config.option.markexpr or ""):
        bench = [item for item in items if item.get_closest_marker("bench")]
        if bench:
            config.hook.pytest_deselected(items=bench)
            items[:] = [item for item in items if not item.get_closest_marker("bench")]
    # pytest-xdist (--dist loadgroup): a package whose session fixtures are costly runs on one
    # worker (each worker would build them again), and so do the parametrisations of a test that
    # compiles numba kernels (concurrent workers would both compile what one caches for the other)
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            parts = Path(str(item.path)).relative_to(Path(__file__).parent).parts
            group = parts[0] if parts[0] in GROUPED_PACKAGES else "/".join(parts)
            if group in GROUPED_PACKAGES or group in GROUPED_FILES:
                item.add_marker(pytest.mark.xdist_group(group))
    # the order (within a rank, the collection's; --no-loadscope-reorder keeps pytest-xdist from
    # putting the largest groups first): ORDER, then the other slow runs, then the other groups (a
    # group is one unit of work), then the rest; so the workers start the long units at once and
    # spend the end of the run on short tests
    def rank(item):
        first = next((i for i, name in enumerate(ORDER) if item.nodeid.startswith(name)), None)
        if first is not None:
            return first
        return len(ORDER) + (0 if item.get_closest_marker("slow") else 1 if item.get_closest_marker("xdist_group") else 2)

    items.sort(key=rank)


COMPILE_FIRST = ("tests/bench/", "tests/model/test_gate_compiled.py", "tests/sim/test_sim_controller.py",
                 "tests/opt/test_parameter_partials.py", "tests/opt/test_objective.py", "tests/model/test_gate.py")
"""The bench group (its first flight compiles the solver, which nearly every other test needs), then
tests that compile the other trees without it (the depth gate, the tracker, the layer's finish
and backward). On an empty numba cache one worker compiles those while the other compiles the
solver, instead of waiting on the other's lock (e2eplan.kernel) for the solver, the gate and the
tracker in turn: a fresh clone's fast lane took 155 s before this order, 106 s after it."""
ORDER = ("tests/test_pipeline.py::test_dvc_repro", *COMPILE_FIRST, "tests/test_readme.py::test_every_readme_block_runs")
"""The run's first units: the dvc run (the longest, 2-3 minutes; its subprocesses compile the
pipeline's kernels) on one worker, COMPILE_FIRST on the other, then the README's run (1-2 minutes)."""
GROUPED_PACKAGES = ("aggregate", "bench", "expert", "train")
"""Test packages with costly session fixtures (an aggregate round, trained pairs, expert tables)."""
GROUPED_FILES = ("opt/test_compiled_backward.py",)
"""Test files whose parametrisations compile the same numba kernels."""


def _digests(d: Path) -> dict[str, str]:
    """Name → sha256 of every file in ``d`` (a folder: ``"folder"``)."""
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "folder" for p in sorted(d.iterdir())}


def _share(d: Path):
    """Make ``d`` read-only and return the end-of-session check: the same names, the same bytes."""
    before = _digests(d)
    d.chmod(stat.S_IRUSR | stat.S_IXUSR | stat.S_IRGRP | stat.S_IXGRP)

    def check():
        d.chmod(stat.S_IRWXU)  # pytest removes old temporary folders
        after = _digests(d)
        changed = sorted(n for n in before.keys() | after.keys() if before.get(n) != after.get(n))
        assert not changed, f"a test added, changed or removed the shared fixture files {changed} in {d}: copy them first"

    return check


def _built_once(tmp_path_factory, name: str, build) -> Path:
    """The folder ``name`` made by ``build(folder)`` once per test run: in this process without
    pytest-xdist; with it, by the first worker that asks, under a file lock in the run's shared
    temporary folder, the other workers waiting and then reading the same files."""
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if worker is None:
        d = tmp_path_factory.mktemp(name)
        build(d)
        return d
    from filelock import FileLock

    root = tmp_path_factory.getbasetemp().parent  # shared by the run's workers
    d, done = root / name, root / f"{name}.done"
    with FileLock(str(root / f"{name}.lock")):
        if not done.exists():
            if d.exists():  # a worker failed in the middle of building it
                d.chmod(stat.S_IRWXU)
                shutil.rmtree(d)
            d.mkdir()
            build(d)
            done.touch()
    return d


def copy_inputs(src: Path, dst: Path, names=None) -> Path:
    """Copy the files ``names`` (all files if None) of a shared fixture folder into ``dst``."""
    dst.mkdir(parents=True, exist_ok=True)
    for p in sorted(src.iterdir()):
        if p.is_file() and (names is None or p.name in names):
            shutil.copy(p, dst / p.name)
    return dst


@pytest.fixture(scope="session")
def tiny_art(tmp_path_factory):
    """Folder with the tiny preset's worlds.h5, experts.h5, primitives.h5, dataset.h5 and two seeded
    untrained models (``tests.support.tiny_art``). Shared: copy before changing anything."""
    from tests.support.tiny_art import make_tiny_art

    d = _built_once(tmp_path_factory, "tiny_art", make_tiny_art)
    check = _share(d)
    yield d
    check()


@pytest.fixture(scope="session")
def rendered_data_dir(tmp_path_factory):
    """The shared folder of ``tiny_rendered_data`` (worlds, experts, primitives, dataset)."""
    from tests.support.render_synthetic import tiny_rendered_data

    d = _built_once(tmp_path_factory, "rendered_data", tiny_rendered_data)
    check = _share(d)
    yield d
    check()


@pytest.fixture(scope="session")
def rendered_data(rendered_data_dir, tmp_path_factory):
    """A function making a private copy of ``rendered_data_dir`` in a new folder named ``name``:
    the dict of ``tiny_rendered_data`` (name → path, and ``dir``)."""

    def copy(name: str) -> dict:
        d = copy_inputs(rendered_data_dir, tmp_path_factory.mktemp(name))
        return {"dir": d, **{n: d / f"{n}.h5" for n in ("worlds", "experts", "primitives", "dataset")}}

    return copy


@pytest.fixture(scope="session")
def tiny_stage_inputs(tiny_art, tmp_path_factory):
    """A writable folder for the CLI's bad-input table: copies of ``tiny_art``'s worlds.h5,
    experts.h5 and primitives.h5, and other.h5 (the same worlds' experts with record_experts.seed=1)."""
    from e2eplan.config import load_params
    from e2eplan.expert import stage as experts
    from tests.support.tiny_art import SMALL

    d = copy_inputs(tiny_art, tmp_path_factory.mktemp("stage_inputs"), ("worlds.h5", "experts.h5", "primitives.h5"))
    experts.main(load_params(preset="tiny", overrides=[*SMALL, "record_experts.seed=1"]), d / "worlds.h5", d / "other.h5",
                 quiet=True)
    return d
