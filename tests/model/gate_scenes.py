"""Exact scenes for the depth-gate tests: spheres and boxes in the optical frame, their z-depth by
analytic ray casting through the pixel centres, and exact point-to-obstacle distances."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from e2eplan.model.gate import DepthGate, GateSettings
from e2eplan.render.camera import Camera

CAM = Camera()
"""The default camera (160×96, 90°)."""
R0 = 0.25
"""The default sample radius (common.drone_radius)."""


@dataclass
class Scene:
    """Obstacles in the optical frame: spheres (centre (3,), radius) and boxes (centre (3,), half (3,))."""

    spheres: list[tuple[np.ndarray, float]]
    boxes: list[tuple[np.ndarray, np.ndarray]]


def ray_sphere(rays: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """Rays (..., 3) from the origin (z = 1) → first hit parameter (...,) (inf: miss or behind)."""
    dd = np.einsum("...i,...i->...", rays, rays)
    dc = rays @ centre
    disc = dc * dc - dd * (centre @ centre - radius * radius)
    t = (dc - np.sqrt(np.maximum(disc, 0.0))) / dd
    return np.where((disc >= 0) & (t > 0), t, np.inf)


def ray_box(rays: np.ndarray, centre: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Rays (..., 3) from the origin → first hit parameter (...,) with an axis-aligned box (slabs)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / rays
        t1, t2 = (centre - half) * inv, (centre + half) * inv
    lo = np.nan_to_num(np.minimum(t1, t2), nan=-np.inf).max(axis=-1)
    hi = np.nan_to_num(np.maximum(t1, t2), nan=np.inf).min(axis=-1)
    return np.where((hi >= lo) & (lo > 0), lo, np.inf)


def hit_parameters(camera: Camera, scene: Scene) -> np.ndarray:
    """(n_obstacles, H, W) hit parameter of each obstacle along each pixel-centre ray (= z-depth)."""
    rays = camera.pixel_rays_optical()
    hits = [ray_sphere(rays, c, r) for c, r in scene.spheres] + [ray_box(rays, c, h) for c, h in scene.boxes]
    return np.stack(hits) if hits else np.full((0,) + camera.shape, np.inf)


def render(camera: Camera, scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """(depth (H, W) float32 clipped to [near, far], no hit → far; visible (n_obstacles,) bool: the
    obstacle is the first hit of some pixel within range)."""
    hits = hit_parameters(camera, scene)
    first = hits.min(axis=0) if len(hits) else np.full(camera.shape, np.inf)
    depth = camera.sanitize_depth(np.where(np.isfinite(first), first, camera.far))
    owner = hits.argmin(axis=0) if len(hits) else None
    visible = np.zeros(len(hits), dtype=bool)
    if len(hits):
        seen = np.isfinite(first) & (first <= camera.far)
        visible[np.unique(owner[seen])] = True
    return depth, visible


def distances(scene: Scene, p: np.ndarray) -> np.ndarray:
    """Points (..., 3) → (n_obstacles, ...) exact signed Euclidean distance to each obstacle."""
    out = [np.linalg.norm(p - c, axis=-1) - r for c, r in scene.spheres]
    for c, h in scene.boxes:
        q = np.abs(p - c) - h
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
        out.append(outside + np.minimum(q.max(axis=-1), 0.0))
    return np.stack(out) if out else np.zeros((0,) + p.shape[:-1])


def measured_points(camera: Camera, depth: np.ndarray) -> np.ndarray:
    """(H·W, 3) the point each pixel-centre ray reports: ray · depth (optical frame)."""
    return (camera.pixel_rays_optical() * depth[..., None].astype(np.float64)).reshape(-1, 3)


def random_scene(rng: np.random.Generator, n_spheres: int = 3, n_boxes: int = 2) -> Scene:
    """A few obstacles 2–9 m in front of the camera, in view, none containing the camera."""
    spheres, boxes = [], []
    for _ in range(n_spheres):
        z = rng.uniform(2.0, 9.0)
        spheres.append((np.array([rng.uniform(-0.7, 0.7) * z, rng.uniform(-0.4, 0.4) * z, z]), rng.uniform(0.3, 1.2)))
    for _ in range(n_boxes):
        z = rng.uniform(2.5, 9.0)
        boxes.append((np.array([rng.uniform(-0.7, 0.7) * z, rng.uniform(-0.4, 0.4) * z, z]), rng.uniform(0.2, 1.0, 3)))
    return Scene(spheres, boxes)


def line_coeffs(p0: np.ndarray, p1: np.ndarray, duration: float, pieces: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """A straight constant-speed trajectory p0 → p1: (coeffs (pieces, 6, 3), durations (pieces,))."""
    T = duration / pieces
    c = np.zeros((pieces, 6, 3))
    v = (np.asarray(p1, float) - np.asarray(p0, float)) / duration
    for i in range(pieces):
        c[i, 0] = p0 + v * (i * T)
        c[i, 1] = v
    return c, np.full(pieces, T)


def random_poly(rng: np.random.Generator, start: np.ndarray, pieces: int = 3, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A random C0-continuous quintic trajectory from ``start``: (coeffs (N, 6, 3), durations (N,))."""
    T = rng.uniform(0.4, 1.2, pieces)
    c = rng.normal(size=(pieces, 6, 3)) * scale / np.arange(1, 7)[None, :, None] ** 2
    p = np.asarray(start, float)
    for i in range(pieces):
        c[i, 0] = p
        p = (c[i] * T[i] ** np.arange(6)[:, None]).sum(axis=0)
    return c, T


def gate_with(depth: np.ndarray, **kw) -> DepthGate:
    """A gate on the default camera with settings ``kw``, given ``depth``."""
    g = DepthGate(CAM, GateSettings(**kw))
    g.set_image(depth)
    return g


def flat(d: float) -> np.ndarray:
    """A fronto-parallel wall at z-depth d (H, W) float32 (far: nothing in view)."""
    return np.full(CAM.shape, d, dtype=np.float32)


def hover(p: np.ndarray, duration: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """One trajectory at rest at p: (coeffs (1, 1, 6, 3), durations (1, 1))."""
    c, T = line_coeffs(p, p, duration)
    return c[None], T[None]


def check_optical(g: DepthGate, coeffs, durations, t_from: float = 0.0, **kw):
    """``g.check`` of trajectories given in the optical frame itself."""
    return g.check(coeffs, durations, np.eye(3), np.zeros(3), t_from, **kw)


def quat_axis(axis, angle: float) -> np.ndarray:
    """Quaternion (4,) x y z w of a rotation by ``angle`` about ``axis``."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.r_[a * math.sin(angle / 2), math.cos(angle / 2)]


def blocky_depth(rng: np.random.Generator) -> np.ndarray:
    """A random image of 8×8 blocks with 2 % speckles (H, W) float32."""
    d = rng.uniform(0.5, CAM.far, (12, 20))
    d = np.kron(d, np.ones((8, 8)))  # 96 × 160 blocks
    d[rng.random(CAM.shape) < 0.02] = rng.uniform(CAM.near, CAM.far)
    return d.astype(np.float32)


def random_trajectories(rng: np.random.Generator, scene: Scene, n: int = 12):
    """Lines and quintics from points in view, some aimed at obstacles: list of (coeffs, durations)."""
    out = []
    for i in range(n):
        z = rng.uniform(0.8, 3.0)
        start = np.array([rng.uniform(-0.5, 0.5) * z, rng.uniform(-0.3, 0.3) * z, z])
        if i % 3 == 2:
            out.append(random_poly(rng, start, pieces=3, scale=2.0))
        else:
            c, _ = (scene.spheres + scene.boxes)[rng.integers(len(scene.spheres) + len(scene.boxes))][:2]
            end = c + rng.normal(size=3) * (0.3 if i % 3 == 0 else 2.0)
            out.append(line_coeffs(start, end, rng.uniform(1.0, 3.0), pieces=rng.integers(1, 4)))
    return out
