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
2^a × 2^b at every position, |a − b| ≤ 1; 20 tables at 160×96, buffers made once per camera):
O(H W log H). A footprint's minimum is then four look-ups (O(1)), exact for |a − b| ≤ 1 and
otherwise a covering window that never reads larger than the true minimum. :meth:`DepthGate.check`
is O(k S) with S = horizon/dt samples. Two paths give bit-identical tables, statuses and verdicts:
the compiled one (``compiled=True``, default: :mod:`e2eplan.model._gate_kernels`, one numba call
each for the tables and for the check, buffers grown on demand) and the numpy one (the reference,
about a hundred array calls, no loop over candidates); with ``memory`` > 1 the older frames
re-check the samples still unknown in numpy on both. Figures: benchmarks/bench_gate.py.
:func:`footprint_min_reference` is the direct exact minimum (a loop over samples).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from e2eplan.model.gate_samples import (  # noqa: F401 (re-exported: the gate's API)
    MAX_SAMPLES, _positions, optical_from_planning, optical_from_world, sample_positions, sample_times)
from e2eplan.render.camera import Camera
from e2eplan.traj import poly

FREE, UNKNOWN, BLOCKED, PARTIAL = 0, 1, 2, 3
"""Codes of :meth:`DepthGate.sample_status`."""

BAND = 1
"""Sparse-table levels (a, b) kept: |a − b| ≤ BAND (sphere footprints are near square)."""

_EPS_PX = 1e-9
"""Pixels the footprint is widened by on each side against rounding."""


# Float fields with their docstrings (opt/config.py's Limits has the same shape): fields, not shared logic,
# so `duplicates` pairs them and they stay.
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

    def __init__(self, camera: Camera, settings: GateSettings = GateSettings(), *, compiled: bool = True):
        settings.validate()
        camera.validate()
        self.camera, self.settings = camera, settings
        self.compiled = bool(compiled)
        """The compiled path (else the numpy reference; the same results bit for bit)."""
        self._fast_gate = None
        self._last: tuple[np.ndarray, ...] | None = None  # times (k, S), p (3, k, S), status (k, S) of the last check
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

    def _fast(self):
        """The compiled path's kernels and buffers (numba loads on the first call)."""
        if self._fast_gate is None:
            from e2eplan.model._gate_kernels import FastGate

            self._fast_gate = FastGate(self.camera, self.settings, (FREE, UNKNOWN, BLOCKED, PARTIAL), _EPS_PX, MAX_SAMPLES,
                                       np.array(self._plan, dtype=np.int64).reshape(-1, 6), self._pair_by_extent, self._window)
        return self._fast_gate

    def _build(self, depth_m: np.ndarray, T: np.ndarray) -> np.ndarray:
        """Fill the sparse table stack T (n, H, W) from one depth image; returns T."""
        d = np.asarray(depth_m)
        if d.shape != self.camera.shape:
            raise ValueError(f"gate depth must be {self.camera.shape} (H, W), got {d.shape}")
        if d.dtype.kind != "f":
            raise ValueError(f"gate depth must be float metres, got dtype {d.dtype}")
        if self.compiled:
            return self._fast().build(d, T)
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
        if self.compiled and not reference:
            status = self._fast().status_of(p.reshape(3, -1), self._frames[0][0]).reshape(p.shape[1:])
        else:
            status = self._status(self._frames[0][0], p, reference)
        self._resolve_older(status, p, reference)
        return status

    def _resolve_older(self, status: np.ndarray, p: np.ndarray, reference: bool) -> bool:
        """Older frames turn samples UNKNOWN or PARTIAL in the newest (status (...,), points (3, ...)
        its optical frame) FREE, in place, in numpy on both paths → whether any frame was asked."""
        R0, t0 = self._frames[0][1:]
        asked = False
        for tables, R, t in self._frames[1:]:
            ask = (status == UNKNOWN) | (status == PARTIAL)
            if not ask.any():
                break
            asked = True
            p_old = (R @ R0.T) @ (p[:, ask] - t0[:, None]) + t[:, None]  # newest optical → world → that frame's
            status[ask] = np.where(self._status(tables, p_old, reference) == FREE, FREE, status[ask])
        return asked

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

    def last_samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(times (k, S) local s, positions (k, S, 3) in the newest optical frame, status (k, S)
        int8 after older frames) of the last :meth:`check` (copies)."""
        if self._last is None:
            raise ValueError("gate has checked nothing yet")
        times, p, status = self._last
        return times.copy(), np.moveaxis(p, 0, -1).copy(), status.copy()

    def check(self, coeffs: np.ndarray, durations: np.ndarray, R: np.ndarray, t: np.ndarray,
              t_from: float = 0.0, *, reference: bool = False) -> GateResult:
        """Check k trajectories (coeffs (k, N, 6, 3), durations (k, N) in a frame F, with
        p_optical = R (3, 3) @ p_F + t (3,)) from local time t_from against the current image."""
        c = np.ascontiguousarray(coeffs, dtype=np.float64)
        T = np.ascontiguousarray(durations, dtype=np.float64)
        R = np.ascontiguousarray(R, dtype=np.float64)
        t = np.ascontiguousarray(t, dtype=np.float64).reshape(-1)
        if c.ndim != 4 or c.shape[2:] != (poly.NCOEF, 3) or T.shape != c.shape[:2] or c.shape[1] < 1:
            raise ValueError(f"gate needs coeffs (k, N, 6, 3) and durations (k, N), got {c.shape} and {T.shape}")
        if self.compiled and not reference and self._frames and R.shape == (3, 3) and t.shape == (3,):
            fast = self._fast()
            code, S, safe, safe_until, unknown = fast.check(c, T, R, t, float(t_from), self._frames[0][0])
            if code == 0:  # else refused (the numpy path below raises the same error) or over MAX_PIECES
                k, S = T.shape[0], int(S)
                times, status = fast.times[: k * S].reshape(k, S), fast.status[: k * S].reshape(k, S)
                p = fast.p[:, : k * S].reshape(3, k, S)
                if len(self._frames) > 1 and self._resolve_older(status, p, False):
                    safe, safe_until, unknown = fast.verdict(k, S)
                self._last = (times, p, status)
                return GateResult(safe=safe, safe_until=safe_until, unknown=unknown)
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
        self._last = (times, p, status)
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
