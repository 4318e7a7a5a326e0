"""The ``common`` section: what several stages must agree on (N, λ, limits, ρ, drone radius,
horizon D, the camera).

Below the model (the model file records the ``common`` it was trained with and
:func:`e2eplan.model.io.trained_common` rebuilds it) and above the sections it is made of
(:mod:`e2eplan.opt.config`, :mod:`e2eplan.render.camera`). Moved here from :mod:`e2eplan.config`,
which re-exports it in the ``Params`` aggregate.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from e2eplan.errors import ConfigError
from e2eplan.fields import param
from e2eplan.opt.config import DEFAULT_RHO, Limits
from e2eplan.render.camera import Camera


@dataclass
class CommonConfig:
    """What several stages must agree on."""

    pieces: int = param(4, ge=1, le=32)
    """Number of MINCO pieces N of every trajectory."""
    lam: int = param(5, ge=1, le=64)
    """Constraint points λ per piece; Nλ cubes per trajectory."""
    limits: Limits = field(default_factory=Limits)
    """Dynamic limits (speed, acceleration, thrust, tilt)."""
    rho: float = param(DEFAULT_RHO, ge=0.0)
    """Time regularisation weight ρ of the objective energy + ρ·ΣT."""
    drone_radius: float = param(0.25, ge=0.0, le=5.0)
    """Radius (m) by which obstacles are inflated for clearance and cube safety."""
    horizon: float = param(8.0, gt=0.0, le=100.0)
    """Planning horizon D (m): distance of the local goal; primitives are normalised to it."""
    camera: Camera = field(default_factory=Camera)
    """The depth camera of the robot."""

    def validate(self) -> None:
        """Ranges of the dynamic limits (``Limits`` itself carries none), each named by its key."""
        lim = self.limits
        for name in ("v_max", "a_max", "thrust_max"):
            if not getattr(lim, name) > 0:
                raise ConfigError(f"common.limits.{name}: must be > 0, got {getattr(lim, name)!r}")
        if not 0 <= lim.thrust_min < lim.thrust_max:
            raise ConfigError(f"common.limits.thrust_min: must satisfy 0 <= thrust_min < thrust_max = {lim.thrust_max!r}, got {lim.thrust_min!r}")
        if not 0 < lim.tilt_max_deg < 90:
            raise ConfigError(f"common.limits.tilt_max_deg: must be in (0, 90), got {lim.tilt_max_deg!r}")
