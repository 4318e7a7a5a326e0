"""A run's settings against the model's (:func:`check_settings`): the ``common`` values a learned
planner takes from its model file, refused by key when a run's differ. Re-exported by
:mod:`e2eplan.model.io`, the model file's reader, which gives the trained ``common`` section."""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Any, Iterable, Mapping

from e2eplan.errors import ConfigError

SETTINGS_KEYS = ("pieces", "lam", "horizon", "rho", "limits", "camera")
"""``common`` keys (sections: every key inside) whose value the learned planner takes from the model
file: a run's value that differs is refused by :func:`check_settings` (``drone_radius`` is the
simulated vehicle's, not the model's)."""


def _leaves(obj: Any, prefix: str) -> dict[str, Any]:
    if dataclasses.is_dataclass(obj):
        obj = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        out: dict[str, Any] = {}
        for k, v in obj.items():
            out.update(_leaves(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: obj}


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool) and not isinstance(b, bool):
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=0.0)
    return a == b


def check_settings(model_common: Any, params_common: Any, path: str | os.PathLike, *, allow: Iterable[str] = ()) -> None:
    """Refuse (ConfigError, exit 2) a run whose ``common`` settings contradict the model's: each
    key of :data:`SETTINGS_KEYS` (``common.pieces``, ``common.lam``, ``common.horizon``,
    ``common.rho``, ``common.limits.*``, ``common.camera.*``: width, height, hfov_deg, near, far)
    that differs, named with the value the model was trained with. ``allow``: keys the caller
    overrides on purpose (``limits.v_max`` for the bench's speed sweep)."""
    allowed = {a.removeprefix("common.") for a in allow}
    have = _leaves({k: getattr(params_common, k) for k in SETTINGS_KEYS}, "")
    want = _leaves({k: getattr(model_common, k) for k in SETTINGS_KEYS}, "")
    wrong = [k for k in sorted(set(have) | set(want)) if k not in allowed and not _same(have.get(k), want.get(k))]
    if wrong:
        shown = ", ".join(f"common.{k}={have.get(k)!r}" for k in wrong)
        trained = ", ".join(f"common.{k}={want.get(k)!r}" for k in wrong)
        raise ConfigError(f"{shown} contradicts the model {path}: it was trained with {trained} (set those, or train a model for these)")
