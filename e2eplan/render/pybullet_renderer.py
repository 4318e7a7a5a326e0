"""PyBullet depth renderer: headless DIRECT client, TinyRenderer, no shadows, no segmentation.

The scene is built once per world from collision-free visual shapes: columns and rings as
triangle meshes (GEOM_MESH from :func:`e2eplan.render.meshes.cylinder_mesh` and
:func:`~e2eplan.render.meshes.torus_mesh`, the same tessellation the Open3D renderer uses),
ground and ceiling as two-triangle rectangles (GEOM_MESH). Columns are not GEOM_CYLINDER: measured,
TinyRenderer draws that as a coarse polygon whose faces lie up to 5.6 % of the radius inside the
true surface (3.4 cm at r = 0.6 m), against 0.5 % for the 32-gon mesh. Each renderer owns its own physics client, so several can live in one
process.

Measured facts of TinyRenderer (DESIGN §6), corrected here:

- it samples pixel column u at (u − W/2)/fx and row v at (v + 1 − H/2)/fy, half a pixel off the
  convention of DESIGN §2 in opposite directions on the two axes; the projection matrix is built
  with the principal point shifted to (cx − ½, cy + ½) so that it samples the pixel centres;
- it clears the depth buffer to 1 − 2⁻²⁴ (for a 0.1 m near plane; the value it reports for an
  empty pixel is rounded through the projection and reads 1.0 for a 0.05 m near plane), and it
  draws triangles beyond the far plane at 1.0: every buffer value ≥ 1 − 2⁻²⁴ is "no return".

The depth buffer is linearised with the render near/far planes: z = f·n / (f − d·(f − n)).
The render near plane is ``NEAR_FACTOR``·camera.near, so that a surface between it and the
camera's near is reported as near instead of vanishing; the far plane is camera.far.
"""

from __future__ import annotations

import numpy as np

from e2eplan.geometry import World
from e2eplan.render.camera import Camera, check_pose, optical_to_world
from e2eplan.render.meshes import bound_planes, bounds_margin, cylinder_mesh, torus_mesh

CLEAR_DEPTH = np.float32(1.0 - 2.0**-24)
"""TinyRenderer's depth-buffer clear value: buffer values at or above it are no return."""
NEAR_FACTOR = 0.5
"""Render near plane as a fraction of the camera's near."""
VISIBLE = [1.0, 1.0, 1.0, 1.0]
"""RGBA of a drawn body."""
HIDDEN = [1.0, 1.0, 1.0, 0.0]
"""RGBA of a culled body: TinyRenderer skips fully transparent shapes."""
CULL_MARGIN = 0.05
"""Added to every bounding-sphere radius (m) by the frustum culling."""
GL_FROM_OPTICAL = np.diag([1.0, -1.0, -1.0])
"""OpenGL eye axes (x right, y up, z backwards) in optical coordinates (x right, y down, z forward)."""


def projection_matrix(camera: Camera, near: float, far: float) -> np.ndarray:
    """OpenGL projection (4, 4) for the camera, with TinyRenderer's half-pixel offsets corrected.

    NDC x = 2·u_c/W − 1 and NDC y = 1 − 2·v_c/H for continuous pixel coordinates (u_c, v_c) of
    the principal point (cx − ½, cy + ½) (see the module docstring).
    """
    W, H = camera.width, camera.height
    cx, cy = camera.cx - 0.5, camera.cy + 0.5
    n, f = float(near), float(far)
    return np.array(
        [
            [2 * camera.fx / W, 0.0, 1.0 - 2 * cx / W, 0.0],
            [0.0, 2 * camera.fy / H, 2 * cy / H - 1.0, 0.0],
            [0.0, 0.0, -(f + n) / (f - n), -2 * f * n / (f - n)],
            [0.0, 0.0, -1.0, 0.0],
        ]
    )


def view_matrix(position_world: np.ndarray, quaternion_xyzw: np.ndarray) -> np.ndarray:
    """OpenGL view matrix (4, 4): world → eye for the camera at the body pose."""
    R_world_gl = optical_to_world(quaternion_xyzw) @ GL_FROM_OPTICAL
    V = np.eye(4)
    V[:3, :3] = R_world_gl.T
    V[:3, 3] = -R_world_gl.T @ np.asarray(position_world, dtype=np.float64)
    return V


def linearise_depth(buffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """Depth buffer values (H, W) in [0, 1] → z-depth (H, W) float64 metres; no return → +inf."""
    d = np.asarray(buffer, dtype=np.float64)
    z = far * near / np.maximum(far - d * (far - near), 1e-12)
    return np.where(np.asarray(buffer) >= CLEAR_DEPTH, np.inf, z)


def import_pybullet():
    """Import pybullet without its "pybullet build time" banner on stderr (printed by C code)."""
    import sys

    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    import os

    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    return pybullet


class PyBulletDepthRenderer:
    """Depth images of one world from PyBullet's TinyRenderer (see the module docstring)."""

    def __init__(self, world: World, camera: Camera, *, cull: bool = True) -> None:
        p = import_pybullet()
        self._p = p
        self.world = world
        self.camera = camera
        self.cull = bool(cull)
        self._near = NEAR_FACTOR * camera.near
        self._far = camera.far
        self._proj = tuple(projection_matrix(camera, self._near, self._far).T.reshape(-1))
        self._cid = p.connect(p.DIRECT)
        try:
            self._build()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ scene

    def _body(self, visual: int, position=(0.0, 0.0, 0.0), orientation=(0.0, 0.0, 0.0, 1.0)) -> int:
        p = self._p
        return p.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=-1,
            baseVisualShapeIndex=visual,
            basePosition=list(position),
            baseOrientation=list(orientation),
            physicsClientId=self._cid,
        )

    def _build(self) -> None:
        p, cid = self._p, self._cid
        obstacles = [cylinder_mesh(c) for c in self.world.columns] + [torus_mesh(r) for r in self.world.rings]
        planes = list(bound_planes(self.world, bounds_margin(self.world, self.camera.far)))
        bodies, centres, radii = [], [], []
        for k, mesh in enumerate(obstacles + planes):
            centre = mesh.vertices.mean(axis=0)
            vs = p.createVisualShape(
                p.GEOM_MESH,
                vertices=(mesh.vertices - centre).tolist(),
                indices=mesh.triangles.reshape(-1).astype(int).tolist(),
                rgbaColor=VISIBLE,
                physicsClientId=cid,
            )
            body = self._body(vs, tuple(centre))
            if k < len(obstacles):  # ground and ceiling are always drawn
                bodies.append(body)
                centres.append(centre)
                radii.append(np.linalg.norm(mesh.vertices - centre, axis=1).max())
        self._cull_bodies = np.asarray(bodies, dtype=int)
        self._cull_centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
        self._cull_radii = np.asarray(radii, dtype=np.float64) + CULL_MARGIN
        self._shown = np.ones(len(bodies), dtype=bool)

    def _cull(self, position_world: np.ndarray, quaternion_xyzw: np.ndarray) -> None:
        """Hide the obstacles whose bounding sphere lies wholly outside the view frustum.

        TinyRenderer's cost grows with the triangles it is given; a hidden (alpha 0) body is
        skipped. The test is conservative (bounding spheres, a margin), so the image is the same.
        """
        if not self.cull or self._cull_bodies.size == 0:
            return
        R = optical_to_world(quaternion_xyzw)
        c = (self._cull_centres - position_world) @ R  # optical coordinates (K, 3)
        r = self._cull_radii
        cam = self.camera
        ah = np.arctan((cam.width / 2.0) / cam.fx)
        av = np.arctan((cam.height / 2.0) / cam.fy)
        x, y, z = c[:, 0], c[:, 1], c[:, 2]
        outside = (
            (z < self._near - r)
            | (z > self._far + r)
            | (x * np.cos(ah) - z * np.sin(ah) > r)
            | (-x * np.cos(ah) - z * np.sin(ah) > r)
            | (y * np.cos(av) - z * np.sin(av) > r)
            | (-y * np.cos(av) - z * np.sin(av) > r)
        )
        show = ~outside
        for k in np.flatnonzero(show != self._shown):
            self._p.changeVisualShape(
                int(self._cull_bodies[k]), -1, rgbaColor=VISIBLE if show[k] else HIDDEN, physicsClientId=self._cid
            )
        self._shown = show

    # ------------------------------------------------------------------ rendering

    def depth_buffer(self, position_world: np.ndarray, quaternion_xyzw: np.ndarray) -> np.ndarray:
        """TinyRenderer's raw depth buffer (H, W) float32 in [0, 1] for the pose."""
        p = self._p
        pos, q = check_pose(position_world, quaternion_xyzw)
        self._cull(pos, q)
        view = tuple(view_matrix(pos, q).T.reshape(-1))
        _, _, _, depth, _ = p.getCameraImage(
            self.camera.width,
            self.camera.height,
            viewMatrix=view,
            projectionMatrix=self._proj,
            shadow=0,
            renderer=p.ER_TINY_RENDERER,
            flags=p.ER_NO_SEGMENTATION_MASK,
            physicsClientId=self._cid,
        )
        return np.asarray(depth, dtype=np.float32).reshape(self.camera.height, self.camera.width)

    def render(self, position_world: np.ndarray, quaternion_xyzw: np.ndarray) -> np.ndarray:
        """Depth (H, W) float32 metres in [near, far]; no return → far."""
        z = linearise_depth(self.depth_buffer(position_world, quaternion_xyzw), self._near, self._far)
        return self.camera.sanitize_depth(z)

    def close(self) -> None:
        """Disconnect the physics client (idempotent)."""
        cid, self._cid = getattr(self, "_cid", None), None
        if cid is not None:
            try:
                self._p.disconnect(physicsClientId=cid)
            except Exception:  # already gone (interpreter shutdown)
                pass

    def __enter__(self) -> "PyBulletDepthRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        self.close()
