"""Configuration of the build-primitives stage (params.yaml section ``build_primitives``)."""

from __future__ import annotations

from dataclasses import dataclass

from e2eplan.fields import param


@dataclass
class BuildPrimitivesConfig:
    """k-means of the experts' normalised planning-frame constraint points into K primitives."""

    k: int = param(100, ge=1, le=100000)
    """Number K of motion primitives (k-means clusters); at most the number of train trajectories."""
    n_init: int = param(10, ge=1, le=1000)
    """k-means restarts (scikit-learn ``n_init``); the run with the lowest inertia is kept."""
    max_iter: int = param(300, ge=1, le=100000)
    """Most Lloyd iterations of one k-means run."""
    tol: float = param(1e-6, ge=0.0)
    """k-means convergence tolerance (scikit-learn's, relative to the data's variance)."""
    seed: int = param(0, ge=0)
    """Seed of the k-means initialisation (k-means++) and restarts."""
    warn_per_primitive: int = param(10, ge=0)
    """Warn (one line on stderr) when there are fewer than this many train trajectories per primitive."""
    min_end_distance: float = param(1e-3, gt=0.0)
    """Trajectories ending closer than this (m) to their start are left unscaled by the normalisation."""
