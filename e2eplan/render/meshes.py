"""Triangle meshes of a world's obstacles, shared by both renderers (pure numpy).

Every mesh is (vertices (V, 3) float64 world, triangles (T, 3) int64) with counter-clockwise
winding seen from outside (outward normals). Curved surfaces are inscribed polygons: the mesh
lies inside the exact surface by at most r·(1 − cos(π/n)) for n segments round a circle of
radius r (3–6 mm for the defaults and the largest radii of the default worlds). Triangle counts
are kept low because TinyRenderer's cost grows with them (≈ 0.5 µs per triangle per image,
measured): columns have no bottom cap (they stand on the ground, which hides it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from e2eplan.geometry import World, ring_frames

TORUS_MAJOR_SEGMENTS = 48
"""Segments round a ring's major circle (R ≤ 1.5 m: ≤ 3.2 mm inside the true surface)."""
TORUS_MINOR_SEGMENTS = 12
"""Segments round a ring's tube (r ≤ 0.18 m: ≤ 6.1 mm inside); 1152 triangles per ring."""
CYLINDER_SEGMENTS = 32
"""Segments round a column (r ≤ 0.6 m: ≤ 2.9 mm inside the true surface); 96 triangles per column."""


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh in world coordinates."""

    vertices: np.ndarray
    """(V, 3) float64 vertex positions (world, m)."""
    triangles: np.ndarray
    """(T, 3) int64 vertex indices, counter-clockwise seen from outside."""

    @staticmethod
    def merge(meshes: list["Mesh"]) -> "Mesh":
        """One mesh holding all of ``meshes`` (indices offset)."""
        if not meshes:
            return Mesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
        offsets = np.cumsum([0] + [m.vertices.shape[0] for m in meshes[:-1]])
        return Mesh(
            np.concatenate([m.vertices for m in meshes]),
            np.concatenate([m.triangles + o for m, o in zip(meshes, offsets)]).astype(np.int64),
        )

    def normals(self) -> np.ndarray:
        """Unit normals (T, 3) of the triangles from their winding."""
        a, b, c = (self.vertices[self.triangles[:, i]] for i in range(3))
        n = np.cross(b - a, c - a)
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def _grid_triangles(n_i: int, n_j: int, *, flip: bool) -> np.ndarray:
    """Triangles of a periodic (n_i × n_j) vertex grid, vertex (i, j) at index i·n_j + j."""
    i, j = np.meshgrid(np.arange(n_i), np.arange(n_j), indexing="ij")
    i1, j1 = (i + 1) % n_i, (j + 1) % n_j
    a, b, c, d = i * n_j + j, i1 * n_j + j, i1 * n_j + j1, i * n_j + j1
    t1 = np.stack([a, b, c], -1).reshape(-1, 3)
    t2 = np.stack([a, c, d], -1).reshape(-1, 3)
    tri = np.concatenate([t1, t2])
    return tri[:, ::-1].copy() if flip else tri


def torus_mesh(
    ring: np.ndarray, n_major: int = TORUS_MAJOR_SEGMENTS, n_minor: int = TORUS_MINOR_SEGMENTS
) -> Mesh:
    """Upright torus of one ring row (6,) x, y, z, yaw, R, r (DESIGN §3) as a closed mesh.

    Vertex (i, j) = c + (R + r cos φ_j)(cos θ_i e1 + sin θ_i e2) + r sin φ_j a, with a the ring's
    axis (cos yaw, sin yaw, 0), e1 = (−sin yaw, cos yaw, 0), e2 = (0, 0, 1).
    """
    centre, axis, plane = ring_frames(np.asarray(ring, dtype=np.float64).reshape(1, 6))
    c, a, e1, e2 = centre[0], axis[0], plane[0, 0], plane[0, 1]
    R, r = float(ring[4]), float(ring[5])
    theta = 2 * np.pi * np.arange(n_major) / n_major
    phi = 2 * np.pi * np.arange(n_minor) / n_minor
    radial = np.cos(theta)[:, None] * e1 + np.sin(theta)[:, None] * e2  # (n_major, 3)
    rho = R + r * np.cos(phi)  # (n_minor,)
    verts = c + rho[None, :, None] * radial[:, None, :] + (r * np.sin(phi))[None, :, None] * a
    verts = verts.reshape(-1, 3)
    tri = _grid_triangles(n_major, n_minor, flip=False)
    # orient outward: the first triangle's normal against the direction from its tube centre
    a0, b0, c0 = verts[tri[0]]
    tube_centre = c + R * radial[0]
    if np.dot(np.cross(b0 - a0, c0 - a0), (a0 + b0 + c0) / 3 - tube_centre) < 0:
        tri = tri[:, ::-1].copy()
    return Mesh(verts, tri)


def cylinder_mesh(column: np.ndarray, n: int = CYLINDER_SEGMENTS) -> Mesh:
    """Vertical cylinder of one column row (4,) x, y, radius, height: side and top cap.

    Its base lies on the ground (z = 0), so it has no bottom cap: the mesh is open there.
    """
    x, y, radius, height = (float(v) for v in column)
    ang = 2 * np.pi * np.arange(n) / n
    ring_xy = np.stack([x + radius * np.cos(ang), y + radius * np.sin(ang)], -1)
    bottom = np.concatenate([ring_xy, np.zeros((n, 1))], 1)
    top = np.concatenate([ring_xy, np.full((n, 1), height)], 1)
    verts = np.concatenate([bottom, top, [[x, y, height]]])
    k = np.arange(n)
    k1 = (k + 1) % n
    side = np.concatenate([np.stack([k, k1, n + k1], -1), np.stack([k, n + k1, n + k], -1)])
    cap_top = np.stack([np.full(n, 2 * n), n + k, n + k1], -1)
    return Mesh(verts, np.concatenate([side, cap_top]).astype(np.int64))


def horizontal_quad(lo_xy: np.ndarray, hi_xy: np.ndarray, z: float, *, up: bool) -> Mesh:
    """Rectangle [lo_xy, hi_xy] (2,) each at height z, two triangles, normal +z (``up``) or −z."""
    (x0, y0), (x1, y1) = lo_xy, hi_xy
    verts = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], dtype=np.float64)
    tri = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64)
    return Mesh(verts, tri if up else tri[:, ::-1].copy())


def bound_planes(world: World, margin: float) -> tuple[Mesh, Mesh]:
    """Ground (z = 0, facing up) and ceiling (z = ceiling, facing down) as two-triangle rectangles.

    They extend ``margin`` beyond the world's area on every side, standing in for the exact
    geometry's infinite planes as far as a camera inside the area can see. (Thin planes rather
    than boxes: TinyRenderer rasterises every face, so a box costs three times the fill.)
    """
    W, L, ceiling = (float(v) for v in world.size)
    lo_xy, hi_xy = np.array([-margin, -margin]), np.array([W + margin, L + margin])
    return horizontal_quad(lo_xy, hi_xy, 0.0, up=True), horizontal_quad(lo_xy, hi_xy, ceiling, up=False)


def bounds_margin(world: World, far: float) -> float:
    """How far the ground and ceiling reach beyond the area: 2·far + 1 m (any ray of z-depth ≤ far
    from inside the area, up to the image corners of a ≤ 120° field of view)."""
    return 2.0 * float(far) + 1.0


def world_mesh(world: World, far: float, *, bounds: bool = True) -> Mesh:
    """All obstacles of a world (columns, rings and, with ``bounds``, ground and ceiling) as one mesh."""
    parts = [cylinder_mesh(c) for c in world.columns] + [torus_mesh(r) for r in world.rings]
    if bounds:
        parts += list(bound_planes(world, bounds_margin(world, far)))
    return Mesh.merge(parts)
