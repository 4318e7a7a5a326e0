"""The signed-distance formulas, written over the array namespace :class:`~e2eplan.ops.Ops`.

Each formula takes arrays that support arithmetic plus an :class:`~e2eplan.ops.Ops` namespace
that supplies the few functions whose names differ between numpy and torch: the numpy distances
(``sdf.py``) and the torch ones (``sdf_torch.py``) share them; the compiled numba kernels repeat
them in scalar form and are tested equal. ``Ops``, ``NUMPY_OPS``, ``torch_ops`` and ``ops_of``
live in :mod:`e2eplan.ops` (re-exported here).
"""

from __future__ import annotations

from e2eplan.ops import NUMPY_OPS, Ops, ops_of, torch_ops

__all__ = ["Ops", "NUMPY_OPS", "torch_ops", "ops_of", "column_sd", "ring_local", "torus_sd"]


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
