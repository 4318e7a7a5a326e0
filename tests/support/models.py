"""Model files for the tests that check a stage's bookkeeping, not what a model learned."""

from __future__ import annotations

from pathlib import Path


def write_untrained_model(p, primitives: Path, out: Path, mode: str, seed: int, worlds: Path | None = None,
                          config_mode: bool = False) -> Path:
    """A model file as ``e2eplan train`` writes it (schema e2eplan/model, the run's ``common``
    config, its primitives and, if given, worlds inputs) with a seeded freshly initialised network
    of the architecture ``p`` names; ``config_mode`` adds the mode to the stored config."""
    import torch

    from e2eplan.config import stage_config
    from e2eplan.model.io import write_model
    from e2eplan.model.network import PlannerNet
    from e2eplan.primitives.io import read_primitives
    from e2eplan.train.stage import build_architecture

    lib = read_primitives(primitives)
    torch.manual_seed(seed)
    net = PlannerNet(build_architecture(p, lib.k, lib.n_points), lib.primitives)
    inputs = {"primitives": primitives} if worlds is None else {"primitives": primitives, "worlds": worlds}
    config = stage_config(p, "common", "train")
    if config_mode:
        config = {**config, "mode": mode}
    write_model(out, net, mode=mode, history=[], best_epoch=0, final={}, config=config, inputs=inputs)
    return out
