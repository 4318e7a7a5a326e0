"""Input checks shared by the geometry functions; every failure raises :class:`GeometryError`."""

from __future__ import annotations

import numpy as np

from e2eplan.errors import E2eplanError


class GeometryError(E2eplanError, ValueError):
    """Malformed geometry input: wrong shape, non-finite value, zero direction, bad parameter."""


def as_points(p: np.ndarray, name: str = "p_world") -> np.ndarray:
    """``p`` as a finite float64 array of shape (..., 3)."""
    arr = np.asarray(p, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise GeometryError(f"{name}: expected shape (..., 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise GeometryError(f"{name}: contains NaN or infinite values")
    return arr


def as_positive(value: float, name: str, *, allow_zero: bool = False) -> float:
    """``value`` as a float that is > 0 (or >= 0 with ``allow_zero``) and not NaN."""
    v = float(value)
    ok = v >= 0.0 if allow_zero else v > 0.0
    if not ok or np.isnan(v):
        bound = ">= 0" if allow_zero else "> 0"
        raise GeometryError(f"{name}: expected a number {bound}, got {value!r}")
    return v


def as_nonnegative_finite(value: float, name: str) -> float:
    v = as_positive(value, name, allow_zero=True)
    if not np.isfinite(v):
        raise GeometryError(f"{name}: expected a finite number, got {value!r}")
    return v
