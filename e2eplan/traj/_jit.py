"""``jitable``: mark a loop-style function as callable from numba-compiled code.

The function stays an ordinary Python function (the readable reference); numba compiles it
only when a jitted caller (``e2eplan.opt.kernels``) is compiled, never at import.
``inline_jitable`` is the same, inlined into its compiled callers (numba IR inlining): a helper
that takes arrays, called per sample or per row in a hot loop, then costs no call (no reference
counting of its array arguments) and shares its body instead of repeating it.
"""

from __future__ import annotations

import warnings

try:
    from numba.core.errors import NumbaIRAssumptionWarning
    from numba.extending import register_jitable as jitable

    def inline_jitable(fn):
        """:func:`jitable`, inlined into every compiled caller.

        numba 0.68's pedantic IR check misreads the loop variables of an inlined helper
        ("variable '_sweep_v51_r0_2.1' is not in scope") and prints a NumbaIRAssumptionWarning
        for each on a first compile (two dozen for the solver). The compiled code is right (the
        kernels are held equal to their numpy and torch twins by the tests); those lines, for
        this helper's variables only, are not shown. Not inlining instead made the objective
        ~4 % slower (array arguments are reference-counted per call)."""
        warnings.filterwarnings("ignore", message=rf".*variable '{fn.__name__}_v\d", category=NumbaIRAssumptionWarning)
        return jitable(inline="always")(fn)
except ImportError:  # pragma: no cover - numba is a dependency; keep the reference usable
    def jitable(fn):
        return fn

    inline_jitable = jitable
