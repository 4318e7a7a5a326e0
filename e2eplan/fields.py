"""``param``: a dataclass field with range checks, shared by every config section.

A leaf module (imports nothing of the package) so that the stage configs, which
:mod:`e2eplan.config` imports, can use it without an import cycle.
"""

from __future__ import annotations

import dataclasses
from typing import Any


def param(default: Any = dataclasses.MISSING, *, default_factory: Any = dataclasses.MISSING, **checks: Any) -> Any:
    """A dataclass field with range checks: ``ge``, ``gt``, ``le``, ``lt``, ``choices``."""
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=checks)
    return dataclasses.field(default=default, metadata=checks)
