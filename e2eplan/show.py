"""What the tools print on a terminal: an artifact's description (``e2eplan inspect``) and the
configuration's keys (``e2eplan params``), with rich; JSON for any value an artifact holds."""

from __future__ import annotations

import json
from collections.abc import Iterable


def json_default(value):
    """JSON for what ``json`` does not know: numpy scalars and arrays, bytes, anything else by ``str``."""
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, bytes):
        return value.decode(errors="replace")
    return str(value)


def print_info(info: dict) -> None:
    """An artifact's description (:func:`e2eplan.artifacts.describe_file`): schema, provenance,
    the first 40 datasets, the summary and whether it is valid."""
    from rich.console import Console
    from rich.table import Table

    console = Console()
    console.print(f"[bold]{info['path']}[/bold]  schema {info['schema']} v{info['schema_version']}  (e2eplan {info['e2eplan_version']})")
    console.print(f"content_sha256 {info['content_sha256']}")
    for name, rec in (info.get("inputs") or {}).items():
        console.print(f"input {name}: {rec.get('path')}  {str(rec.get('content_sha256'))[:16]}…")
    table = Table("dataset", "shape", "dtype", box=None)
    shown = list(info["datasets"].items())
    for name, ds in shown[:40]:
        table.add_row(name, str(tuple(ds["shape"])), ds["dtype"])
    console.print(table)
    if len(shown) > 40:
        console.print(f"… and {len(shown) - 40} more datasets")
    if info["summary"]:
        console.print_json(json.dumps(info["summary"], default=json_default))
    console.print("[green]valid[/green]" if info["valid"] else "[red]invalid[/red]: " + "; ".join(info["problems"]))


def print_params(rows: Iterable[tuple[str, object, str]]) -> None:
    """The configuration's (key, value, meaning) rows as a table at least 120 columns wide."""
    from rich.console import Console
    from rich.table import Table

    table = Table(show_lines=False, box=None, pad_edge=False)
    table.add_column("key", style="bold")
    table.add_column("value")
    table.add_column("meaning", overflow="fold")
    for key, value, doc in rows:
        table.add_row(key, repr(value) if isinstance(value, str) else str(value), doc)
    Console(width=max(120, Console().width)).print(table)
