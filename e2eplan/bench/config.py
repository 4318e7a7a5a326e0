"""Configuration of the benchmark (params.yaml section ``bench``; DESIGN §9).

The ablation runs on every test sample of the dataset (or the first ``max_test_samples``); the
closed loop flies ``episodes_per_world`` seeded episodes (seeds 0, 1, …) in every test world with
each planner, all planners on the same episodes (start, goal and camera noise depend on the world
and the seed only). The speed sweep flies the first ``sweep_episodes_per_world`` of those seeds
again at each speed limit of ``speed_limits``; at the configured ``common.limits.v_max`` the main
episodes are reused.
"""

from __future__ import annotations

from dataclasses import dataclass

from e2eplan.fields import param


@dataclass
class BenchConfig:
    """``e2eplan bench``: ablation on the test split, closed loop on the test worlds."""

    top_k: int = param(3, ge=1, le=64)
    """Primitives (corridors) the learned planners optimise per call; the lowest-cost feasible one wins."""
    noopt_optimize: bool = True
    """Whether ``learned-noopt`` (the imitation model) also optimises its corridors at inference,
    as the paper's ablation does (True); False flies it as a spline through the top-1 cube centres
    (iPlanner-like baseline)."""
    max_test_samples: int = param(0, ge=0)
    """Ablation: at most this many test samples, evenly spaced over the split (0: all)."""
    episodes_per_world: int = param(8, ge=0, le=100000)
    """Closed loop: seeded episodes per test world and planner (seeds 0..n−1)."""
    planners: tuple[str, ...] = ("learned", "learned-noopt", "classical")
    """Planners of the closed loop, in the report's order."""
    speed_limits: tuple[float, ...] = (2.0, 4.0, 6.0, 8.0)
    """Speed limits (m/s) of the success-against-speed sweep (empty: no sweep)."""
    sweep_episodes_per_world: int = param(3, ge=0, le=100000)
    """Episodes per test world, planner and speed limit of the sweep (the first seeds of the main ones)."""
    sweep_planners: tuple[str, ...] = ("learned", "classical")
    """Planners of the speed sweep."""
    near_miss: float = param(-1.0, le=5.0)
    """An episode without contact whose minimum clearance (body centre to obstacle) is below this
    (m) is a near miss; negative: ``common.drone_radius`` (the planners' own margin was breached)."""
    leave_tol: float = param(0.02, ge=0.0, le=1.0)
    """A replan 'leaves its cubes' when a constraint point lies farther than this (m, ∞-norm)
    outside its cube."""
    time_limit: float = param(0.0, ge=0.0, le=3600.0)
    """Simulated seconds per episode (0: ``sim.time_limit``)."""
    paths_per_plot: int = param(4, ge=1, le=64)
    """Flown paths drawn per planner on the paths plot (the first episodes of the first test world)."""

    def validate(self) -> None:
        from e2eplan.sim.planners.base import PLANNERS

        for name, kinds in (("planners", self.planners), ("sweep_planners", self.sweep_planners)):
            bad = [k for k in kinds if k not in PLANNERS]
            if bad:
                raise ValueError(f"{name}: unknown planner {bad[0]!r} (choose from {', '.join(PLANNERS)})")
            if len(set(kinds)) != len(kinds):
                raise ValueError(f"{name}: a planner is listed twice")
        if not self.planners:
            raise ValueError("planners must name at least one planner")
        if any(v <= 0 for v in self.speed_limits):
            raise ValueError(f"speed_limits must be positive, got {list(self.speed_limits)}")
