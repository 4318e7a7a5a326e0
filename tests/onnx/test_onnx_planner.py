"""LearnedPlanner's network step through ONNX Runtime plans what the torch step plans; the
backend argument is checked (allowed values, the packages it needs)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from e2eplan.model.planner import BACKENDS, LearnedPlanner, inference_options, resolve_backend
from tests.onnx.onnx_cases import ARCH, random_net, write_model_file


def _cases():
    rng = np.random.default_rng(0)
    depth = np.full((ARCH.height, ARCH.width), 20.0, np.float32)
    wall = depth.copy()
    wall[:, 40:90] = 3.0
    holes = rng.uniform(1.0, 20.0, depth.shape).astype(np.float32)
    holes[::3] = np.nan
    holes[:, ::5] = np.inf
    holes[10:20] = 0.0
    mm = (1000 * rng.uniform(0.5, 19.0, depth.shape)).astype(np.uint16)
    return [
        (depth, [1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [8.0, 0.0, 0.0]),
        (wall, [2.0, 0.3, 0.0], [0.5, -0.2, 0.1], [6.0, 2.0, 0.5]),
        (holes, [0.5, -0.5, 0.2], [1.0, 0.0, 0.0], [3.0, -1.0, 0.0]),  # goal within the horizon: arrival corridor
        (mm, [1.5, 0.0, 0.0], [0.0, 0.0, 0.0], [8.0, -3.0, 0.0]),
    ]


@pytest.mark.parametrize("kwargs", [{"top_k": 3}, {"top_k": 2, "fallback_k": 3}, {"top_k": 1, "optimize": False}])
def test_onnxruntime_plans_what_torch_plans(kwargs):
    net = random_net(3)
    # the solver stops tighter than the planner's INFERENCE_TOL (3e-4), so that two runs from inputs
    # 1e-6 apart end near the same point (at 3e-4 they end up to 0.14 m apart on this flat objective)
    tight = dataclasses.replace(inference_options(), grad_tol=1e-5, rel_cost_tol=1e-5)
    torch_p = LearnedPlanner(net, backend="torch", options=tight, **kwargs)
    ort_p = LearnedPlanner(net, backend="onnxruntime", options=tight, **kwargs)
    assert (torch_p.backend, ort_p.backend) == ("torch", "onnxruntime")
    for depth, v, a, g in _cases():
        want = torch_p.plan(depth, np.array(v), np.array(a), np.array(g))
        got = ort_p.plan(depth, np.array(v), np.array(a), np.array(g))
        assert got.candidates.tolist() == want.candidates.tolist()
        assert (got.primitive, got.ok, got.reason) == (want.primitive, want.ok, want.reason)
        np.testing.assert_allclose(got.cube_center, want.cube_center, rtol=0, atol=1e-5)
        np.testing.assert_allclose(got.cube_half, want.cube_half, rtol=0, atol=1e-5)
        assert got.cube_center.dtype == np.float64 and got.candidates.dtype == np.int64
        if kwargs.get("optimize", True):
            # the same corridors to 1e-6 m: L-BFGS stops within its tolerance (‖∇J‖∞ ≤ 1e-5·|J|) at
            # slightly different points (measured: cost 1e-4 relative, positions 2 cm, durations 0.02 s)
            assert got.cost == pytest.approx(want.cost, rel=1e-3)
            assert _max_distance(got, want) < 0.05
        else:  # the spline through the centres: no iteration, the same to float precision
            np.testing.assert_allclose(got.durations, want.durations, rtol=0, atol=1e-5)
            np.testing.assert_allclose(got.coeffs, want.coeffs, rtol=1e-5, atol=1e-5)
        assert got.latency_ms.keys() == want.latency_ms.keys() and got.latency_ms["network"] > 0


def _position(out, s: float) -> np.ndarray:
    """Position at the fraction ``s`` of the total duration."""
    ends = np.cumsum(out.durations)
    i = min(int(np.searchsorted(ends, s * ends[-1])), len(ends) - 1)
    t = s * ends[-1] - (ends[i] - out.durations[i])
    return sum(out.coeffs[i, j] * t**j for j in range(6))


def _max_distance(a, b) -> float:
    """Largest distance (m) between two trajectories at 21 equal fractions of their durations."""
    return max(float(np.linalg.norm(_position(a, s) - _position(b, s))) for s in np.linspace(0.0, 1.0, 21))


def test_the_default_backend_is_onnxruntime_when_installed_else_torch(monkeypatch):
    import e2eplan.model.onnx as mod

    assert resolve_backend(None) == "onnxruntime" and LearnedPlanner(random_net(3)).backend == "onnxruntime"
    monkeypatch.setattr(mod, "onnx_available", lambda: False)
    assert resolve_backend(None) == "torch" and LearnedPlanner(random_net(3)).backend == "torch"
    with pytest.raises(ImportError, match=r"pip install 'e2eplan\[onnx\]'"):
        LearnedPlanner(random_net(3), backend="onnxruntime")


@pytest.mark.parametrize("backend", ["ort", "ONNXRUNTIME", "tensorrt", "", 1, True])
def test_a_bad_backend_is_refused_naming_the_allowed_values(backend):
    with pytest.raises(ValueError, match="backend must be one of torch, onnxruntime or None"):
        LearnedPlanner(random_net(3), backend=backend)
    assert BACKENDS == ("torch", "onnxruntime")


def test_from_files_passes_the_backend_on(tmp_path, monkeypatch):
    from types import SimpleNamespace

    import e2eplan.primitives.io as prim_io

    model, net = write_model_file(tmp_path / "model.h5")
    lib = SimpleNamespace(k=net.arch.k, n_points=net.arch.n_points, primitives=net.primitives.numpy().astype(np.float64))
    monkeypatch.setattr(prim_io, "read_primitives", lambda path: lib)  # the model's own library (from_files checks it)
    depth, v, a, g = _cases()[1]
    plans = {}
    for backend in ("torch", "onnxruntime"):
        p = LearnedPlanner.from_files(model, tmp_path / "primitives.h5", top_k=2, gate=False, backend=backend)
        assert p.backend == backend
        plans[backend] = p.plan(depth, np.array(v), np.array(a), np.array(g))
    assert plans["torch"].candidates.tolist() == plans["onnxruntime"].candidates.tolist()
    np.testing.assert_allclose(plans["torch"].cube_center, plans["onnxruntime"].cube_center, rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match="backend must be one of"):
        LearnedPlanner.from_files(model, tmp_path / "primitives.h5", backend="cuda")


@pytest.mark.parametrize("change", ["in_place", "load_state_dict", "replaced"])
def test_the_onnxruntime_step_follows_changed_weights(change):
    import copy

    import torch

    net = random_net(3)
    ort_p, torch_p = LearnedPlanner(net, backend="onnxruntime", top_k=3), LearnedPlanner(net, backend="torch", top_k=3)
    depth, v, a, g = (np.asarray(x) for x in _cases()[1])
    before = ort_p.plan(depth, v, a, g)
    other = random_net(8)
    if change == "in_place":
        with torch.no_grad():
            for p in net.parameters():
                p.mul_(-1.0)
    elif change == "load_state_dict":
        net.load_state_dict(other.state_dict())
    else:
        ort_p.net = torch_p.net = copy.deepcopy(other)
    got, want = ort_p.plan(depth, v, a, g), torch_p.plan(depth, v, a, g)
    assert got.candidates.tolist() == want.candidates.tolist()
    np.testing.assert_allclose(got.cube_center, want.cube_center, rtol=0, atol=1e-5)
    assert np.abs(got.cube_center - before.cube_center).max() > 1e-3 or got.candidates.tolist() != before.candidates.tolist()


@pytest.mark.parametrize("change", ["values", "k", "points"])
def test_from_files_refuses_another_library_by_name(tmp_path, monkeypatch, change):
    from types import SimpleNamespace

    import e2eplan.primitives.io as prim_io
    from e2eplan.errors import ArtifactError

    model, net = write_model_file(tmp_path / "model.h5")
    prims = net.primitives.numpy().astype(np.float64)
    prims = {"values": prims + 0.1, "k": prims[:-1], "points": prims[:, :-1]}[change]
    lib = SimpleNamespace(k=prims.shape[0], n_points=prims.shape[1], primitives=prims)
    monkeypatch.setattr(prim_io, "read_primitives", lambda path: lib)
    want = {"values": "another primitive library than .*primitives.h5", "k": "K of the model", "points": "Nλ of the model"}[change]
    with pytest.raises(ArtifactError, match=want):
        LearnedPlanner.from_files(model, tmp_path / "primitives.h5", gate=False)
