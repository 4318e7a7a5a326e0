"""``jitable``: mark a loop-style function as callable from numba-compiled code.

The function stays an ordinary Python function (the readable reference); numba compiles it
only when a jitted caller (``e2eplan.opt.kernels``) is compiled, never at import.
"""

from __future__ import annotations

try:
    from numba.extending import register_jitable as jitable
except ImportError:  # pragma: no cover - numba is a dependency; keep the reference usable
    def jitable(fn):
        return fn
