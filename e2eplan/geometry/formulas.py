"""The array-library namespace :class:`Ops` and the signed-distance formulas written over it.

Each formula takes arrays that support arithmetic plus an :class:`Ops` namespace that supplies
the few functions whose names differ between numpy and torch. This is the one ``Ops`` type of
the package (the lowest layer that uses it): the signed distances here (numpy ``sdf.py``, torch
``sdf_torch.py``), the time map (:mod:`e2eplan.traj.timemap`), the corridor penalties, the
dense check and the objective (:mod:`e2eplan.opt.penalties`, :mod:`e2eplan.opt.dense`,
:mod:`e2eplan.opt.objective`) all go through it; the compiled numba kernels repeat the formulas
in scalar form and are tested equal.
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


def column_sd(dx, dy, z, radius, height, ops: Ops):
    """Exact signed distance to a vertical capped cylinder (negative inside).

    dx, dy: offsets of the point from the axis (world x, y); z: world height of the point;
    the solid is {rho <= radius, 0 <= z <= height}. All arguments broadcast.
    """
    rho = ops.sqrt(dx * dx + dy * dy)
    d_r = rho - radius
    half = 0.5 * height
    d_z = ops.abs(z - half) - half
    inside = -ops.relu(-ops.maximum(d_r, d_z))
    er, ez = ops.relu(d_r), ops.relu(d_z)
    return inside + ops.sqrt(er * er + ez * ez)


def ring_local(qx, qy, qz, cos_yaw, sin_yaw):
    """Ring-frame coordinates of the offset q = p - centre: (a, u, v) with a along the axis
    (cos yaw, sin yaw, 0), u along e1 = (-sin yaw, cos yaw, 0) and v along e2 = (0, 0, 1)."""
    a = cos_yaw * qx + sin_yaw * qy
    u = cos_yaw * qy - sin_yaw * qx
    return a, u, qz


def torus_sd(a, u, v, major, minor, ops: Ops):
    """Exact signed distance to a solid torus from ring-frame coordinates (``ring_local``):
    distance to the tube-centre circle of radius ``major`` in the (u, v) plane, minus ``minor``."""
    s = ops.sqrt(u * u + v * v) - major
    return ops.sqrt(s * s + a * a) - minor
