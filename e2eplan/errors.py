"""Errors the CLI turns into one line on stderr (exit 1)."""


class E2eplanError(Exception):
    """Base class of every error that is the user's input, not a bug: printed as one line."""


class ConfigError(E2eplanError):
    """An unknown key, a wrong type or an out-of-range value in a params file or ``--set``."""


class ArtifactError(E2eplanError):
    """A missing, truncated or mismatched artifact (schema, version, settings)."""
