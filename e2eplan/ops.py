"""The array-library namespace :class:`Ops`: the few functions whose names differ between numpy
and torch, so that one formula serves both.

This is the one ``Ops`` type of the package, in its lowest layer (it needs nothing of the
package): the signed distances (:mod:`e2eplan.geometry.formulas`), the time map
(:mod:`e2eplan.traj.timemap`), the corridor penalties, the dense check and the objective
(:mod:`e2eplan.opt.penalties`, :mod:`e2eplan.opt.dense`, :mod:`e2eplan.opt.objective`) all go
through it; the compiled numba kernels repeat the formulas in scalar form and are tested equal.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np


@dataclass(frozen=True)
class Ops:
    """Array functions whose names differ between numpy and torch: ``sqrt``, ``relu`` =
    max(x, 0), ``maximum`` of two arrays, ``abs``, ``clip(x, lo, hi)`` (either bound may be
    None), ``stack(list, axis)``, ``cat(list, axis)``, ``where(cond, a, b)`` (a or b may be a
    float), ``amax(x, axis)``, ``broadcast_to(x, shape)``; ``const(a, like)``: the numpy array
    a as an array of like's kind (dtype, device; integer and bool arrays keep their kind)."""

    sqrt: Callable[[Any], Any]
    relu: Callable[[Any], Any]
    maximum: Callable[[Any, Any], Any]
    abs: Callable[[Any], Any]
    clip: Callable[[Any, Any, Any], Any]
    stack: Callable[[list, int], Any]
    cat: Callable[[list, int], Any]
    where: Callable[[Any, Any, Any], Any]
    amax: Callable[[Any, int], Any]
    broadcast_to: Callable[[Any, tuple], Any]
    const: Callable[[Any, Any], Any]


NUMPY_OPS = Ops(
    sqrt=np.sqrt,
    relu=lambda x: np.maximum(x, 0.0),
    maximum=np.maximum,
    abs=np.abs,
    clip=np.clip,
    stack=np.stack,
    cat=np.concatenate,
    where=np.where,
    amax=lambda x, axis: np.max(x, axis=axis),
    broadcast_to=np.broadcast_to,
    const=lambda a, like: np.asarray(a),
)

_TORCH_OPS: list = []


def torch_ops() -> Ops:
    """The torch :class:`Ops` (plain ``torch.sqrt``; built once, importing torch only when
    first asked for). ``sdf_torch.TORCH_OPS`` is this with a square root safe at 0."""
    if _TORCH_OPS:
        return _TORCH_OPS[0]
    import torch

    def const(a, like):
        a = np.asarray(a)
        dtype = torch.int64 if a.dtype.kind in "iu" else (torch.bool if a.dtype == bool
                                                          else like.dtype)
        return torch.as_tensor(a, dtype=dtype, device=like.device)

    def where(cond, a, b):
        like = a if torch.is_tensor(a) else b
        as_t = lambda v: v if torch.is_tensor(v) else torch.as_tensor(  # noqa: E731
            v, dtype=like.dtype, device=like.device)
        return torch.where(cond, as_t(a), as_t(b))

    _TORCH_OPS.append(Ops(sqrt=torch.sqrt, relu=torch.relu, maximum=torch.maximum,
                          abs=torch.abs, clip=torch.clamp, stack=torch.stack, cat=torch.cat,
                          where=where, amax=lambda x, axis: torch.amax(x, dim=axis),
                          broadcast_to=torch.broadcast_to, const=const))
    return _TORCH_OPS[0]


def ops_of(x) -> Ops:
    """The :class:`Ops` of an array's library: :func:`torch_ops` for a torch tensor, else
    :data:`NUMPY_OPS` (torch is not imported to find out)."""
    torch = sys.modules.get("torch")
    if torch is not None and isinstance(x, torch.Tensor):
        return torch_ops()
    return NUMPY_OPS
