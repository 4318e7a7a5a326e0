"""Training history of a model file as a PNG: losses and validation metrics per epoch."""

from __future__ import annotations

import os
from pathlib import Path


def save_history_png(model_h5: str | os.PathLike, png: str | os.PathLike) -> Path:
    """Draw train/val loss, val primitive accuracy, safe share and energy of a model file's history."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from e2eplan.train.io import read_model_file

    mf = read_model_file(model_h5)
    h = mf.history
    ep = [r["epoch"] + 1 for r in h]
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6))
    ax[0].plot(ep, [r["train"]["loss"] for r in h], "o-", label="train")
    ax[0].plot(ep, [r["val"]["loss"] for r in h], "o-", label="val")
    ax[0].axvline(mf.best_epoch + 1, color="grey", ls=":", label="kept")
    ax[0].set(title=f"{mf.mode}: loss", xlabel="epoch")
    ax[0].legend()
    for key, label in (("top1", "top-1"), ("top3", "top-3"), ("safe", "all cubes safe"), ("opt_ok", "optimisation ok")):
        ax[1].plot(ep, [r["val"].get(key, float("nan")) for r in h], "o-", label=label)
    ax[1].set(title="val (planner's top-1 corridor)", xlabel="epoch", ylim=(0, 1))
    ax[1].legend(fontsize=8)
    ax[2].plot(ep, [r["val"]["energy"] for r in h], "o-", label="energy ∫‖jerk‖²")
    ax[2].plot(ep, [r["val"]["center_error"] for r in h], "o-", label="centre error (m)")
    ax[2].set(title="val", xlabel="epoch", yscale="log")
    ax[2].legend(fontsize=8)
    fig.tight_layout()
    png = Path(png)
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png
