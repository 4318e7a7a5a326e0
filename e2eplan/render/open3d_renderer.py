"""Open3D depth renderer: ray casting (Embree, ``RaycastingScene``) against the world's meshes.

The scene holds one triangle mesh of the whole world (:func:`e2eplan.render.meshes.world_mesh`:
columns as capped 32-gons, rings as the same tori the PyBullet renderer uses, ground and ceiling
as two-triangle rectangles). The rays are the camera model's own pixel rays
(:meth:`~e2eplan.render.camera.Camera.pixel_rays_world`), scaled so that their optical-axis
component is 1: Open3D's ``t_hit`` (in units of the direction's length) is then the z-depth.
"""

from __future__ import annotations

import numpy as np

from e2eplan.geometry import World
from e2eplan.render.camera import Camera, check_pose, optical_to_world
from e2eplan.render.meshes import world_mesh


class Open3DDepthRenderer:
    """Depth images of one world by ray casting (see the module docstring)."""

    def __init__(self, world: World, camera: Camera, *, threads: int = 1) -> None:
        import open3d as o3d

        self._o3d = o3d
        self.world = world
        self.camera = camera
        self.threads = int(threads)
        if self.threads < 0:
            raise ValueError(f"threads must be >= 0 (0 = all cores), got {threads}")
        mesh = world_mesh(world, camera.far)
        self._scene = o3d.t.geometry.RaycastingScene()
        if mesh.triangles.shape[0]:
            self._scene.add_triangles(
                o3d.core.Tensor(mesh.vertices.astype(np.float32)),
                o3d.core.Tensor(mesh.triangles.astype(np.uint32)),
            )
        self._rays_optical = camera.pixel_rays_optical().reshape(-1, 3)  # (H·W, 3), z = 1
        self._rays = np.empty((self._rays_optical.shape[0], 6), dtype=np.float32)

    def t_hit(self, position_world: np.ndarray, quaternion_xyzw: np.ndarray) -> np.ndarray:
        """Ray parameter (H, W) float32 of the first hit along the z = 1 pixel rays (inf: none)."""
        pos, q = check_pose(position_world, quaternion_xyzw)
        if self._scene is None:
            raise RuntimeError("renderer is closed")
        self._rays[:, :3] = pos
        self._rays[:, 3:] = self._rays_optical @ optical_to_world(q).T
        hit = self._scene.cast_rays(self._o3d.core.Tensor.from_numpy(self._rays), nthreads=self.threads)
        return hit["t_hit"].numpy().reshape(self.camera.height, self.camera.width)

    def render(self, position_world: np.ndarray, quaternion_xyzw: np.ndarray) -> np.ndarray:
        """Depth (H, W) float32 metres in [near, far]; no return → far."""
        return self.camera.sanitize_depth(self.t_hit(position_world, quaternion_xyzw))

    def close(self) -> None:
        """Drop the scene (idempotent)."""
        self._scene = None

    def __enter__(self) -> "Open3DDepthRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
