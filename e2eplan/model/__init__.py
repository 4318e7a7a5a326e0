"""The planner network (DESIGN §7) and the learned planner (DESIGN §12).

Pure torch, no file paths except :meth:`LearnedPlanner.from_files`: :mod:`config`
(``NetworkConfig``), :mod:`encoder` (depth CNN + state MLP → latent), :mod:`heads` (primitive
logits, bounded corridor), :mod:`network` (``PlannerNet``: both together, with the primitive
library and the input normalisation as buffers), :mod:`losses` (one function per training term)
and :mod:`planner` (``LearnedPlanner``: network + top-k batched corridor solve).
"""

from e2eplan.model.config import Architecture, NetworkConfig

__all__ = ["Architecture", "NetworkConfig", "PlannerNet", "LearnedPlanner", "PlanOutcome"]


def __getattr__(name: str):
    """Load torch only when the network or the planner is asked for."""
    if name == "PlannerNet":
        from e2eplan.model.network import PlannerNet

        return PlannerNet
    if name in ("LearnedPlanner", "PlanOutcome"):
        from e2eplan.model import planner

        return getattr(planner, name)
    raise AttributeError(f"module 'e2eplan.model' has no attribute {name!r}")
