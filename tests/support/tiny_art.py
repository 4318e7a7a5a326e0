"""The tiny preset's artifacts, made in this process: what the fault, model-file and CLI tests read."""

from __future__ import annotations

from pathlib import Path

SMALL = ["record_experts.episodes_per_world=2", "build_primitives.k=3"]
"""The tiny preset's overrides for these artifacts: 2 expert episodes a world, 3 primitives."""
FILES = ("worlds.h5", "experts.h5", "primitives.h5", "dataset.h5", "model-imitation.h5", "model.h5")


def make_tiny_art(d: Path) -> Path:
    """worlds.h5, experts.h5, primitives.h5 and dataset.h5 of the tiny preset with ``SMALL``, and
    two seeded untrained models on that library (model-imitation.h5, model.h5 joint) written as
    ``e2eplan train`` writes them (config: the run's ``common`` and ``train`` sections and the mode)."""
    from e2eplan.config import load_params
    from e2eplan.expert import stage as experts
    from e2eplan.primitives import stage as primitives
    from e2eplan.render import stage as render
    from e2eplan.world import stage as worlds
    from tests.support.models import write_untrained_model

    p = load_params(preset="tiny", overrides=SMALL)
    worlds.main(p, d / "worlds.h5", quiet=True)
    experts.main(p, d / "worlds.h5", d / "experts.h5", quiet=True)
    primitives.main(p, d / "experts.h5", d / "primitives.h5", quiet=True)
    render.main(p, d / "worlds.h5", d / "experts.h5", d / "primitives.h5", d / "dataset.h5", quiet=True)
    for mode, seed, name in (("imitation", 0, "model-imitation.h5"), ("joint", 1, "model.h5")):
        write_untrained_model(p, d / "primitives.h5", d / name, mode, seed, config_mode=True)
    return d
