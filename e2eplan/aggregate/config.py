"""Configuration of aggregate (params section ``aggregate``): one DAgger round (issue 19, 3b)."""

from __future__ import annotations

from dataclasses import dataclass

from e2eplan.fields import param


@dataclass
class AggregateConfig:
    """aggregate: fly the learned model on the train worlds, label the visited states by the expert."""

    rounds: int = param(1, ge=0, le=100)
    """DAgger rounds of the pipeline: dvc.yaml unrolls this many aggregate → retrain rounds (a
    test holds the two equal); ``e2eplan aggregate --round r`` refuses r beyond it."""
    episodes_per_world: int = param(4, ge=1, le=100000)
    """Closed-loop episodes flown in every train world per round."""
    seed: int = param(0, ge=0)
    """Seed of the round's episodes: episode e of world w in round r flies sim seed
    SeedSequence([seed, r, w, e]) (its start, goal and camera noise)."""
    planner: str = param("learned", choices=("learned", "learned-noopt"))
    """Which learned planner flies: 'learned' (a joint model, the deployed planner) or
    'learned-noopt' (an imitation model), with the bench's top_k and options."""
    replan_stride: int = param(2, ge=1, le=1000)
    """Label every this-many-th replanning state of an episode (the first one included): the
    replans at sim.replan_rate are highly correlated, the expert replans at 1 Hz."""
    time_limit: float = param(30.0, ge=0.0, le=3600.0)
    """Simulated seconds per episode (0: ``sim.time_limit``)."""
    latency: str = param("fixed", choices=("none", "fixed"))
    """The latency in the loop of the round's flights (``sim.latency``): 'fixed' at
    ``latency_ms`` (the states a planner with that latency plans from) or 'none'. Never
    'measured': a round must not depend on the machine's speed."""
    latency_ms: float = param(50.0, ge=0.0, le=10000.0)
    """The fixed latency (ms) of the round's flights (the learned planner's calibrated p50 is of this order)."""
