"""The runnable examples run and show what they claim."""

import importlib.util
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_fit_cubes_lowers_the_energy():
    energies = _load("fit_cubes").main(steps=8, quiet=True)
    assert len(energies) == 8
    assert energies[-1] < 0.8 * energies[0]
