"""Map-free run-time safety gate: optimised trajectories checked against the current depth image.

**Rule.** Each trajectory is sampled every ``dt`` from ``t_from`` to its end (or to
``t_from + horizon``), the end included, and each sample, a sphere of ``radius`` about its position
p = (x, y, z), is moved into the optical frame of the camera that took the image (x right, y down,
z forward). When z − r ≥ near the sphere's image spans x/z ∈ [m−, m+] with
m± = (xz ± r √(x² + z² − r²)) / (z² − r²) (the planes through the camera's y axis that touch
the sphere), y/z likewise; its **footprint** is every pixel that rectangle meets. A sample is

- **FREE** when z − r ≥ near, z + r ≤ far, the footprint lies inside the image and every depth d
  in it is ≥ z + r: each pixel's ray is free up to d, and the sphere lies in front of all of them
  (a no-return pixel reads far, so it vouches for space up to far only);
- **BLOCKED** when z − r ≥ near and some depth in the footprint's part inside the image is a return
  (d < far) with d < z + r: a surface lies in front of the sphere's back, so the sphere is occupied
  or hidden behind it;
- **PARTIAL** when z − r ≥ near, z + r ≤ far, the sphere's centre is in view but its footprint
  leaves the image, and its visible part is free (d ≥ z + r): seen, but not whole;
- **UNKNOWN** otherwise: too close (z − r < near, behind the camera included), beyond range
  (z + r > far) or a centre out of view, with nothing blocking in the footprint's visible part.

With ``memory`` > 1, :meth:`DepthGate.push` keeps the last frames in their own poses, and a
sample UNKNOWN or PARTIAL in the newest is FREE when an older frame finds it FREE (the world
assumed static); an older frame never touches a sample the newest finds FREE or BLOCKED.

A sample is **unsafe** when BLOCKED, or UNKNOWN closer than ``unknown_range`` to the camera centre
unless within ``self_radius`` of it (the vehicle's own place); PARTIAL counts as UNKNOWN unless
``partial_view`` (default), which allows it. Why: a sphere of 0.25 m within ~1 m of the camera
rarely fits the 62° vertical view of the default camera whole, so a trajectory that climbs or
turns slightly would otherwise never pass near the vehicle; what such a sphere loses is a sliver
beyond the image border, which the previous frames (taken from farther back) saw. An UNKNOWN (or
allowed PARTIAL) sample farther than ``unknown_range`` is allowed and flags :attr:`GateResult.unknown`. ``safe_until`` is the time of the
last sample before the first unsafe one (the first checked time when that is unsafe), the checked
end when none is. BLOCKED by the visible part of a footprint that leaves the image (rather than
UNKNOWN, which far away would pass) keeps the verdict monotone: for a sample in front of the near
plane it never improves as the radius grows.

**Guarantee.** No measured surface point (the hit of any pixel's centre ray) lies inside a FREE
sample's sphere. Between pixel centres the image says nothing: a surface edge, or a surface seen
at a grazing angle, may reach into the sphere by about a pixel at the sample's range (range/fx:
1.25 cm per metre at 160 px and 90°). ``radius`` should cover that and the depth noise.

**Cost.** :meth:`DepthGate.set_image` builds a banded 2-D sparse table of minima (window
2^a × 2^b at every position, |a − b| ≤ 1; one ``np.minimum`` per table, 20 tables at 160×96,
buffers made once per camera): O(H W log H). A footprint's minimum is then four look-ups (O(1)),
exact for |a − b| ≤ 1 and otherwise a covering window that never reads larger than the true
minimum. :meth:`DepthGate.check` is O(k S) numpy with S = horizon/dt samples, no loop over
candidates; each older frame re-checks only the samples still unknown. Measured (160×96, numpy 2.4,
one core of a shared 2-core machine): set_image 0.19 ms, check of k = 8 trajectories × 76
samples 0.38 ms, about a hundred numpy calls of ~2 µs each. :func:`footprint_min_reference` is
the direct numpy reference (a loop over samples).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from e2eplan.frames import quaternion_to_rotation, yaw_rotation
from e2eplan.render.camera import R_BODY_OPTICAL, Camera, check_pose
from e2eplan.traj import poly

FREE, UNKNOWN, BLOCKED, PARTIAL = 0, 1, 2, 3
"""Codes of :meth:`DepthGate.sample_status`."""

BAND = 1
"""Sparse-table levels (a, b) kept: |a − b| ≤ BAND (sphere footprints are near square)."""

MAX_SAMPLES = 10_000_000
"""Largest k·S a check may sample (refused above: a dt far too small for the durations)."""

_EPS_PX = 1e-9
"""Pixels the footprint is widened by on each side against rounding."""


@dataclass(frozen=True)
class GateSettings:
    """Settings of :class:`DepthGate`."""

    radius: float = 0.25
    """Samples are spheres of this radius (m; common.drone_radius)."""
    unknown_range: float = 2.0
    """An unknown sample closer than this to the camera centre (m) is unsafe."""
    self_radius: float = 0.3
    """Unknown samples this close to the camera centre (m) are the vehicle's own place: safe."""
    dt: float = 0.04
    """Seconds between samples along each trajectory."""
    horizon: float = 0.0
    """Seconds checked from t_from (0: to the end)."""
    partial_view: bool = True
    """Allow PARTIAL samples (centre in view, visible part free, a sliver beyond the border)."""
    memory: int = 1
    """Depth frames :meth:`DepthGate.push` keeps (1: the newest only); older ones, in their own
    poses, may turn a sample unknown in the newest into free (never the reverse)."""

    def validate(self) -> None:
        """Refuse non-finite or out-of-range settings (ValueError, one line)."""
        for name in ("radius", "unknown_range", "self_radius", "horizon"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"gate {name} must be finite and >= 0, got {value}")
        if not (np.isfinite(self.dt) and self.dt > 0.0):
            raise ValueError(f"gate dt must be finite and > 0, got {self.dt}")
        if not (isinstance(self.memory, (int, np.integer)) and 1 <= self.memory <= 16):
            raise ValueError(f"gate memory must be an integer in [1, 16] frames, got {self.memory}")


@dataclass
class GateResult:
    """Verdicts of one :meth:`DepthGate.check` on k trajectories."""

    safe: np.ndarray
    """(k,) bool: every checked sample is free or an allowed unknown."""
    safe_until: np.ndarray
    """(k,) local time (s, from the trajectory's start) up to which it is verified; the checked end
    (the trajectory's end, or t_from + horizon) when safe."""
    unknown: np.ndarray
    """(k,) bool: some verified sample was unknown (out of view or range) but beyond unknown_range."""


def optical_from_world(position_world: np.ndarray, quaternion_xyzw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera pose (body position (3,), attitude (4,) x y z w) → (R (3, 3), t (3,)) with
    p_optical = R @ p_world + t (camera at the body origin, DESIGN §2)."""
    p, q = check_pose(position_world, quaternion_xyzw)
    optical_in_world = quaternion_to_rotation(q) @ R_BODY_OPTICAL  # columns: optical axes in the world
    R = optical_in_world.T
    return R, -R @ p


def optical_from_planning(capture_position_world: np.ndarray, capture_quaternion_xyzw: np.ndarray,
                          frame_position_world: np.ndarray, frame_yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) with p_optical = R @ p_plan + t: the planning frame (origin (3,), yaw) into the optical
    frame of a camera at the capture pose (position (3,), attitude (4,) x y z w)."""
    o, _ = check_pose(frame_position_world, np.array([0.0, 0.0, 0.0, 1.0]))
    yaw = float(frame_yaw)
    if not np.isfinite(yaw):
        raise ValueError(f"frame_yaw must be finite, got {frame_yaw}")
    R_w, t_w = optical_from_world(capture_position_world, capture_quaternion_xyzw)
    return R_w @ yaw_rotation(yaw), R_w @ o + t_w


def sample_times(durations: np.ndarray, t_from: float, dt: float, horizon: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """durations (k, N) → (times (k, S), start (k,), end (k,)): times min(start + j dt, end),
    j = 0..S−1, so every row holds its grid and its end (repeated where shorter than the longest)."""
    total = durations.sum(axis=1)
    start = np.minimum(t_from, total)
    end = total if horizon <= 0.0 else np.minimum(total, start + horizon)
    n = np.ceil((end - start) / dt - 1e-9).astype(np.int64)  # grid steps to reach the end
    S = int(max(n.max(initial=0), 0)) + 1
    if durations.shape[0] * S > MAX_SAMPLES:
        raise ValueError(f"gate dt = {dt} s asks for {durations.shape[0] * S} samples (limit {MAX_SAMPLES})")
    times = np.minimum(start[:, None] + dt * np.arange(S)[None, :], end[:, None])
    return times, start, end


def sample_positions(coeffs: np.ndarray, durations: np.ndarray, times: np.ndarray) -> np.ndarray:
    """coeffs (k, N, 6, 3), durations (k, N), times (k, S) in [0, ΣT] → positions (k, S, 3)."""
    return np.moveaxis(_positions(coeffs, durations, times), 0, -1)


def _positions(coeffs: np.ndarray, durations: np.ndarray, times: np.ndarray) -> np.ndarray:
    """:func:`sample_positions` axis first, (3, k, S): every candidate at once, the power basis of
    :func:`e2eplan.traj.poly.powers` against each sample's piece (no loop over candidates)."""
    k, N = durations.shape
    ends = np.cumsum(durations, axis=1)
    piece = np.repeat(N * np.arange(k)[:, None], times.shape[1], axis=1)  # flat piece index: searchsorted
    for j in range(N - 1):  # 'right' over the inner piece ends
        piece += times >= ends[:, j : j + 1]
    flat = piece.reshape(-1)
    t_local = times.reshape(-1) - np.take((ends - durations).reshape(-1), flat)
    basis = poly.powers(t_local).T  # (6, k S)
    c = np.take(np.ascontiguousarray(coeffs.reshape(k * N, 3 * poly.NCOEF).T), flat, axis=1).reshape(poly.NCOEF, 3, -1)
    p = c[0] * basis[0]
    for n in range(1, poly.NCOEF):
        p += c[n] * basis[n]
    return p.reshape((3,) + times.shape)


def footprints(camera: Camera, p_optical: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points (..., 3) → (lo (..., 2), hi (..., 2), projectable (...,)): the inclusive pixel
    rectangle (u0, v0) … (u1, v1) (int, clipped to [−1, W] × [−1, H]: −1, W or H means it leaves
    the image) met by each sphere's image, and whether it is defined (z − r ≥ near)."""
    p = np.asarray(p_optical, dtype=np.float64)
    u0, u1, v0, v1, projectable = _footprints(camera, *p.reshape(-1, 3).T.copy(), float(radius))
    shape = p.shape[:-1]
    return np.stack([u0, v0], -1).reshape(shape + (2,)), np.stack([u1, v1], -1).reshape(shape + (2,)), projectable.reshape(shape)


def _footprints(camera: Camera, x: np.ndarray, y: np.ndarray, z: np.ndarray, r: float) -> tuple[np.ndarray, ...]:
    """:func:`footprints` on coordinate arrays (...,) → (u0, u1, v0, v1, projectable) (...,)."""
    projectable = z - r >= camera.near
    zs = np.where(projectable, z, 1.0 + r)  # any z > r keeps the formula finite
    a = zs * zs - r * r
    out = []
    for c, f, centre, size in ((x, camera.fx, camera.cx, camera.width), (y, camera.fy, camera.cy, camera.height)):
        half = np.sqrt(c * c + a)
        half *= r
        mid = c * zs
        scale = f / a
        for e, eps in ((mid - half, -_EPS_PX), (mid + half, _EPS_PX)):
            e *= scale
            e += centre + 1.0 + eps  # shifted by +1: truncation is floor on [0, size + 1]
            np.clip(e, 0.0, size + 1.0, out=e)
            out.append(e.astype(np.int64) - 1)
    return (*out, projectable)


def footprint_min_reference(depth: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Exact reference: min depth (float64) over each rectangle lo … hi (..., 2) (u, v) clipped to
    the image (inf when empty); a direct loop over the samples."""
    H, W = depth.shape
    lo2, hi2 = lo.reshape(-1, 2), hi.reshape(-1, 2)
    out = np.full(lo2.shape[0], np.inf)
    for i in range(lo2.shape[0]):
        a0, b0 = max(lo2[i, 0], 0), max(lo2[i, 1], 0)
        a1, b1 = min(hi2[i, 0], W - 1), min(hi2[i, 1], H - 1)
        if a0 <= a1 and b0 <= b1:
            out[i] = float(depth[b0:b1 + 1, a0:a1 + 1].min())
    return out.reshape(lo.shape[:-1])


class DepthGate:
    """The safety gate of one camera: :meth:`set_image` once per depth image, then :meth:`check`."""

    def __init__(self, camera: Camera, settings: GateSettings = GateSettings()):
        settings.validate()
        camera.validate()
        self.camera, self.settings = camera, settings
        H, W = camera.height, camera.width
        A, B = H.bit_length() - 1, W.bit_length() - 1  # largest levels: 2^A ≤ H, 2^B ≤ W
        # A footprint h × w has levels a = floor(log2 h), b = floor(log2 w); outside the band the
        # smaller is widened (a covering window, read no larger than the exact minimum).
        used = {(a, b): (min(max(a, b - BAND), A), min(max(b, a - BAND), B)) for a in range(A + 1) for b in range(B + 1)}
        self._pairs = sorted(set(used.values()), key=lambda ab: (ab[0] + ab[1], ab))
        index = {ab: i for i, ab in enumerate(self._pairs)}
        pair_of = np.array([[index[used[(a, b)]] for b in range(B + 1)] for a in range(A + 1)], dtype=np.int64)
        log2 = np.array([max(n, 1).bit_length() - 1 for n in range(max(H, W) + 1)], dtype=np.int64)
        self._pair_by_extent = pair_of[np.ix_(log2[: H + 1], log2[: W + 1])].ravel()  # [h (W+1) + w]: table of h rows × w columns
        self._window = np.array([[1 << b, 1 << a] for a, b in self._pairs], dtype=np.int64)  # (u, v) sides per table
        # one table stack per remembered frame; cells no window starts at are never read (near)
        self._buffers = [np.full((len(self._pairs), H, W), camera.near, dtype=np.float32) for _ in range(settings.memory)]
        self._frames: list[tuple[np.ndarray, np.ndarray | None, np.ndarray | None]] = []  # (tables, R, t), newest first
        self._plan = []  # (table, source table, shift along rows?, shift, valid rows, valid cols)
        for i, (a, b) in enumerate(self._pairs[1:], start=1):
            if (a, b - 1) in index:
                src, along_rows, shift = index[(a, b - 1)], False, 1 << (b - 1)
            else:
                src, along_rows, shift = index[(a - 1, b)], True, 1 << (a - 1)
            self._plan.append((i, src, along_rows, shift, H - (1 << a) + 1, W - (1 << b) + 1))

    # ------------------------------------------------------------------ image

    def set_image(self, depth_m: np.ndarray) -> None:
        """Depth (H, W) metres (z-depth, DESIGN §2; NaN, inf, ≤ 0 read as no return) → the tables;
        forgets any frames :meth:`push` kept."""
        self._frames = [(self._build(depth_m, self._buffers[0]), None, None)]

    def push(self, depth_m: np.ndarray, R_world: np.ndarray, t_world: np.ndarray) -> None:
        """A new newest image taken at the pose p_optical = R_world (3, 3) @ p_world + t_world (3,)
        (:func:`optical_from_world`); keeps the ``memory`` newest frames that have a pose."""
        R = np.asarray(R_world, dtype=np.float64)
        t = np.asarray(t_world, dtype=np.float64).reshape(-1)
        if R.shape != (3, 3) or t.shape != (3,) or not (np.isfinite(R).all() and np.isfinite(t).all()):
            raise ValueError(f"gate push needs a finite R_world (3, 3) and t_world (3,), got {R.shape} and {t.shape}")
        older = [f for f in self._frames if f[1] is not None][: self.settings.memory - 1]
        spare = next(b for b in self._buffers if all(b is not f[0] for f in older))
        self._frames = [(self._build(depth_m, spare), R, t)] + older

    def _build(self, depth_m: np.ndarray, T: np.ndarray) -> np.ndarray:
        """Fill the sparse table stack T (n, H, W) from one depth image; returns T."""
        d = np.asarray(depth_m)
        if d.shape != self.camera.shape:
            raise ValueError(f"gate depth must be {self.camera.shape} (H, W), got {d.shape}")
        if d.dtype.kind != "f":
            raise ValueError(f"gate depth must be float metres, got dtype {d.dtype}")
        T[0] = self.camera.sanitize_depth(d)
        for i, src, along_rows, s, hv, wv in self._plan:
            if along_rows:
                np.minimum(T[src, :hv, :wv], T[src, s:s + hv, :wv], out=T[i, :hv, :wv])
            else:
                np.minimum(T[src, :hv, :wv], T[src, :hv, s:s + wv], out=T[i, :hv, :wv])
        return T

    @property
    def depth(self) -> np.ndarray | None:
        """The newest sanitised depth image (H, W) float32, None before the first."""
        return self._frames[0][0][0] if self._frames else None

    def footprint_min(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """The fast path of :func:`footprint_min_reference` on the newest image (lo, hi (..., 2))."""
        if not self._frames:
            raise ValueError("gate has no depth image: call set_image first")
        return self._footprint_min(lo[..., 0], hi[..., 0], lo[..., 1], hi[..., 1], self._frames[0][0])

    def _footprint_min(self, u0, u1, v0, v1, tables: np.ndarray) -> np.ndarray:
        """Fast path of :func:`footprint_min_reference` (rectangles as int arrays (...,)): four
        sparse-table look-ups each; never larger than the exact minimum (equal when its level pair
        is in the band)."""
        H, W = self.camera.shape
        a0, a1, b0, b1 = np.maximum(u0, 0), np.minimum(u1, W - 1), np.maximum(v0, 0), np.minimum(v1, H - 1)
        w, h = a1 - a0 + 1, b1 - b0 + 1  # the rectangle clipped to the image
        empty = (w <= 0) | (h <= 0)
        table = np.take(self._pair_by_extent, np.maximum(h, 0) * (W + 1) + np.maximum(w, 0))
        sw, sh = np.take(self._window[:, 0], table), np.take(self._window[:, 1], table)
        c1, c2 = np.minimum(a0, W - sw), np.maximum(a1 - sw + 1, 0)  # windows from the start, to the end
        r1, r2 = np.minimum(b0, H - sh), np.maximum(b1 - sh + 1, 0)
        base = table * (H * W)
        r1 = r1 * W + base
        r2 = r2 * W + base
        f = tables.reshape(-1)
        m = np.minimum(np.take(f, r1 + c1), np.take(f, r1 + c2))
        np.minimum(m, np.take(f, r2 + c1), out=m)
        np.minimum(m, np.take(f, r2 + c2), out=m)
        return np.where(empty, np.inf, m.astype(np.float64))

    def sample_status(self, p_optical: np.ndarray, reference: bool = False) -> np.ndarray:
        """Sphere centres (..., 3) in the newest image's optical frame → (...,) int8 FREE / UNKNOWN /
        BLOCKED (module rule; older frames resolve UNKNOWN to FREE); ``reference`` uses the exact
        direct minimum instead of the tables."""
        p = np.asarray(p_optical, dtype=np.float64)
        return self._status_all(p.reshape(-1, 3).T.copy(), reference).reshape(p.shape[:-1])

    def _status_all(self, p: np.ndarray, reference: bool) -> np.ndarray:
        """:meth:`sample_status` on points axis first (3, ...)."""
        if not self._frames:
            raise ValueError("gate has no depth image: call set_image first")
        status = self._status(self._frames[0][0], p, reference)
        R0, t0 = self._frames[0][1:]
        for tables, R, t in self._frames[1:]:
            ask = (status == UNKNOWN) | (status == PARTIAL)
            if not ask.any():
                break
            p_old = (R @ R0.T) @ (p[:, ask] - t0[:, None]) + t[:, None]  # newest optical → world → that frame's
            status[ask] = np.where(self._status(tables, p_old, reference) == FREE, FREE, status[ask])
        return status

    def _status(self, tables: np.ndarray, p: np.ndarray, reference: bool) -> np.ndarray:
        """The module rule in one frame: points (3, ...) in its optical frame → (...,) int8."""
        cam, r = self.camera, self.settings.radius
        x, y, z = p
        u0, u1, v0, v1, projectable = _footprints(cam, x, y, z, r)
        if reference:
            dmin = footprint_min_reference(tables[0], np.stack([u0, v0], -1), np.stack([u1, v1], -1))
        else:
            dmin = self._footprint_min(u0, u1, v0, v1, tables)
        back = z + r
        inside = (u0 >= 0) & (v0 >= 0) & (u1 < cam.width) & (v1 < cam.height)
        in_range = back <= cam.far
        free = projectable & inside & in_range & (dmin >= back)
        blocked = projectable & (dmin < back) & (dmin < cam.far)
        zs = np.where(projectable, z, 1.0)
        uc, vc = cam.fx * x / zs + cam.cx, cam.fy * y / zs + cam.cy
        centre_in = (uc >= 0.0) & (uc < cam.width) & (vc >= 0.0) & (vc < cam.height)
        partial = projectable & ~inside & in_range & centre_in & ~blocked
        return np.where(free, FREE, np.where(blocked, BLOCKED, np.where(partial, PARTIAL, UNKNOWN))).astype(np.int8)

    # ------------------------------------------------------------------ trajectories

    def check(self, coeffs: np.ndarray, durations: np.ndarray, R: np.ndarray, t: np.ndarray,
              t_from: float = 0.0, *, reference: bool = False) -> GateResult:
        """Check k trajectories (coeffs (k, N, 6, 3), durations (k, N) in a frame F, with
        p_optical = R (3, 3) @ p_F + t (3,)) from local time t_from against the current image."""
        c = np.asarray(coeffs, dtype=np.float64)
        T = np.asarray(durations, dtype=np.float64)
        R = np.asarray(R, dtype=np.float64)
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        if c.ndim != 4 or c.shape[2:] != (poly.NCOEF, 3) or T.shape != c.shape[:2] or c.shape[1] < 1:
            raise ValueError(f"gate needs coeffs (k, N, 6, 3) and durations (k, N), got {c.shape} and {T.shape}")
        if not (np.isfinite(c).all() and np.isfinite(T).all() and (T > 0).all()):
            raise ValueError("gate coeffs must be finite and durations finite and > 0")
        if R.shape != (3, 3) or t.shape != (3,) or not (np.isfinite(R).all() and np.isfinite(t).all()):
            raise ValueError(f"gate pose needs a finite R (3, 3) and t (3,), got {R.shape} and {t.shape}")
        if not (np.isfinite(t_from) and t_from >= 0.0):
            raise ValueError(f"gate t_from must be finite and >= 0, got {t_from}")
        s = self.settings
        times, start, end = sample_times(T, float(t_from), s.dt, s.horizon)
        p = np.einsum("ij,j...->i...", R, _positions(c, T, times))  # (3, k, S) optical
        p += t[:, None, None]
        status = self._status_all(p, reference)
        return verdict(status, np.sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]), times, start, end, s)


def verdict(status: np.ndarray, distance: np.ndarray, times: np.ndarray, start: np.ndarray,
            end: np.ndarray, settings: GateSettings) -> GateResult:
    """Per-sample status and distance to the camera centre (k, S) → :class:`GateResult` (module rule)."""
    unknown = (status == UNKNOWN) | ((status == PARTIAL) & (not settings.partial_view))
    own = distance <= settings.self_radius
    unsafe = (status == BLOCKED) | (unknown & (distance < settings.unknown_range) & ~own)
    far_unknown = ((unknown & (distance >= settings.unknown_range)) | (status == PARTIAL)) & ~own
    hit = unsafe.any(axis=1)
    first = np.where(hit, np.argmax(unsafe, axis=1), times.shape[1])
    before = np.take_along_axis(times, np.maximum(first - 1, 0)[:, None], axis=1)[:, 0]
    safe_until = np.where(hit, np.where(first > 0, before, start), end)
    verified = np.arange(times.shape[1])[None, :] < first[:, None]
    return GateResult(safe=~hit, safe_until=safe_until, unknown=(far_unknown & verified).any(axis=1))
