"""Errors the CLI turns into one line on stderr: ConfigError exit 2 (a bad value or path), the others exit 1."""


class E2eplanError(Exception):
    """Base class of every error that is the user's input, not a bug: printed as one line."""


class ConfigError(E2eplanError):
    """An unknown key, a wrong type or an out-of-range value in a params file or ``--set``."""


class ArtifactError(E2eplanError):
    """A missing, truncated or mismatched artifact (schema, version, settings)."""


class OutputPathError(ConfigError, ArtifactError):
    """An output path where nothing can be written (``--out /proc/x``, a folder below a file): a
    usage error (exit 2), and an ArtifactError as callers of earlier versions caught it."""


class BusyError(ConfigError):
    """An output another running process is writing (its lock file names the process): exit 2."""
