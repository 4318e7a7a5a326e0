"""The bench's output folder: refused up front when it is unsafe to replace, written atomically.

:func:`check_out_folder` runs before any input is read. It refuses (ConfigError: one line, exit 2)

- an ``out`` that is an existing file;
- an ``out`` that holds an input (any input path inside it, e.g. a model at ``out/rollouts.h5``),
  since the folder is replaced as a whole;
- an ``out`` that contains the working directory;
- an existing folder holding anything the bench does not write (so ``--out ~`` cannot delete a
  home folder); the bench's own files, stale temporaries and the files of :data:`KEEP` are fine;

and an ``out`` whose nearest existing ancestor cannot be written (ArtifactError).

:func:`atomic_folder` yields a new empty sibling ``<out>.tmp-<pid>`` to build in. When the block
completes, the files of :data:`KEEP` are copied over from an old ``out``, the old one is renamed away (``<out>.old-<pid>``), the new folder renamed into place,
and the old one removed; on any exception (SIGINT and SIGTERM included: the CLI raises them in the
main thread) the temporary folder is removed, the old folder left as it was, and the parent
folders the call created are removed again. Leftovers of a process killed outright (SIGKILL) are
cleaned by the next run: its temporary folder is removed, and an old folder whose replacement never
arrived is renamed back.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path

from e2eplan.artifacts import _pid_alive, check_output_dir
from e2eplan.errors import ConfigError

KEEP = (".gitignore",)
"""Files of an old output folder that are not the bench's but belong there (DVC writes the outputs'
``.gitignore`` beside them): allowed in it, and carried into the new folder."""


def _inside(child: Path, parent: Path) -> bool:
    return child == parent or parent in child.parents


def check_out_folder(out: str | os.PathLike, inputs: Mapping[str, str | os.PathLike], outputs: Iterable[str],
                     *, option: str = "--out") -> Path:
    """Refuse an unsafe output folder (see the module docstring); creates nothing. → ``Path(out)``."""
    out = check_output_dir(out, option=option)
    real = Path(os.path.realpath(out))
    for what, path in inputs.items():
        if _inside(Path(os.path.realpath(path)), real):
            raise ConfigError(f"{option} {out}: holds the {what} input {path}; the bench replaces this folder as a whole, "
                              "so give an output folder that holds none of its inputs")
    if _inside(Path(os.path.realpath(os.getcwd())), real):
        raise ConfigError(f"{option} {out}: contains the working directory; give an output folder below it or elsewhere")
    if real.is_dir():
        allowed = set(outputs) | set(KEEP)
        for entry in sorted(real.iterdir(), key=lambda e: e.name):
            stale = entry.name.startswith(".") and ".tmp" in entry.name
            if entry.is_dir() or (entry.name not in allowed and not stale):
                raise ConfigError(f"{option} {out}: holds {entry.name!r}, which the bench does not write; the bench replaces "
                                  "this folder as a whole, so give a new folder or an earlier bench folder")
    return out


def _sibling(out: Path, kind: str, pid: int | None = None) -> Path:
    return out.with_name(f"{out.name}.{kind}-{os.getpid() if pid is None else pid}")


def clean_leftovers(out: Path) -> list[Path]:
    """Remove ``<out>.tmp-<pid>`` of processes that no longer run, and rename their ``<out>.old-<pid>``
    back when ``out`` is missing (else remove it); → what was touched."""
    touched: list[Path] = []
    parent = out.parent
    if not parent.is_dir():
        return touched
    for kind in ("tmp", "old"):
        for p in sorted(parent.glob(f"{out.name}.{kind}-*")):
            pid = p.name.rsplit("-", 1)[-1]
            if not pid.isdigit() or int(pid) == os.getpid() or _pid_alive(int(pid)):
                continue
            if kind == "old" and not out.exists():
                os.rename(p, out)
            else:
                shutil.rmtree(p, ignore_errors=True)
            touched.append(p)
    return touched


@contextlib.contextmanager
def atomic_folder(out: str | os.PathLike) -> Iterator[Path]:
    """Yield an empty temporary folder beside ``out`` that becomes ``out`` when the block completes."""
    out = Path(os.path.realpath(out)) if Path(out).is_symlink() else Path(out).absolute()
    created: list[Path] = []
    d = out.parent
    while not d.exists():
        created.append(d)
        d = d.parent
    tmp, old = _sibling(out, "tmp"), _sibling(out, "old")
    committed = False
    try:
        for c in reversed(created):
            c.mkdir()
        clean_leftovers(out)
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir()
        yield tmp
        for name in KEEP:
            if (out / name).is_file() and not (tmp / name).exists():
                shutil.copy2(out / name, tmp / name)
        if out.exists():
            os.rename(out, old)
            try:
                os.rename(tmp, out)
            except BaseException:
                os.rename(old, out)
                raise
            committed = True
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(tmp, out)
            committed = True
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if committed:
            shutil.rmtree(old, ignore_errors=True)
        else:
            for c in created:  # deepest first
                with contextlib.suppress(OSError):
                    c.rmdir()
        raise
