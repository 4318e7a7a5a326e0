"""Errors of the corridor optimizer (user input, printed as one line by the CLI)."""

from e2eplan.errors import E2eplanError


class PlanInputError(E2eplanError):
    """Shapes or settings the corridor optimizer cannot use (wrong shape, bad option)."""
