"""``jitable``: mark a loop-style function as callable from numba-compiled code.

The function stays an ordinary Python function (the readable reference); numba compiles it
only when a jitted caller (``e2eplan.opt.kernels``) is compiled, never at import.
``inline_jitable`` is the same, inlined into its compiled callers (numba IR inlining): a helper
that takes arrays, called per sample or per row in a hot loop, then costs no call (no reference
counting of its array arguments) and shares its body instead of repeating it.
"""

from __future__ import annotations

try:
    from numba.extending import register_jitable as jitable

    def inline_jitable(fn):
        """:func:`jitable`, inlined into every compiled caller."""
        return jitable(inline="always")(fn)
except ImportError:  # pragma: no cover - numba is a dependency; keep the reference usable
    def jitable(fn):
        return fn

    inline_jitable = jitable
