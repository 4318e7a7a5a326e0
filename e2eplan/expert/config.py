"""Configuration of record-experts: the classical corridor planner run receding-horizon (DESIGN §4)."""

from __future__ import annotations

from dataclasses import dataclass, field

from e2eplan.fields import param

from e2eplan.opt.config import SolverOptions


@dataclass
class ExpertSolverOptions(SolverOptions):
    """The corridor optimizer's options as the expert uses them (a larger iteration budget)."""

    max_iterations: int = 1000
    """Largest number of solver iterations (the expert's problems start far from the optimum:
    long corridors, a moving start; 300 leaves ~3 % unconverged, 1000 almost none)."""
    cube_margin: float = 0.01
    """Margin (m) by which each box is shrunk in the penalty (constraint points and the samples
    between them), so that converged samples sit inside their true boxes (points verified with
    box_tol); the grid's conservatism (≥ half a cell diagonal + grid_margin) covers it. With the
    whole trajectory penalised (``weight_between``) the margin only absorbs the smoothed-L1 band
    (≤ smoothing_cube = 1 cm at a stationary point); it was 3 cm when only the constraint points
    were penalised and the curve between them bulged out."""


@dataclass
class RecordExpertsConfig:
    """Settings of this stage (the limits, ρ, N, λ, drone radius and horizon D come from ``common``)."""

    seed: int = param(0, ge=0)
    """Seed of the stage's randomness; episode e of world w uses SeedSequence([seed, w, e])."""
    episodes_per_world: int = param(16, ge=1, le=100000)
    """Episodes flown in every world (train, val and test worlds alike; rows carry the split)."""
    resolution: float = param(0.2, ge=0.02, le=2.0)
    """Edge length (m) of the cubic cells of the occupancy grid."""
    grid_margin: float = param(0.05, ge=0.0, le=2.0)
    """Extra clearance (m) of a free cell: a cell is free when the exact signed distance at its
    centre exceeds drone_radius + half cell diagonal + grid_margin, so every box made of free
    cells keeps more than drone_radius + grid_margin from every obstacle, ground and ceiling."""
    search_margin: float = param(3.0, ge=0.0, le=100.0)
    """The path search is confined to the bounding box of start and local goal grown by this
    much (m) in x and y (all heights): bounded work per step, also when no path exists."""
    box_max_half: float = param(2.0, gt=0.0, le=50.0)
    """Largest half extent (m) of a corridor box along each axis."""
    goal_push_radius: float = param(2.5, ge=0.0, le=50.0)
    """A local goal in an occupied cell moves to the nearest free cell within this distance (m);
    none there counts as failure ``goal_blocked``."""
    replan_interval: float = param(1.0, gt=0.0, le=60.0)
    """Time (s) flown along each recorded trajectory before planning again from the reached state."""
    max_steps: int = param(60, ge=1, le=100000)
    """Largest number of replanning steps (attempts, failed ones included) of an episode; an
    episode still short of the goal then ends unreached."""
    fallback_retries: int = param(2, ge=0, le=1000)
    """After a failed step, keep flying the last verified trajectory one more replan_interval and
    plan again, at most this many times in a row (0: a failed step ends the episode)."""
    edge_offset: float = param(1.5, ge=0.0, le=100.0)
    """Distance (m) of the start and the global goal from their map edges (inside the free band
    that gen-worlds keeps, ``gen_worlds.edge_band``)."""
    start_height: tuple[float, float] = (1.0, 3.0)
    """Range (min, max) of the heights (m) of starts and global goals, uniform; clipped to keep
    the grid's clearance from ground and ceiling."""
    verify_samples: int = param(64, ge=4, le=100000)
    """Samples per piece of the dense verification of every trajectory (clearance, limits)."""
    box_tol: float = param(0.02, ge=0.0, le=1.0)
    """Tolerance (m) of the verification that each constraint point lies inside its box."""
    limit_tol: float = param(0.05, ge=0.0, le=10.0)
    """Tolerance of the verification of the dynamic limits, in the limits' units (m/s for the
    speed, m/s² for acceleration and thrust; the tilt as cos(tilt_max)·‖f‖ − f_z in m/s²)."""
    continuity_tol: float = param(1e-6, gt=0.0, le=1.0)
    """Relative tolerance of the C⁴ check at the joints and of the boundary states:
    |jump| ≤ continuity_tol · (1 + |value|) for position … snap."""
    strict_corridor: bool = False
    """Also refuse a trajectory that leaves the union of the two boxes of consecutive constraint
    points between them (the optimizer's dense check; failure ``infeasible``). Off: only the
    constraint points must lie in their boxes (the paper's constraint) and the exact clearance
    check guards the stretches between them."""
    perturbed_per_state: int = param(1, ge=0, le=100)
    """Perturbed starts per recorded state of a train-world episode (:mod:`e2eplan.expert.perturb`):
    the position kept, velocity, acceleration and yaw redrawn within the limits, labelled by one
    expert step towards the same local goal; each verified one is a row with step = -1. 0: none."""
    perturb_heading_deg: float = param(90.0, ge=0.0, le=180.0)
    """A perturbed velocity's horizontal bearing lies within ± this (degrees) of the local goal's."""
    perturb_climb_deg: float = param(20.0, ge=0.0, le=90.0)
    """A perturbed velocity's elevation lies within ± this (degrees) of the horizontal."""
    perturb_yaw_deg: float = param(30.0, ge=0.0, le=180.0)
    """A perturbed start's yaw (its planning frame and camera heading) lies within ± this
    (degrees) of the heading rule's (the new velocity's heading, else the goal direction)."""
    solver: ExpertSolverOptions = field(default_factory=ExpertSolverOptions)
    """Options of the corridor optimizer (penalty weights, tolerances, budgets)."""

    def validate(self) -> None:
        lo, hi = self.start_height
        if not 0.0 < lo <= hi:
            raise ValueError(f"start_height must satisfy 0 < min <= max, got {[lo, hi]}")
