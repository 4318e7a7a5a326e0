"""The shared tessellation: vertices on the exact surfaces, outward winding, closed meshes."""

from __future__ import annotations

import numpy as np
import pytest

from e2eplan.geometry import World, sd_columns, sd_rings
from e2eplan.render.meshes import Mesh, bound_planes, cylinder_mesh, torus_mesh, world_mesh


def edges_paired(mesh: Mesh, open_edges: int = 0) -> bool:
    """Consistently wound: every directed edge appears once and, but for ``open_edges`` border
    edges, its reverse once (closed when ``open_edges`` is 0)."""
    e = np.concatenate([mesh.triangles[:, [0, 1]], mesh.triangles[:, [1, 2]], mesh.triangles[:, [2, 0]]])
    fwd = {tuple(x) for x in e.tolist()}
    return len(fwd) == len(e) and sum((b, a) not in fwd for a, b in fwd) == open_edges


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_torus_vertices_on_surface_and_outward(yaw):
    ring = np.array([3.0, -2.0, 2.5, yaw, 1.2, 0.15])
    mesh = torus_mesh(ring)
    np.testing.assert_allclose(sd_rings(ring[None], mesh.vertices)[:, 0], 0.0, atol=1e-9)
    assert edges_paired(mesh)
    centroid = mesh.vertices[mesh.triangles].mean(axis=1)
    step = centroid + 1e-3 * mesh.normals()
    # a small step along the normal leaves the tube (outward), the centroid itself is inside (inscribed)
    assert np.all(sd_rings(ring[None], step)[:, 0] > sd_rings(ring[None], centroid)[:, 0])
    assert np.all(sd_rings(ring[None], centroid)[:, 0] < 1e-12)


def test_cylinder_vertices_on_surface_and_outward():
    col = np.array([4.0, 5.0, 0.6, 3.0])
    mesh = cylinder_mesh(col)
    assert np.abs(sd_columns(col[None], mesh.vertices)[:, 0]).max() < 1e-9
    assert edges_paired(mesh, open_edges=32)  # open at the base only
    assert mesh.vertices[:, 2].min() == 0.0 and mesh.triangles.shape == (96, 3)
    centroid = mesh.vertices[mesh.triangles].mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", mesh.normals(), centroid - [4.0, 5.0, 1.5]) > 0)


def test_ground_and_ceiling_planes_face_the_inside():
    world = World(columns=np.zeros((0, 4)), rings=np.zeros((0, 6)), size=[30, 20, 6])
    ground, ceiling = bound_planes(world, margin=5.0)
    assert np.all(ground.vertices[:, 2] == 0.0) and np.all(ceiling.vertices[:, 2] == 6.0)
    np.testing.assert_allclose(ground.normals(), [[0, 0, 1], [0, 0, 1]])
    np.testing.assert_allclose(ceiling.normals(), [[0, 0, -1], [0, 0, -1]])
    assert ground.vertices[:, 0].min() == -5.0 and ground.vertices[:, 1].max() == 25.0


def test_world_mesh_merges_everything():
    world = World(columns=[[5, 5, 0.5, 3], [9, 9, 0.3, 6]], rings=[[15, 15, 3, 0.2, 1.0, 0.1]], size=[30, 30, 6])
    mesh = world_mesh(world, far=20.0)
    expected = 2 * cylinder_mesh(world.columns[0]).triangles.shape[0] + torus_mesh(world.rings[0]).triangles.shape[0] + 4
    assert mesh.triangles.shape[0] == expected
    assert mesh.triangles.max() == mesh.vertices.shape[0] - 1
    assert edges_paired(world_mesh(world, far=20.0, bounds=False), open_edges=64)
