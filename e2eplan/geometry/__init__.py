"""Obstacles, exact signed distances, box tests and ray casts (numpy, and torch for losses).

numpy API (float64): :func:`signed_distance`, :func:`signed_distance_and_grad`, the per-kind
``sd_*`` functions, :func:`boxes_intersect`, :func:`box_clearance`, :func:`ray_cast`,
:func:`occupancy_grid`. torch API (``e2eplan.geometry.sdf_torch``, imported on first use):
:func:`signed_distance_torch`, :func:`signed_distance_torch_batched`, :func:`pad_worlds`.
"""

from e2eplan.geometry.boxes import (
    BOX_TOL,
    box_circle_lower_bound,
    box_clearance,
    box_distance_bounds,
    box_distance_columns,
    boxes_intersect,
    point_box_distance,
)
from e2eplan.geometry.checks import GeometryError
from e2eplan.geometry.occupancy import occupancy_grid
from e2eplan.geometry.rays import RAY_TOL, ray_cast, ray_cast_reference
from e2eplan.geometry.sdf import (
    CEILING_ID,
    GROUND_ID,
    NONE_ID,
    SdfIndex,
    build_sdf_index,
    sd_ceiling,
    sd_columns,
    sd_ground,
    sd_obstacles,
    sd_rings,
    signed_distance,
    signed_distance_and_grad,
    signed_distance_nearest,
    signed_distance_reference,
)
from e2eplan.geometry.world import World, ring_frames

_TORCH_NAMES = ("signed_distance_torch", "signed_distance_torch_batched", "pad_worlds")


def __getattr__(name: str):
    # torch is heavy to import; load the torch half only when one of its names is asked for.
    if name in _TORCH_NAMES:
        from e2eplan.geometry import sdf_torch

        return getattr(sdf_torch, name)
    raise AttributeError(f"module 'e2eplan.geometry' has no attribute {name!r}")


__all__ = [
    "BOX_TOL", "CEILING_ID", "GROUND_ID", "NONE_ID", "RAY_TOL", "GeometryError", "SdfIndex",
    "World", "box_circle_lower_bound", "box_clearance", "box_distance_bounds",
    "box_distance_columns", "boxes_intersect", "build_sdf_index", "occupancy_grid",
    "point_box_distance", "ray_cast", "ray_cast_reference", "ring_frames", "sd_ceiling",
    "sd_columns", "sd_ground", "sd_obstacles", "sd_rings", "signed_distance", "signed_distance_and_grad",
    "signed_distance_nearest", "signed_distance_reference", *_TORCH_NAMES,
]
