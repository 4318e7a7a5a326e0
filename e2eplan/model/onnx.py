"""The planner network as one ONNX graph, and its ONNX Runtime session (DESIGN §12).

Order of calls: :func:`export_onnx` (a :class:`~e2eplan.model.network.PlannerNet` → one ONNX graph,
written to a path or a buffer; ``e2eplan export`` writes one from a model file) →
:class:`OrtNetwork` (the graph's bytes or path → a one-thread ONNX Runtime session) →
:meth:`OrtNetwork.top_k` (numpy in, numpy out, the same outputs as ``PlannerNet.top_k``);
:class:`OrtMirror` keeps a session in step with a torch network (``LearnedPlanner``'s onnxruntime
backend).

The graph (opset :data:`OPSET`) has inputs ``depth`` (B, H, W) float32 metres (z-depth, NaN / inf /
≤ 0 = no return), ``velocity``, ``acceleration``, ``goal`` (B, 3) float32 planning frame and ``k``
int64 (a scalar or one element: how many primitives); outputs ``primitive`` (B, k') int64 (most
likely first), ``centers`` (B, k', Nλ, 3) m, ``half`` (B, k', Nλ) m and ``logits`` (B, K) (excluded
primitives at ``MASKED_LOGIT``), with k' = min(k, the primitives the network may choose). B and k
are dynamic. The input normalisation (inverse depth, state scaling), the primitive library and its
mask are inside the graph, built from the same modules as the torch network (one source of the
formulas); only the top-k plumbing is written here in a form the exporter can keep dynamic.
The architecture and the kept count travel in the graph's metadata (:data:`META_ARCH`,
:data:`META_ALLOWED`), so a session checks its inputs without the model file.
"""

from __future__ import annotations

import io
import json
import numbers
import os
import warnings
from typing import BinaryIO

import numpy as np

OPSET = 17
"""ONNX opset of the exported graph (TopK with a dynamic k, IsInf / IsNaN, Where)."""
INPUTS = ("depth", "velocity", "acceleration", "goal", "k")
"""Graph input names, in order."""
OUTPUTS = ("primitive", "centers", "half", "logits")
"""Graph output names, in order."""
META_ARCH = "e2eplan.architecture"
"""Metadata key: the :class:`~e2eplan.model.config.Architecture` JSON the graph was exported from."""
META_ALLOWED = "e2eplan.allowed_primitives"
"""Metadata key: how many primitives the network may choose (the mask's count, the cap on k)."""


def onnx_available() -> bool:
    """Whether both ``onnx`` (the exporter's graph edits) and ``onnxruntime`` import."""
    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


def _require(module: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise ImportError(f"the ONNX backend needs the '{module}' package: pip install 'e2eplan[onnx]' "
                          "(onnx and onnxruntime)") from None


def _graph_module(net):
    """A torch module whose trace is the ONNX graph: ``net``'s encoder and heads, top-k with a tensor k."""
    import torch
    from torch import nn

    class TopK(nn.Module):
        def __init__(self, net) -> None:
            super().__init__()
            self.net = net
            self.allowed = int(net.primitive_mask.sum())
            self.n_points = int(net.arch.n_points)

        def forward(self, depth, velocity, acceleration, goal, k):
            latent = self.net.encode(depth, velocity, acceleration, goal)  # (B, L)
            logits = self.net.logits(latent)  # (B, K)
            kk = torch.clamp(k.reshape(()), max=self.allowed)
            idx = torch.topk(logits, kk, dim=-1).indices  # (B, k')
            rows = latent.unsqueeze(1) + torch.zeros_like(idx, dtype=latent.dtype).unsqueeze(-1)  # (B, k', L)
            centers, half = self.net.corridor(rows.reshape(-1, latent.shape[1]), idx.reshape(-1))
            return (idx, centers.reshape(idx.shape[0], idx.shape[1], self.n_points, 3),
                    half.reshape(idx.shape[0], idx.shape[1], self.n_points), logits)

    return TopK(net)


def export_onnx(net, out: str | os.PathLike | BinaryIO) -> None:
    """Write ``net`` (a :class:`~e2eplan.model.network.PlannerNet`, float32) as one ONNX
    graph to ``out`` (a path, written as is, or a binary buffer); layout in the module docstring.
    Needs ``onnx`` (graph edits and metadata); the traced weights are copies, so later changes to
    ``net`` are not seen by the graph."""
    import torch

    onnx = _require("onnx")
    arch = net.arch
    module = _graph_module(net)
    B, k0 = 2, min(2, module.allowed)
    g = torch.Generator().manual_seed(0)
    example = (0.1 + 10.0 * torch.rand(B, arch.height, arch.width, generator=g), torch.zeros(B, 3), torch.zeros(B, 3),
               torch.ones(B, 3), torch.tensor([k0], dtype=torch.int64))
    device = net.primitives.device
    example = tuple(x.to(device) for x in example)
    training = net.training
    batch = {0: "B"}
    dynamic = {"depth": batch, "velocity": batch, "acceleration": batch, "goal": batch, "primitive": {0: "B", 1: "k"},
               "centers": {0: "B", 1: "k"}, "half": {0: "B", 1: "k"}, "logits": batch}
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy exporter's deprecation notice
        try:
            with torch.no_grad():
                torch.onnx.export(module.eval(), example, buf, dynamo=False, input_names=list(INPUTS), output_names=list(OUTPUTS),
                                  dynamic_axes=dynamic, opset_version=OPSET, do_constant_folding=True)
        finally:
            net.train(training)
    model = onnx.load_from_string(buf.getvalue())
    onnx.checker.check_model(model)
    for inp in model.graph.input:
        if inp.name == "k":  # any shape with one element: a scalar or (1,)
            inp.type.tensor_type.ClearField("shape")
    model.doc_string = "e2eplan planner network: depth + state + goal -> top-k primitives and their cube corridors"
    for key, value in ((META_ARCH, json.dumps(arch.to_dict(), sort_keys=True)), (META_ALLOWED, str(module.allowed))):
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    data = model.SerializeToString()
    if isinstance(out, (str, os.PathLike)):
        with open(out, "wb") as f:
            f.write(data)
    else:
        out.write(data)


def check_export(net, graph: bytes | str | os.PathLike, *, batch: int = 2, tol: float = 1e-4) -> float:
    """Run ``graph`` in ONNX Runtime against ``net`` on seeded random inputs (depth with NaN, ±inf,
    zero and negative pixels; k = 1, 3 and the allowed count) → the largest difference of logits,
    centres and half sides, each |ort − torch| / max(1, |torch|). The primitives ONNX Runtime ranks
    must be the torch network's top k up to that tolerance (a near-tie may swap), and their
    corridors the torch corridors of the same primitives; ValueError otherwise or beyond ``tol``."""
    import torch

    ort_net = OrtNetwork(graph)
    arch = net.arch
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.05, 1.2 * arch.norm.far, (batch, arch.height, arch.width)).astype(np.float32)
    flat = depth.reshape(-1)
    for j, value in enumerate((np.nan, np.inf, -np.inf, 0.0, -1.0)):
        flat[j::97] = value
    state = [rng.normal(0.0, scale, (batch, 3)).astype(np.float32) for scale in (arch.norm.velocity, arch.norm.acceleration, arch.norm.horizon)]
    device = net.primitives.device

    def diff(got, want) -> float:
        return float(np.max(np.abs(got - want) / np.maximum(1.0, np.abs(want)))) if want.size else 0.0

    worst = 0.0
    for k in sorted({1, min(3, ort_net.allowed), ort_net.allowed}):
        idx, centers, half, logits = ort_net.run(depth, *state, k)
        with torch.no_grad():
            x = [torch.from_numpy(a).to(device) for a in (depth, *state)]
            latent = net.encode(*x)
            t_logits = net.logits(latent)
            ranked = t_logits.topk(k, dim=-1).values.cpu().numpy()
            chosen = torch.from_numpy(idx).to(device)
            t_centers, t_half = net.corridor(latent.repeat_interleave(k, 0), chosen.reshape(-1))
        t_logits = t_logits.cpu().numpy()
        if idx.shape != (batch, k) or diff(np.take_along_axis(t_logits, idx, 1), ranked) > tol:
            raise ValueError(f"the ONNX graph ranks the primitives differently from the network (k = {k})")
        worst = max(worst, diff(logits, t_logits), diff(centers, t_centers.cpu().numpy().reshape(centers.shape)),
                    diff(half, t_half.cpu().numpy().reshape(half.shape)))
    if not worst <= tol:
        raise ValueError(f"the ONNX graph's outputs differ from the network's by {worst:.3g} (> {tol:g})")
    return worst


def write_onnx(net, path: str | os.PathLike) -> float:
    """Export ``net`` to ``path`` atomically (a temporary ``.<name>.tmp-<pid>`` beside it, checked by
    :func:`check_export`, then renamed; those of dead processes removed first) → the check's
    largest difference from the torch network."""
    from pathlib import Path

    from e2eplan.artifacts import remove_stale_temporaries

    path = Path(path)
    remove_stale_temporaries(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        export_onnx(net, tmp)
        worst = check_export(net, tmp)
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass
        raise
    return worst


def export_bytes(net) -> bytes:
    """:func:`export_onnx` into memory → the graph's bytes."""
    buf = io.BytesIO()
    export_onnx(net, buf)
    return buf.getvalue()


_GRAPHS: dict[str, bytes] = {}
"""Exported graphs by :func:`_fingerprint` (the last few), so planners built on one network export it once."""
_GRAPHS_KEPT = 4


def _fingerprint(net) -> str:
    """sha256 of a network's architecture and state dict (names, dtypes, shapes, bytes)."""
    import hashlib

    h = hashlib.sha256(json.dumps(net.arch.to_dict(), sort_keys=True).encode())
    for name, t in sorted(net.state_dict().items()):
        a = np.ascontiguousarray(t.detach().cpu().numpy())
        h.update(f"{name}:{a.dtype}:{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def ort_network(net, **options) -> "OrtNetwork":
    """A new :class:`OrtNetwork` session on ``net`` as it is now (its graph exported in memory, once
    per distinct weights: the last few graphs are kept by a hash of the state dict); ``options``
    as :class:`OrtNetwork`'s."""
    key = _fingerprint(net)
    data = _GRAPHS.get(key)
    if data is None:
        data = export_bytes(net)
        while len(_GRAPHS) >= _GRAPHS_KEPT:
            _GRAPHS.pop(next(iter(_GRAPHS)))
        _GRAPHS[key] = data
    return OrtNetwork(data, **options)


class OrtMirror:
    """An ONNX Runtime session that follows a torch network: :meth:`top_k` runs ``net``'s graph,
    exported again (:func:`ort_network`) whenever ``net`` is another object than last time or one
    of its tensors changed since (in place, or its storage replaced: each parameter's and buffer's
    storage and version counter, a 5 µs look). So a planner whose network is trained on, loaded
    into or swapped never plans with stale weights."""

    def __init__(self, net, **options) -> None:
        self.options = options
        self._sync(net)

    def _state(self, tensors) -> list[tuple[int, int]]:
        return [(t.data_ptr(), t._version) for t in tensors]

    def _sync(self, net) -> None:
        self.session = ort_network(net, **self.options)
        self._net = net
        self._tensors = [*net.parameters(), *net.buffers()]
        self._seen = self._state(self._tensors)

    def top_k(self, net, depth, velocity, acceleration, goal, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`OrtNetwork.top_k` of ``net`` as it is now."""
        if net is not self._net or self._state(self._tensors) != self._seen:
            self._sync(net)
        return self.session.top_k(depth, velocity, acceleration, goal, k)


def session_options(*, threads: int = 1, optimization: str = "all"):
    """ONNX Runtime session options of the planner: ``threads`` intra-op threads, one inter-op
    thread, sequential execution, graph optimisations ``optimization`` (disable, basic, extended,
    all)."""
    ort = _require("onnxruntime")
    levels = {"disable": ort.GraphOptimizationLevel.ORT_DISABLE_ALL, "basic": ort.GraphOptimizationLevel.ORT_ENABLE_BASIC,
              "extended": ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED, "all": ort.GraphOptimizationLevel.ORT_ENABLE_ALL}
    if optimization not in levels:
        raise ValueError(f"optimization must be one of {', '.join(levels)}, got {optimization!r}")
    if isinstance(threads, bool) or not isinstance(threads, numbers.Integral) or threads < 1:
        raise ValueError(f"threads must be an integer >= 1, got {threads!r}")
    so = ort.SessionOptions()
    so.intra_op_num_threads = int(threads)
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = levels[optimization]
    so.log_severity_level = 3  # errors only: no warnings on stderr
    return so


class OrtNetwork:
    """An exported planner graph in an ONNX Runtime session (CPU, one thread by default).

    ``model``: the graph's bytes or a path to a ``.onnx`` file from :func:`export_onnx`; a file
    that is not one (not ONNX, or without the e2eplan metadata) raises ValueError.
    """

    def __init__(self, model: bytes | str | os.PathLike, *, threads: int = 1, optimization: str = "all") -> None:
        ort = _require("onnxruntime")
        from e2eplan.model.config import Architecture

        so = session_options(threads=threads, optimization=optimization)
        src = model if isinstance(model, (bytes, bytearray)) else os.fspath(model)
        where = "the ONNX graph" if isinstance(src, (bytes, bytearray)) else src
        try:
            self.session = ort.InferenceSession(bytes(src) if isinstance(src, bytearray) else src, so, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime's own types (InvalidProtobuf, NoSuchFile, Fail)
            raise ValueError(f"{where}: not a loadable ONNX graph ({' '.join(str(exc).split())[:200]})") from None
        meta = self.session.get_modelmeta().custom_metadata_map
        names = [i.name for i in self.session.get_inputs()], [o.name for o in self.session.get_outputs()]
        if META_ARCH not in meta or META_ALLOWED not in meta or names != (list(INPUTS), list(OUTPUTS)):
            raise ValueError(f"{where}: not an e2eplan planner graph (export one with `e2eplan export`)")
        self.arch = Architecture.from_dict(json.loads(meta[META_ARCH]))
        self.allowed = int(meta[META_ALLOWED])
        self._k = np.ones(1, np.int64)

    def run(self, depth, velocity, acceleration, goal, k: int, outputs: tuple[str, ...] = OUTPUTS) -> list[np.ndarray]:
        """depth (B, H, W) metres, velocity / acceleration / goal (B, 3) planning frame, k ≥ 1 →
        the named graph outputs (default all: primitive (B, k'), centers (B, k', Nλ, 3),
        half (B, k', Nλ), logits (B, K)), k' = min(k, allowed primitives). Inputs are cast to
        float32 (no copy when they already are, C-contiguous); wrong shapes raise ValueError."""
        if isinstance(k, bool) or not isinstance(k, numbers.Integral) or k < 1:
            raise ValueError(f"k must be an integer >= 1, got {k!r}")
        d = np.ascontiguousarray(depth, dtype=np.float32)
        if d.ndim != 3 or d.shape[1:] != (self.arch.height, self.arch.width):
            raise ValueError(f"depth must be (B, {self.arch.height}, {self.arch.width}), got {d.shape}")
        feeds = {"depth": d}
        for name, x in (("velocity", velocity), ("acceleration", acceleration), ("goal", goal)):
            x = np.ascontiguousarray(x, dtype=np.float32)
            if x.shape != (d.shape[0], 3):
                raise ValueError(f"{name} must be ({d.shape[0]}, 3), got {x.shape}")
            feeds[name] = x
        self._k[0] = k
        feeds["k"] = self._k
        return self.session.run(list(outputs), feeds)

    def top_k(self, depth, velocity, acceleration, goal, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """As ``PlannerNet.top_k``, in numpy: → primitive (B, k') int64, centres (B, k', Nλ, 3),
        half (B, k', Nλ) float32, k' = min(k, allowed primitives)."""
        idx, centers, half = self.run(depth, velocity, acceleration, goal, k, OUTPUTS[:3])
        return idx, centers, half
