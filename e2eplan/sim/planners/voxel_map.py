"""A voxel occupancy map fused from depth images, with ray-cast free-space clearing, and its
inflated view: the search grid (:class:`e2eplan.expert.grid.OccupancyGrid`) of the classical planner.

Voxels of edge ``resolution`` tile the flight volume [0, W] × [0, L] × [0, ceiling] from the origin
like the expert's grid. Each voxel holds a log-odds of occupancy (0 = unknown, > 0 occupied).
Fusing one image: every used pixel's ray (camera centre → its return) is traversed voxel by voxel
(3D DDA, Amanatides & Woo: :mod:`e2eplan.geometry.voxel_walk`); the voxel of a return within
``max_range`` gets +log_odds_hit, every voxel crossed before it −log_odds_miss, each voxel at most
once per image with a hit winning over a miss (as OctoMap does per scan); a pixel without a return
(depth = far) or beyond max_range clears up to max_range. Values are clamped to [log_odds_min,
log_odds_max]. Unknown space is free for the planner (optimistic, as EGO-Planner and Fast-Planner
do; the camera looks where the drone goes).

Inflation is incremental: ``count[c]`` is the number of occupied voxels whose centre lies within
``inflation`` = drone_radius + margin + √3·resolution of the centre of cell c; when a voxel flips
state the counts of its ball change by ±1. A search cell is **blocked** when its count is positive
or it is statically blocked: closer than drone_radius + √3/2·resolution + margin to the ground or
the ceiling (their exact planes), or sticking out of the map. Every point of an unblocked cell then
keeps drone_radius + margin from every observed surface point (up to the voxel quantisation).
"""

from __future__ import annotations

import math

import numpy as np

from e2eplan.expert.grid import OccupancyGrid, free_threshold
from e2eplan.geometry.voxel_walk import axis_setup, voxel_of, walk_step
from e2eplan.kernel import kernel
from e2eplan.render.camera import Camera, optical_to_world


@kernel()
def _fuse(logodds, mark, count, blocked, static, ball, cam, dirs, rng, hit_ok, grid_origin, res, scan,
          l_hit, l_miss, l_min, l_max, touched):
    """Fuse R rays: cam (3,), unit dirs (R, 3), range (R,) to the end point, hit_ok (R,) whether the
    end is a return. ``mark`` (uint8) holds this scan's stamps 2·scan (free) and 2·scan + 1 (hit),
    1 ≤ scan ≤ :data:`MAX_SCAN`; ``touched`` (at least one row more than the voxels stamped, 3)
    int64 is scratch. Returns the number of voxels that flipped state.

    The walk is :mod:`e2eplan.geometry.voxel_walk`'s (ties to the higher axis), inlined; the stamping
    is written out in this one loop, no compiled helper called per voxel stepped: such a helper
    taking the arrays (even declared ``inline="always"``) cost ~25 ns a step, 8–10 ms of the ~11 ms
    a default image took (323k steps); written out the whole update is ~3 ms on the same loaded
    2-core machine (``benchmarks/bench_classical.py``).
    """
    nx, ny, nz = logodds.shape
    ox, oy, oz = grid_origin[0], grid_origin[1], grid_origin[2]
    ax, ay, az = cam[0], cam[1], cam[2]
    stamp_free = np.uint8(2 * scan)
    stamp_hit = np.uint8(2 * scan + 1)
    n = 0
    for r in range(dirs.shape[0]):  # hits first, so that a hit wins over a miss in the same image
        if not hit_ok[r]:
            continue
        ix, iy, iz = voxel_of(ax + dirs[r, 0] * rng[r], ay + dirs[r, 1] * rng[r], az + dirs[r, 2] * rng[r],
                               ox, oy, oz, res)
        if 0 <= ix < nx and 0 <= iy < ny and 0 <= iz < nz and mark[ix, iy, iz] != stamp_hit:
            mark[ix, iy, iz] = stamp_hit
            touched[n, 0] = ix
            touched[n, 1] = iy
            touched[n, 2] = iz
            n += 1
    cx, cy, cz = voxel_of(ax, ay, az, ox, oy, oz, res)
    for r in range(dirs.shape[0]):
        # the voxels the segment camera → end crosses (3D DDA), the end's excluded
        bx, by, bz = ax + dirs[r, 0] * rng[r], ay + dirs[r, 1] * rng[r], az + dirs[r, 2] * rng[r]
        ex, ey, ez = voxel_of(bx, by, bz, ox, oy, oz, res)
        ix, iy, iz = cx, cy, cz
        sx, tx, dx = axis_setup(ax, bx, ox, res, ix)
        sy, ty, dy = axis_setup(ay, by, oy, res, iy)
        sz, tz, dz = axis_setup(az, bz, oz, res, iz)
        for _ in range(abs(ex - ix) + abs(ey - iy) + abs(ez - iz)):
            if ix == ex and iy == ey and iz == ez:
                break
            if 0 <= ix < nx and 0 <= iy < ny and 0 <= iz < nz:  # stamp free unless stamped in this scan
                m = mark[ix, iy, iz]
                mark[ix, iy, iz] = m if m == stamp_hit else stamp_free
                touched[n, 0] = ix  # kept only when new (branch-free: ~10 % faster than a branch)
                touched[n, 1] = iy
                touched[n, 2] = iz
                n += (m != stamp_free) & (m != stamp_hit)
            ix, iy, iz, tx, ty, tz = walk_step(ix, iy, iz, tx, ty, tz, sx, sy, sz, dx, dy, dz, False)
        if not hit_ok[r] and 0 <= ex < nx and 0 <= ey < ny and 0 <= ez < nz:  # no return: its end voxel too
            m = mark[ex, ey, ez]
            if m != stamp_free and m != stamp_hit:
                mark[ex, ey, ez] = stamp_free
                touched[n, 0] = ex
                touched[n, 1] = ey
                touched[n, 2] = ez
                n += 1
    flips = 0
    for t in range(n):
        ix, iy, iz = touched[t, 0], touched[t, 1], touched[t, 2]
        old = logodds[ix, iy, iz]
        if mark[ix, iy, iz] == stamp_hit:
            new = min(old + l_hit, l_max)
        else:
            new = max(old - l_miss, l_min)
        logodds[ix, iy, iz] = new
        was, now = old > 0.0, new > 0.0
        if was != now:
            flips += 1
            delta = 1 if now else -1
            for b in range(ball.shape[0]):
                jx, jy, jz = ix + ball[b, 0], iy + ball[b, 1], iz + ball[b, 2]
                if 0 <= jx < nx and 0 <= jy < ny and 0 <= jz < nz:
                    c = count[jx, jy, jz] + delta
                    count[jx, jy, jz] = c
                    blocked[jx, jy, jz] = static[jx, jy, jz] or c > 0
    return flips


@kernel()
def _any_blocked(blocked, points, grid_origin, res):
    nx, ny, nz = blocked.shape
    for i in range(points.shape[0]):
        ix = int(math.floor((points[i, 0] - grid_origin[0]) / res))
        iy = int(math.floor((points[i, 1] - grid_origin[1]) / res))
        iz = int(math.floor((points[i, 2] - grid_origin[2]) / res))
        if not (0 <= ix < nx and 0 <= iy < ny and 0 <= iz < nz):
            return True
        if blocked[ix, iy, iz]:
            return True
    return False


@kernel()
def _min_clearance_sq(logodds, points, grid_origin, res, radius):
    """min over points (P, 3) of the squared distance to the centre of an occupied voxel, searched
    within ``radius`` (m) of each point; radius² when none is that close."""
    nx, ny, nz = logodds.shape
    r = int(math.ceil(radius / res)) + 1
    best = radius * radius
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        cx = int(math.floor((px - grid_origin[0]) / res))
        cy = int(math.floor((py - grid_origin[1]) / res))
        cz = int(math.floor((pz - grid_origin[2]) / res))
        for ix in range(max(cx - r, 0), min(cx + r + 1, nx)):
            dx = grid_origin[0] + (ix + 0.5) * res - px
            for iy in range(max(cy - r, 0), min(cy + r + 1, ny)):
                dy = grid_origin[1] + (iy + 0.5) * res - py
                for iz in range(max(cz - r, 0), min(cz + r + 1, nz)):
                    if logodds[ix, iy, iz] > 0.0:
                        dz = grid_origin[2] + (iz + 0.5) * res - pz
                        d2 = dx * dx + dy * dy + dz * dz
                        if d2 < best:
                            best = d2
    return best


MAX_SCAN = 127
"""Largest scan stamp: ``mark`` is uint8 (stamps 2·scan and 2·scan + 1 ≤ 255); after it the marks are
zeroed and the count starts again at 1 (once per 127 images)."""


def ball_offsets(radius_cells: float) -> np.ndarray:
    """(K, 3) int64 integer offsets d with ‖d‖ < radius_cells (the inflation ball, in cells)."""
    r = int(math.ceil(radius_cells))
    g = np.arange(-r, r + 1)
    d = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    return np.ascontiguousarray(d[np.linalg.norm(d, axis=1) < radius_cells], dtype=np.int64)


class VoxelMap:
    """The map of one episode (see the module docstring)."""

    def __init__(self, world_size: np.ndarray, resolution: float, drone_radius: float, margin: float, camera: Camera,
                 *, max_range: float, pixel_stride: int, log_odds: tuple[float, float, float, float]) -> None:
        size = np.asarray(world_size, dtype=np.float64).reshape(3)
        self.size = size
        self.resolution = float(resolution)
        self.camera = camera
        self.max_range = float(max_range)
        self.l_hit, self.l_miss, self.l_min, self.l_max = (float(v) for v in log_odds)
        shape = tuple(int(math.ceil(s / resolution - 1e-9)) for s in size)
        self.origin = np.zeros(3)
        self.inflation = float(drone_radius) + float(margin) + math.sqrt(3.0) * self.resolution
        """Centre distance (m) within which an occupied voxel blocks a search cell."""
        self.threshold = free_threshold(drone_radius, resolution, margin)
        centres = [(np.arange(n) + 0.5) * resolution for n in shape]
        static = np.zeros(shape, dtype=np.bool_)
        z = centres[2]
        static[:, :, (z < self.threshold) | (z > size[2] - self.threshold)] = True
        for axis in (0, 1):
            beyond = (np.arange(shape[axis]) + 1) * resolution > size[axis] + 1e-9
            sl: list = [slice(None)] * 3
            sl[axis] = beyond
            static[tuple(sl)] = True
        self.static = static
        self.blocked = static.copy()
        self.logodds = np.zeros(shape, dtype=np.float32)
        self.count = np.zeros(shape, dtype=np.int32)
        self.mark = np.zeros(shape, dtype=np.uint8)
        self.ball = ball_offsets(self.inflation / self.resolution)
        self.scan = 0
        stride = int(pixel_stride)
        rays = camera.pixel_rays_optical()[stride // 2::stride, stride // 2::stride]  # (h, w, 3), z = 1
        self._pix = (slice(stride // 2, None, stride), slice(stride // 2, None, stride))
        self._rays_optical = rays.reshape(-1, 3)
        self._ray_norm = np.linalg.norm(self._rays_optical, axis=1)  # range = depth · norm
        self._unit_optical = self._rays_optical / self._ray_norm[:, None]
        cells_per_ray = int(math.ceil(3 * self.max_range / resolution)) + 4
        self._touched = np.empty((self._rays_optical.shape[0] * cells_per_ray + 16, 3), dtype=np.int64)

    @property
    def grid(self) -> OccupancyGrid:
        """The search grid: ``occ`` is the live blocked array (no copy)."""
        return OccupancyGrid(occ=self.blocked, resolution=self.resolution, threshold=self.threshold, origin=self.origin)

    @property
    def occupied(self) -> np.ndarray:
        """(nx, ny, nz) bool voxels whose log-odds is positive."""
        return self.logodds > 0.0

    def fuse(self, depth: np.ndarray, position_world: np.ndarray, quaternion_xyzw: np.ndarray) -> int:
        """Fuse one depth image (H, W) m taken at the body pose; NaN/inf/≤0 pixels are no return.
        Returns the number of voxels that changed state."""
        depth = np.asarray(depth)
        if depth.shape != self.camera.shape:
            raise ValueError(f"depth image of shape {depth.shape}, the camera's is {self.camera.shape}")
        d = self.camera.sanitize_depth(depth[self._pix]).reshape(-1).astype(np.float64)  # per pixel: the used ones
        rng = d * self._ray_norm
        hit = (d < self.camera.far * (1.0 - 1e-6)) & (rng <= self.max_range)
        rng = np.minimum(rng, self.max_range)
        dirs = self._unit_optical @ optical_to_world(quaternion_xyzw).T
        self.scan += 1
        if self.scan > MAX_SCAN:
            self.mark.fill(0)
            self.scan = 1
        return int(_fuse(self.logodds, self.mark, self.count, self.blocked, self.static, self.ball,
                         np.asarray(position_world, dtype=np.float64), np.ascontiguousarray(dirs), rng, hit,
                         self.origin, self.resolution, self.scan, self.l_hit, self.l_miss, self.l_min, self.l_max,
                         self._touched))

    def points_clear(self, points_world: np.ndarray, clearance: float) -> bool:
        """Whether every point (P, 3) is inside the flight volume, at least ``clearance`` +
        √3/2·resolution from every occupied voxel's centre (so ``clearance`` from every observed
        surface point in it) and ``clearance`` from the ground and the ceiling (exact planes)."""
        p = np.ascontiguousarray(points_world, dtype=np.float64).reshape(-1, 3)
        if p.shape[0] == 0:
            return True
        if np.any(p[:, :2] < 0.0) or np.any(p[:, :2] > self.size[:2]):
            return False
        if np.any(p[:, 2] < clearance) or np.any(p[:, 2] > self.size[2] - clearance):
            return False
        radius = float(clearance) + 0.5 * math.sqrt(3.0) * self.resolution
        return bool(_min_clearance_sq(self.logodds, p, self.origin, self.resolution, radius) >= radius * radius)

    def any_blocked(self, points_world: np.ndarray) -> bool:
        """Whether any point (P, 3) lies in a blocked cell (or outside the map)."""
        return bool(_any_blocked(self.blocked, np.ascontiguousarray(points_world, dtype=np.float64), self.origin, self.resolution))
