"""Configuration of the benchmark (params.yaml section ``bench``; DESIGN §9).

The ablation runs on every test sample of the dataset (or the first ``max_test_samples``); the
closed loop flies ``episodes_per_world`` seeded episodes (seeds 0, 1, …) in every test world with
each planner, all planners on the same episodes (start, goal and camera noise depend on the world
and the seed only), with latency in the loop (``latency``: by default each planner's calibrated
fixed figure). The speed sweep flies the first ``sweep_episodes_per_world`` of those seeds again at
each speed limit of ``speed_limits``, each point with its own time weight ρ (``sweep_rho``, or the
scaling rule of :func:`sweep_rho_at`); at the configured ``common.limits.v_max`` the main episodes
are reused when that point's ρ is ``common.rho``.

**Why ρ ∝ v⁶.** Let p(t) minimise J = ∫‖p⃛‖² dt + ρT for some boundary states, and let
q(t) = p(st) (the same path, s times faster; boundary velocities ×s, accelerations ×s²). Then
∫‖q⃛‖² dt = s⁵ ∫‖p⃛‖² dt and T_q = T_p/s, so J_q = s⁵ (E_p + (ρ'/s⁶) T_p): q is optimal for
ρ' = s⁶ρ. Closed-loop receding-horizon flight repeats this problem with boundary states that are
themselves its results, so (while no limit binds) the flown speed scales as ρ^{1/6}: to fly s times
faster, multiply ρ by s⁶. The limits, the replanning rate and the tracking dynamics do not scale,
so the rule is a starting point; ``benchmarks/calibrate_sweep.py`` measures it on the val worlds.
"""

from __future__ import annotations

from dataclasses import dataclass

from e2eplan.fields import param


@dataclass
class BenchConfig:
    """``e2eplan bench``: ablation on the test split, closed loop on the test worlds."""

    top_k: int = param(3, ge=1, le=64)
    """Primitives (corridors) the learned planners optimise per call; the lowest-cost feasible one wins."""
    fallback_k: int = param(0, ge=0, le=256)
    """When none of the top-k corridors converges and passes the depth gate, the learned planners
    optimise and gate the network's next ``fallback_k`` primitives in one more batch (0: brake)."""
    noopt_optimize: bool = True
    """Whether ``learned-noopt`` (the imitation model) also optimises its corridors at inference,
    as the paper's ablation does (True); False flies it as a spline through the top-1 cube centres
    (iPlanner-like baseline)."""
    max_test_samples: int = param(0, ge=0)
    """Ablation: at most this many test samples, evenly spaced over the split (0: all)."""
    episodes_per_world: int = param(12, ge=0, le=100000)
    """Closed loop: seeded episodes per test world and planner (seeds 0..n−1); 12 × 4 test worlds =
    the 48 episodes per planner the statistics need (DESIGN §9)."""
    planners: tuple[str, ...] = ("learned", "learned-noopt", "classical")
    """Planners of the closed loop, in the report's order."""
    speed_limits: tuple[float, ...] = (2.0, 4.0, 6.0, 8.0)
    """Speed limits (m/s) of the success-against-speed sweep (empty: no sweep)."""
    sweep_episodes_per_world: int = param(4, ge=0, le=100000)
    """Episodes per test world, planner and speed limit of the sweep (the first seeds of the main
    ones); 4 × 4 test worlds = 16 per point."""
    sweep_rho: tuple[float, ...] = ()
    """Time weight ρ of each speed limit of the sweep, aligned with ``speed_limits`` (both planners
    use it at that point); empty: the scaling rule ρ(v) = common.rho · (v / common.limits.v_max)^6
    (:func:`sweep_rho_at`). Calibrate with ``benchmarks/calibrate_sweep.py`` on the val worlds."""
    sweep_rho_exponent: float = param(6.0, ge=0.0, le=12.0)
    """Exponent of the scaling rule used when ``sweep_rho`` is empty (6: mean speed ∝ ρ^{1/6})."""
    open_clearance: float = param(2.0, ge=0.0, le=100.0)
    """Speed 'on open stretches': logged samples whose clearance (body centre to the nearest obstacle,
    ground and ceiling excluded) exceeds this (m), farther than half the horizon from start and goal."""
    latency: str = param("fixed", choices=("none", "fixed", "measured"))
    """``sim.latency`` of the bench's episodes: 'fixed' (each planner's calibrated figure,
    ``latency_ms`` or measured here; deterministic rollouts), 'measured' (each call's wall-clock
    time) or 'none' (simulated time stands still during a call)."""
    latency_ms: tuple[float, ...] = ()
    """Fixed latency (ms) of each planner, aligned with ``planners``; empty: calibrated on this
    machine before the closed loop (the p50 of ``latency_calls`` calls, see
    :mod:`e2eplan.bench.calibrate`)."""
    latency_calls: int = param(200, ge=1, le=100000)
    """Plan calls per planner of the latency calibration: the learned planners on test-split images,
    the classical planner along calibration flights on the val worlds."""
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
        if self.sweep_rho and len(self.sweep_rho) != len(self.speed_limits):
            raise ValueError(f"sweep_rho must give one ρ per speed limit ({len(self.speed_limits)}), got {len(self.sweep_rho)}")
        if any(not (r >= 0 and r < float("inf")) for r in self.sweep_rho):
            raise ValueError(f"sweep_rho must be finite and >= 0, got {list(self.sweep_rho)}")
        if self.latency_ms and len(self.latency_ms) != len(self.planners):
            raise ValueError(f"latency_ms must give one figure per planner of 'planners' ({len(self.planners)}), "
                             f"got {len(self.latency_ms)}")
        if any(not (x >= 0 and x <= 10000) for x in self.latency_ms):
            raise ValueError(f"latency_ms must be in [0, 10000] ms, got {list(self.latency_ms)}")


def sweep_rho_at(bench: BenchConfig, v: float, rho_ref: float, v_ref: float) -> float:
    """The time weight of the sweep's point at speed limit ``v`` (m/s): ``bench.sweep_rho`` at that
    point, else ρ_ref · (v / v_ref)^exponent (see the module docstring); ``rho_ref`` and ``v_ref``
    are ``common.rho`` and ``common.limits.v_max``."""
    for vi, ri in zip(bench.speed_limits, bench.sweep_rho):
        if abs(vi - v) <= 1e-9 * max(1.0, abs(v)):
            return float(ri)
    return float(rho_ref) * (float(v) / float(v_ref)) ** float(bench.sweep_rho_exponent)
