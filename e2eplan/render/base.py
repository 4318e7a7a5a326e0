"""The common renderer interface and its factory (no renderer is imported until asked for)."""

from __future__ import annotations

import enum
from typing import Protocol, runtime_checkable

import numpy as np

from e2eplan.errors import E2eplanError
from e2eplan.geometry import World
from e2eplan.render.camera import Camera, check_pose  # noqa: F401 (re-exported)


class RendererKind(str, enum.Enum):
    """Which depth renderer: parses straight from a flag or a config value (``RendererKind("open3d")``)."""

    PYBULLET = "pybullet"
    """PyBullet headless (DIRECT) TinyRenderer: the dataset's reference renderer (DESIGN §6)."""
    OPEN3D = "open3d"
    """Open3D RaycastingScene (Embree): faster, for the closed-loop benchmark."""


RENDERERS = tuple(k.value for k in RendererKind)
"""Names accepted by :func:`make_renderer`."""


@runtime_checkable
class DepthRenderer(Protocol):
    """A depth camera in one world: the scene is built once, then rendered from any pose."""

    camera: Camera
    """The camera model (intrinsics, near/far)."""
    world: World
    """The world whose obstacles are in the scene."""

    def render(self, position_world: np.ndarray, quaternion_xyzw: np.ndarray) -> np.ndarray:
        """Depth (H, W) float32 metres: z-depth along the optical axis, in [near, far], no hit → far.

        position_world (3,): the body origin (= camera centre) in the world; quaternion_xyzw (4,):
        the body attitude in the world (body x forward = optical axis).
        """
        ...

    def close(self) -> None:
        """Free the scene (idempotent)."""
        ...


def make_renderer(
    kind: str | RendererKind, world: World, camera: Camera | None = None, *, threads: int = 1
) -> DepthRenderer:
    """Build a depth renderer of ``world``: kind 'pybullet' or 'open3d'.

    threads: Open3D ray-casting threads (0 = all cores); PyBullet's TinyRenderer is single-threaded.
    The result is a context manager; call ``close()`` (or use ``with``) when done.
    """
    try:
        kind = RendererKind(kind)
    except ValueError:
        raise E2eplanError(f"unknown renderer {kind!r} (choose from {', '.join(RENDERERS)})") from None
    camera = camera or Camera()
    if kind is RendererKind.PYBULLET:
        from e2eplan.render.pybullet_renderer import PyBulletDepthRenderer

        return PyBulletDepthRenderer(world, camera)
    from e2eplan.render.open3d_renderer import Open3DDepthRenderer

    return Open3DDepthRenderer(world, camera, threads=threads)
