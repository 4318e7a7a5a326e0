"""Every code block of README.md runs (bash blocks by bash, python blocks by python), in order.

The blocks run in one temporary directory, so the Quick start's outputs (``tiny/``) are there for
the blocks after it. ``e2eplan`` on PATH is this checkout's (a shim for ``python -m e2eplan.cli``).
A block is skipped only when the line before it is ``<!-- readme-test: skip NAME -->`` with NAME
in ``NOT_RUN``: keep that list short and named.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support.pictures import colour, ink, read_png

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"

NOT_RUN = {"install": "installs system and Python packages (CI runs exactly that command)"}
"""Blocks the test leaves out, by the name in their marker, and why."""

RUN_LANGUAGES = {"bash": "bash", "sh": "bash", "shell": "bash", "python": "python"}
_FENCE = re.compile(r"^```(\S*)\s*$")
_SKIP = re.compile(r"^<!--\s*readme-test:\s*skip\s+(\S+)\s*-->$")


def readme_blocks(text: str) -> list[tuple[int, str, str, str | None]]:
    """(line number, language, code, skip name or None) of every fenced block, in order."""
    blocks, lines = [], text.splitlines()
    i = 0
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        lang, start = m.group(1).lower(), i
        j = i + 1
        while j < len(lines) and lines[j].strip() != "```":
            j += 1
        before = next((lines[k].strip() for k in range(start - 1, -1, -1) if lines[k].strip()), "")
        skip = _SKIP.match(before)
        blocks.append((start + 1, lang, "\n".join(lines[start + 1 : j]) + "\n", skip.group(1) if skip else None))
        i = j + 1
    return blocks


def test_readme_markers_are_named_and_few():
    blocks = readme_blocks(README.read_text())
    skipped = {name for _, _, _, name in blocks if name is not None}
    assert skipped <= set(NOT_RUN), f"unnamed skips {skipped - set(NOT_RUN)}: add them to NOT_RUN with a reason, or run them"
    assert sum(1 for b in blocks if b[1] in RUN_LANGUAGES and b[3] is None) >= 3


@pytest.mark.slow
def test_every_readme_block_runs(tmp_path):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    shim = bin_dir / "e2eplan"
    shim.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m e2eplan.cli "$@"\n')
    shim.chmod(0o755)
    work = tmp_path / "work"
    work.mkdir()
    env = {
        **os.environ,
        "PATH": f"{bin_dir}{os.pathsep}{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
        "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
        "DVC_NO_ANALYTICS": "1",
        "MPLBACKEND": "Agg",
    }
    ran = 0
    for line, lang, code, skip in readme_blocks(README.read_text()):
        if lang not in RUN_LANGUAGES or skip is not None:
            continue
        if RUN_LANGUAGES[lang] == "bash":
            cmd = ["bash", "-euo", "pipefail", "-c", code]
        else:
            cmd = [sys.executable, "-c", code]
        proc = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, f"README.md line {line} ({lang}) failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
        assert "Traceback" not in proc.stderr, f"README.md line {line}:\n{proc.stderr[-3000:]}"
        ran += 1
    assert ran >= 3
    # what the Quick start promises: its files under tiny/, none in the working directory itself
    img = read_png(work / "tiny" / "dataset.sample5.png")  # depth image | top view | side view
    assert img.shape[0] > 300 and img.shape[1] > 2.5 * img.shape[0]
    assert colour(img, (0.01, 0.33, 0.2, 0.8)) > 0.9  # the colour-mapped depth image fills its panel
    for view in ((0.45, 0.68, 0.15, 0.85), (0.75, 0.95, 0.15, 0.85)):  # top and side: cubes and points, on white
        assert colour(img, view) > 0.005 and ink(img, view) < 0.5
    assert not list(work.glob("*.h5"))
