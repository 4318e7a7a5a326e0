"""The pinhole camera of DESIGN §2: one source of truth for intrinsics, pixel rays and depth.

Optical frame: x right, y down, z forward. Mounted at the body origin looking along body +x:
optical z = body x, optical x = body -y, optical y = body -z (:data:`R_BODY_OPTICAL`).

Pixel (u, v) (u = column, v = row) has its centre at ((u + 0.5 - W/2)/fx, (v + 0.5 - H/2)/fy, 1)
in optical coordinates. **Depth** is the z-distance along the optical axis in metres (not the
ray length), clipped to [near, far]; no return (and NaN, inf or non-positive values) → far.

Pure numpy; nothing here imports a renderer (``e2eplan.config`` imports this module).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from e2eplan.frames import quaternion_to_rotation

R_BODY_OPTICAL = np.array(
    [
        [0.0, 0.0, 1.0],
        [-1.0, 0.0, 0.0],
        [0.0, -1.0, 0.0],
    ]
)
"""(3, 3) rotation with columns the optical axes (x right, y down, z forward) in body
coordinates: v_body = R_BODY_OPTICAL @ v_optical."""

MAX_DEPTH_MM = 65535
"""Largest depth a uint16-millimetre image can hold (65.535 m)."""


@dataclass(frozen=True)
class Camera:
    """Pinhole depth camera (square pixels, principal point at the image centre)."""

    width: int = field(default=160, metadata={"ge": 1, "le": 4096})
    """Image width W in pixels (u grows to the right, body -y)."""
    height: int = field(default=96, metadata={"ge": 1, "le": 4096})
    """Image height H in pixels (v grows down, body -z)."""
    hfov_deg: float = field(default=90.0, metadata={"gt": 0.0, "lt": 180.0})
    """Horizontal field of view in degrees; fx = fy = (W/2)/tan(hfov/2)."""
    near: float = field(default=0.1, metadata={"gt": 0.0})
    """Nearest reported depth in metres; closer returns are clipped to it."""
    far: float = field(default=20.0, metadata={"gt": 0.0, "le": MAX_DEPTH_MM / 1000.0})
    """Farthest depth in metres; no return is reported as far (at most 65.535 m, the uint16-mm range)."""

    def validate(self) -> None:
        """Refuse inconsistent settings (called by the config loader)."""
        if not self.near < self.far:
            raise ValueError(f"camera near ({self.near}) must be < far ({self.far})")

    # ------------------------------------------------------------------ intrinsics

    @property
    def fx(self) -> float:
        """Focal length in pixels along u: (W/2)/tan(hfov/2)."""
        return (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def fy(self) -> float:
        """Focal length in pixels along v (square pixels: fy = fx)."""
        return self.fx

    @property
    def cx(self) -> float:
        """Principal point u coordinate: W/2 (pixel u covers [u, u+1))."""
        return self.width / 2.0

    @property
    def cy(self) -> float:
        """Principal point v coordinate: H/2."""
        return self.height / 2.0

    @property
    def vfov_deg(self) -> float:
        """Vertical field of view in degrees: 2 atan((H/2)/fy)."""
        return math.degrees(2.0 * math.atan((self.height / 2.0) / self.fy))

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape (H, W)."""
        return (self.height, self.width)

    def intrinsics(self) -> np.ndarray:
        """Intrinsics matrix K (3, 3): (u_c, v_c, 1) ∝ K @ p_optical with u_c = u + 0.5 at pixel centres."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def attrs(self) -> dict[str, float | int]:
        """The camera as stored in an artifact's root attributes (DESIGN §6)."""
        return {
            "width": int(self.width),
            "height": int(self.height),
            "hfov_deg": float(self.hfov_deg),
            "near": float(self.near),
            "far": float(self.far),
            "fx": float(self.fx),
            "fy": float(self.fy),
            "cx": float(self.cx),
            "cy": float(self.cy),
        }

    # ------------------------------------------------------------------ rays

    def pixel_rays_optical(self) -> np.ndarray:
        """Rays (H, W, 3) through the pixel centres in the optical frame, scaled to z = 1.

        Because z = 1, a hit at ray parameter t has z-depth exactly t.
        """
        u = (np.arange(self.width) + 0.5 - self.cx) / self.fx
        v = (np.arange(self.height) + 0.5 - self.cy) / self.fy
        x, y = np.meshgrid(u, v)  # (H, W): row v, column u
        return np.stack([x, y, np.ones_like(x)], axis=-1)

    def pixel_rays_body(self) -> np.ndarray:
        """Rays (H, W, 3) through the pixel centres in the body frame (body-x component 1)."""
        return self.pixel_rays_optical() @ R_BODY_OPTICAL.T

    def pixel_rays_world(self, quaternion_xyzw: np.ndarray) -> np.ndarray:
        """Rays (H, W, 3) through the pixel centres in the world for a body attitude (4,) x y z w.

        Each ray's component along the optical axis is 1 (z-depth = ray parameter).
        """
        return self.pixel_rays_optical() @ optical_to_world(quaternion_xyzw).T

    def project(self, p_optical: np.ndarray) -> np.ndarray:
        """Points (..., 3) in the optical frame → continuous pixel coordinates (..., 2) (u_c, v_c).

        Pixel (u, v) covers [u, u+1) x [v, v+1); its centre projects to (u + 0.5, v + 0.5).
        Points at or behind the camera (z ≤ 0) are reported as (-1, -1), outside the image.
        """
        p = np.asarray(p_optical, dtype=np.float64)
        z = p[..., 2]
        ok = z > 0
        zs = np.where(ok, z, 1.0)
        uv = np.stack([self.fx * p[..., 0] / zs + self.cx, self.fy * p[..., 1] / zs + self.cy], axis=-1)
        return np.where(ok[..., None], uv, -1.0)

    # ------------------------------------------------------------------ depth

    def sanitize_depth(self, depth: np.ndarray) -> np.ndarray:
        """Depth (H, W) metres → float32 clipped to [near, far]; NaN, ±inf and ≤ 0 → far (no return)."""
        d = np.asarray(depth, dtype=np.float32)
        bad = ~np.isfinite(d) | (d <= 0.0)
        out = np.clip(np.where(bad, np.float32(self.far), d), np.float32(self.near), np.float32(self.far))
        return out.astype(np.float32, copy=False)

    def depth_from_ray_length(self, t: np.ndarray) -> np.ndarray:
        """Ray lengths (H, W) along unit pixel rays → z-depth (H, W) (t · cos of the ray's angle)."""
        rays = self.pixel_rays_optical()
        return np.asarray(t, dtype=np.float64) / np.linalg.norm(rays, axis=-1)


def quaternion_rotation(quaternion_xyzw: np.ndarray) -> np.ndarray:
    """Unit quaternion (4,) x y z w → rotation (3, 3) (body → world), via e2eplan.frames."""
    q = np.asarray(quaternion_xyzw, dtype=np.float64).reshape(4)
    if not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-9:
        raise ValueError(f"quaternion must be finite and non-zero, got {q.tolist()}")
    return quaternion_to_rotation(q)


def optical_to_world(quaternion_xyzw: np.ndarray) -> np.ndarray:
    """Rotation (3, 3) with columns the optical axes in world coordinates for a body attitude (4,)."""
    return quaternion_rotation(quaternion_xyzw) @ R_BODY_OPTICAL


def camera_from_attrs(attrs) -> Camera:
    """Rebuild the camera from an artifact's root attributes (see :meth:`Camera.attrs`)."""
    return Camera(
        width=int(attrs["width"]),
        height=int(attrs["height"]),
        hfov_deg=float(attrs["hfov_deg"]),
        near=float(attrs["near"]),
        far=float(attrs["far"]),
    )


def check_pose(position_world: np.ndarray, quaternion_xyzw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate a pose: position (3,) and quaternion (4,) finite, quaternion non-zero; returns float64 copies."""
    p = np.asarray(position_world, dtype=np.float64).reshape(-1)
    q = np.asarray(quaternion_xyzw, dtype=np.float64).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"position_world must be 3 finite numbers, got {p.tolist()}")
    if q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-9:
        raise ValueError(f"quaternion_xyzw must be 4 finite numbers, not all zero, got {q.tolist()}")
    return p, q / np.linalg.norm(q)


def augment_depth(depth_m: np.ndarray, camera: "Camera", rng: np.random.Generator, noise_std: float, dropout: float) -> np.ndarray:
    """Depth noise N(0, (noise_std·z²)²) on returns, then pixel dropout (→ far); float32 (H, W) in [near, far]."""
    d = np.asarray(depth_m, dtype=np.float64)
    if noise_std > 0:
        hit = d < camera.far
        d = np.where(hit, d + rng.standard_normal(d.shape) * noise_std * d * d, d)
    if dropout > 0:
        d = np.where(rng.random(d.shape) < dropout, camera.far, d)
    return camera.sanitize_depth(d)
