"""The signed-distance formulas, written once for numpy and torch alike.

Each function takes arrays that support arithmetic plus an :class:`Ops` namespace that
supplies the few elementwise functions whose names differ between the libraries. The numpy
reference (``sdf.py``), the torch losses (``sdf_torch.py``) and the tests all go through these;
the compiled numba kernel (``_kernels.py``) repeats them in scalar form and is tested equal.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np


@dataclass(frozen=True)
class Ops:
    """Elementwise functions: ``sqrt`` (safe at 0 for autograd), ``relu`` = max(x, 0),
    ``maximum`` of two arrays, ``abs``."""

    sqrt: Callable[[Any], Any]
    relu: Callable[[Any], Any]
    maximum: Callable[[Any, Any], Any]
    abs: Callable[[Any], Any]


NUMPY_OPS = Ops(
    sqrt=np.sqrt,
    relu=lambda x: np.maximum(x, 0.0),
    maximum=np.maximum,
    abs=np.abs,
)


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
