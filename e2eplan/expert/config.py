"""Configuration of the expert stage (placeholder fields; the stage's author extends it)."""

from __future__ import annotations

from dataclasses import dataclass, field


def _param(default, **checks):
    return field(default=default, metadata=checks)


@dataclass
class RecordExpertsConfig:
    """Settings of this stage."""

    seed: int = _param(0, ge=0)
    """Seed of the stage's randomness."""
