"""The exported graph in ONNX Runtime gives the torch network's outputs (primitives, centres, half
sides, logits) to 1e-5 for any batch size and k, with the input normalisation inside the graph
(NaN, ±inf and ≤ 0 depth read as far), the mask respected and k capped at the allowed count."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch

from e2eplan.model.heads import MASKED_LOGIT
from e2eplan.model.onnx import (
    INPUTS,
    OUTPUTS,
    OrtNetwork,
    export_bytes,
    export_onnx,
    ort_network,
)
from tests.onnx.onnx_cases import ARCH, inputs, random_net, torch_outputs

MASK = np.array([True, False, True, True, False, True])
"""Four of the six primitives allowed."""


@pytest.fixture(scope="module")
def graphs():
    """(net, OrtNetwork) for an unmasked and a masked random network."""
    out = {}
    for name, mask in (("all", None), ("masked", MASK)):
        net = random_net(1 if mask is None else 2, mask)
        out[name] = (net, OrtNetwork(export_bytes(net)))
    return out


@pytest.mark.parametrize("which", ["all", "masked"])
@pytest.mark.parametrize("B", [1, 3, 8])
@pytest.mark.parametrize("k", [1, 2, 4, 9])
def test_outputs_equal_the_torch_network(graphs, which, B, k):
    net, ort_net = graphs[which]
    x = inputs(B, seed=10 * B + k)
    want = torch_outputs(net, *x, k)
    got = ort_net.run(*x, k)
    allowed = int(net.primitive_mask.sum())
    assert got[0].dtype == np.int64 and got[0].shape == (B, min(k, allowed))
    assert got[1].shape == (B, min(k, allowed), ARCH.n_points, 3) and got[2].shape == (B, min(k, allowed), ARCH.n_points)
    assert got[3].shape == (B, ARCH.k)
    np.testing.assert_array_equal(got[0], want[0])
    for g, w in zip(got[1:], want[1:]):
        assert g.dtype == np.float32
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-5)
    assert np.all(np.isfinite(got[1])) and np.all(np.isfinite(got[2]))
    # the outputs depend on the input (not the primitives themselves): the corridor head is live
    assert np.abs(got[1] - net.primitives.numpy()[got[0]]).max() > 1e-3
    if which == "masked":
        assert np.isin(got[0], np.flatnonzero(MASK)).all()
        assert np.all(got[3][:, ~MASK] == MASKED_LOGIT)
    # top_k is run without the logits
    for g, w in zip(ort_net.top_k(*x, k), got[:3]):
        np.testing.assert_array_equal(g, w)


def test_no_return_pixels_read_as_far_inside_the_graph(graphs):
    net, ort_net = graphs["all"]
    depth, v, a, g = inputs(1, seed=3, bad=False)
    far = np.full_like(depth, ARCH.norm.far)
    ref = ort_net.run(far, v, a, g, 3)
    for value in (np.nan, np.inf, -np.inf, 0.0, -1.0, 1e4):
        got = ort_net.run(np.full_like(depth, value), v, a, g, 3)
        np.testing.assert_array_equal(got[0], ref[0])
        for x, y in zip(got[1:], ref[1:]):
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-6)
    # and a near obstacle changes the logits (the depth enters the graph at all)
    near = far.copy()
    near[0, 30:70, 60:100] = 0.5
    assert np.abs(ort_net.run(near, v, a, g, 3)[3] - ref[3]).max() > 1e-4
    # below near clips to near
    np.testing.assert_allclose(ort_net.run(np.full_like(depth, 1e-3), v, a, g, 1)[3],
                               ort_net.run(np.full_like(depth, ARCH.norm.near), v, a, g, 1)[3], rtol=0, atol=1e-6)
    want = torch_outputs(net, np.full_like(depth, np.nan), v, a, g, 3)
    np.testing.assert_allclose(ort_net.run(np.full_like(depth, np.nan), v, a, g, 3)[3], want[3], rtol=0, atol=1e-5)


def test_k_is_a_scalar_or_one_element_and_dynamic(graphs):
    net, ort_net = graphs["all"]
    x = inputs(2, seed=5)
    feeds = dict(zip(INPUTS[:4], x))
    as_scalar = ort_net.session.run(None, {**feeds, "k": np.array(3, np.int64)})
    as_vector = ort_net.session.run(None, {**feeds, "k": np.array([3], np.int64)})
    for s, v in zip(as_scalar, as_vector):
        np.testing.assert_array_equal(s, v)
    assert as_scalar[0].shape == (2, 3)
    assert [i.name for i in ort_net.session.get_inputs()] == list(INPUTS)
    assert [o.name for o in ort_net.session.get_outputs()] == list(OUTPUTS)


@pytest.mark.parametrize("k", [0, -1, 2.5, True, "3", None])
def test_a_bad_k_is_refused(graphs, k):
    _, ort_net = graphs["all"]
    with pytest.raises(ValueError, match="k must be an integer >= 1"):
        ort_net.top_k(*inputs(1), k)


def test_bad_shapes_are_refused(graphs):
    _, ort_net = graphs["all"]
    depth, v, a, g = inputs(2)
    with pytest.raises(ValueError, match=r"depth must be \(B, 96, 160\)"):
        ort_net.top_k(depth[:, :, :80], v, a, g, 2)
    with pytest.raises(ValueError, match=r"depth must be \(B, 96, 160\)"):
        ort_net.top_k(depth[0], v, a, g, 2)
    with pytest.raises(ValueError, match=r"goal must be \(2, 3\)"):
        ort_net.top_k(depth, v, a, g[:1], 2)
    # float64 inputs are cast, not refused
    got = ort_net.top_k(depth.astype(np.float64), v.astype(np.float64), a, g, 2)
    for x, y in zip(got, ort_net.top_k(depth, v, a, g, 2)):
        np.testing.assert_array_equal(x, y)


def test_a_file_that_is_not_a_planner_graph_is_refused(tmp_path):
    with pytest.raises(ValueError, match="not a loadable ONNX graph"):
        OrtNetwork(b"not an onnx file")
    with pytest.raises(ValueError, match="not a loadable ONNX graph"):
        OrtNetwork(tmp_path / "missing.onnx")
    import onnx
    from onnx import TensorProto, helper

    node = helper.make_node("Relu", ["x"], ["y"])
    graph = helper.make_graph([node], "g", [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])],
                              [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])])
    foreign = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    with pytest.raises(ValueError, match="not an e2eplan planner graph"):
        OrtNetwork(foreign.SerializeToString())
    path = tmp_path / "foreign.onnx"
    onnx.save(foreign, path)
    with pytest.raises(ValueError, match="foreign.onnx: not an e2eplan planner graph"):
        OrtNetwork(path)


def test_export_to_a_path_and_a_buffer_is_the_same_graph_and_leaves_the_network_alone(tmp_path):
    net = random_net(4).train()
    buf = io.BytesIO()
    export_onnx(net, buf)
    export_onnx(net, tmp_path / "m.onnx")
    assert net.training  # the export put it in eval mode only while tracing
    assert buf.getvalue() == (tmp_path / "m.onnx").read_bytes()
    ort_net = OrtNetwork(tmp_path / "m.onnx")
    assert ort_net.arch == ARCH and ort_net.allowed == ARCH.k


def test_ort_network_exports_each_distinct_weights_once_and_sees_changed_weights(monkeypatch):
    import e2eplan.model.onnx as mod

    calls = []
    real = mod.export_bytes
    monkeypatch.setattr(mod, "export_bytes", lambda net: calls.append(1) or real(net))
    net = random_net(7)
    x = inputs(1, seed=1)
    a, b = ort_network(net), ort_network(random_net(7))  # the same weights: one export
    assert len(calls) == 1
    np.testing.assert_array_equal(a.run(*x, 2)[3], b.run(*x, 2)[3])
    with torch.no_grad():
        net.primitive_head.mlp[-1].bias.add_(1.0)
    c = ort_network(net)
    assert len(calls) == 2
    np.testing.assert_allclose(c.run(*x, 2)[3], torch_outputs(net, *x, 2)[3], rtol=0, atol=1e-5)
    assert np.abs(c.run(*x, 2)[3] - a.run(*x, 2)[3]).max() > 0.5


def test_session_options_are_one_thread_sequential_all_optimisations(graphs):
    import onnxruntime as ort

    from e2eplan.model.onnx import session_options

    so = session_options()
    assert so.intra_op_num_threads == 1 and so.inter_op_num_threads == 1
    assert so.execution_mode == ort.ExecutionMode.ORT_SEQUENTIAL
    assert so.graph_optimization_level == ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    with pytest.raises(ValueError, match="optimization must be one of"):
        session_options(optimization="max")
    with pytest.raises(ValueError, match="threads"):
        session_options(threads=0)
    # every optimisation level gives the same outputs
    net, _ = graphs["all"]
    data = export_bytes(net)
    x = inputs(2, seed=9)
    ref = OrtNetwork(data, optimization="disable").run(*x, 3)
    for level in ("basic", "extended", "all"):
        got = OrtNetwork(data, optimization=level).run(*x, 3)
        np.testing.assert_array_equal(got[0], ref[0])
        for g, r in zip(got[1:], ref[1:]):
            np.testing.assert_allclose(g, r, rtol=0, atol=1e-5)


def test_the_export_check_refuses_a_graph_of_other_weights(tmp_path):
    from e2eplan.model.onnx import check_export, write_onnx

    net, other = random_net(11), random_net(12)
    assert check_export(net, export_bytes(net)) < 1e-5
    with pytest.raises(ValueError, match="differ|ranks"):
        check_export(net, export_bytes(other))
    assert write_onnx(net, tmp_path / "m.onnx") < 1e-5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.onnx"]


def test_a_failed_export_leaves_the_old_output_and_no_temporary(tmp_path, monkeypatch):
    import e2eplan.model.onnx as mod

    out = tmp_path / "m.onnx"
    out.write_bytes(b"old graph")

    def fail(net, graph, **kw):
        raise ValueError("the ONNX graph's outputs differ")

    monkeypatch.setattr(mod, "check_export", fail)
    with pytest.raises(ValueError, match="differ"):
        mod.write_onnx(random_net(11), out)
    assert out.read_bytes() == b"old graph" and sorted(p.name for p in tmp_path.iterdir()) == ["m.onnx"]
