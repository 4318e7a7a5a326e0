"""Output paths checked before any work (a file, a folder), and the temporaries of dead writers.

Every stage refuses a bad ``--out`` (or ``--png``, ``--live``) before it starts: a directory where
a file goes, one of its own inputs, a place where nothing can be written (ConfigError, exit 2;
:class:`~e2eplan.errors.OutputPathError` for the last). Writers leave ``.<name>.tmp-<pid>`` beside
their target until the rename; those of processes that no longer run are removed here.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True
    return True


def remove_stale_temporaries(path: str | os.PathLike) -> list[Path]:
    """Delete ``.<name>.tmp-<pid>`` files beside ``path`` left by processes that no longer run
    (a stage killed with SIGKILL cannot clean up after itself); returns what was removed."""
    path = Path(path)
    removed = []
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        return removed
    for tmp in parent.glob(f".{path.name}.tmp-*"):
        suffix = tmp.name.rsplit("-", 1)[-1]
        if suffix.isdigit() and int(suffix) != os.getpid() and not _pid_alive(int(suffix)):
            with contextlib.suppress(OSError):
                tmp.unlink()
                removed.append(tmp)
    return removed


def check_input(path: str | os.PathLike, option: str) -> Path:
    """An input artifact path; refuse a missing one before any work starts (E2eplanError naming the option)."""
    from e2eplan.errors import E2eplanError

    if not Path(path).exists():
        raise E2eplanError(f"{path}: no such file (the {option} input)")
    return Path(path)


def check_output(
    path: str | os.PathLike, inputs: Iterable[str | os.PathLike] = (), *, option: str = "--out"
) -> Path:
    """Refuse an output path before any work: an existing directory, one of the inputs, or a
    place where no file can be created (ConfigError, exit 2; the last an
    :class:`~e2eplan.errors.OutputPathError`). Creates missing parent directories, as the writer would."""
    from e2eplan.errors import ConfigError

    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{option} {path}: is a directory; give a file name")
    target = path.resolve()
    for inp in inputs:
        if inp is None:
            continue
        inp = Path(inp)
        if inp.resolve() == target or (inp.exists() and path.exists() and os.path.samefile(inp, path)):
            raise ConfigError(f"{option} {path}: is also an input; the stage would replace what it reads")
    _probe_writable(path.parent if str(path.parent) else Path("."), path, option)
    return path


def check_output_dir(path: str | os.PathLike, *, option: str = "--out", inputs: Iterable[str | os.PathLike] = (),
                     owned: Iterable[str] | None = None) -> Path:
    """Refuse an output folder before any work, leaving nothing behind (ConfigError, exit 2): an
    existing file; a folder that is or holds one of ``inputs``; with ``owned`` (the names the stage
    writes there) an existing folder holding anything else, since the stage replaces it; a folder
    whose nearest existing ancestor cannot be written (OutputPathError: a folder is made there
    and removed again, so a file system that refuses writes is caught too)."""
    from e2eplan.errors import ConfigError, OutputPathError

    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{option} {path}: exists and is not a directory; this stage writes a folder")
    real = Path(os.path.realpath(path))
    for inp in inputs:
        if inp is not None and (real == Path(os.path.realpath(inp)) or real in Path(os.path.realpath(inp)).parents):
            raise ConfigError(f"{option} {path}: holds {inp}, which the stage reads or writes; it replaces this folder, "
                              "so give one that holds none of its files")
    if owned is not None and real.is_dir():
        extra = sorted(e.name for e in real.iterdir() if e.name not in set(owned))
        if extra:
            raise ConfigError(f"{option} {path}: holds {extra[0]!r}, which this stage does not write; it replaces the "
                              "folder, so give a new folder or one it wrote")
    base = path.absolute()
    while not base.exists():
        base = base.parent
    probe = None
    try:
        if base.is_dir():
            probe = Path(tempfile.mkdtemp(prefix=f".{path.name or 'out'}.probe-", dir=base))
    except OSError:
        probe = None
    if probe is None:
        raise OutputPathError(f"{option} {path}: cannot write there ({base} is not a writable directory)")
    probe.rmdir()
    return path


def _probe_writable(directory: Path, shown: Path, option: str) -> None:
    """Make ``directory`` and create and delete a file in it, or ArtifactError naming ``shown``."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
        probe = directory / f".{shown.name}.probe-{os.getpid()}"
        probe.touch()
        probe.unlink()
    except OSError as exc:
        from e2eplan.errors import OutputPathError

        raise OutputPathError(f"{option} {shown}: cannot write there ({exc.strerror or exc})") from None

