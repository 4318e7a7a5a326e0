"""Training curves in DVCLive's on-disk layout, so ``dvc plots show`` draws them (no dvclive dependency).

``<dir>/plots/metrics/<split>/<name>.tsv`` (columns ``step`` and the metric, one row per epoch)
and ``<dir>/metrics.json`` (the last values, plus throughput): the files ``dvclive.Live`` writes,
written by hand because only these two formats are needed. Wall-clock figures (samples/s) go
here, never into model.h5.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path


class LiveLog:
    """Append one row per epoch per metric; rewrite metrics.json each time."""

    def __init__(self, directory: str | Path) -> None:
        self.dir = Path(directory)
        if self.dir.exists():
            shutil.rmtree(self.dir)
        (self.dir / "plots" / "metrics").mkdir(parents=True)
        self.latest: dict[str, dict[str, float]] = {}

    def log(self, step: int, split: str, metrics: dict[str, float]) -> None:
        folder = self.dir / "plots" / "metrics" / split
        folder.mkdir(parents=True, exist_ok=True)
        for name, value in metrics.items():
            if not isinstance(value, (int, float)) or not math.isfinite(float(value)):
                continue
            path = folder / f"{name}.tsv"
            new = not path.exists()
            with path.open("a") as fh:
                if new:
                    fh.write(f"step\t{name}\n")
                fh.write(f"{step}\t{float(value):.6g}\n")
        self.latest.setdefault(split, {}).update({k: float(v) for k, v in metrics.items() if isinstance(v, (int, float))})
        self.latest["step"] = step  # type: ignore[assignment]
        (self.dir / "metrics.json").write_text(json.dumps(self.latest, indent=2, sort_keys=True) + "\n")
