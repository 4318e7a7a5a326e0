"""Dynamic limits, solver options and the time weight ρ of the corridor optimizer."""

from __future__ import annotations

from dataclasses import dataclass

DEFAULT_RHO = 10.0
"""Time weight ρ of J = ∫‖jerk‖² + ρΣT + penalties, in (m²/s⁵ · s)/s. A rest-to-rest piece of
length D has optimal duration (3600 D²/ρ)^(1/6): with ρ = 10 an 8 m horizon takes ≈ 5.3 s
(ρΣT ≈ 53, energy ≈ 11), i.e. an objective ≈ 60, the paper's per-replan figure (Table 2:
59.90 ± 8.71), and mean speeds of 1.5–3 m/s, well inside the 4 m/s limit; ρ = 20 would give
≈ 95."""


# Five float fields with their docstrings (model/gate.py's GateSettings has the same shape): fields, not
# shared logic, so `duplicates` pairs them and they stay.
@dataclass(frozen=True)
class Limits:
    """Dynamic limits of the vehicle (defaults of DESIGN §2)."""

    v_max: float = 4.0
    """Largest speed ‖v‖, m/s."""
    a_max: float = 8.0
    """Largest acceleration ‖a‖, m/s²."""
    thrust_min: float = 2.0
    """Smallest mass-normalised thrust ‖a + g e_z‖, m/s²."""
    thrust_max: float = 18.0
    """Largest mass-normalised thrust ‖a + g e_z‖, m/s²."""
    tilt_max_deg: float = 60.0
    """Largest tilt of the thrust axis from world z, degrees."""


@dataclass
class SolverOptions:
    """Penalty weights, smoothing, tolerances and budgets of the corridor optimizer.

    Violations are in physical units: metres for the cubes, m/s for the speed, m/s² for the
    acceleration, the thrust and the tilt (the tilt's is cos(θ_max)·‖f‖ − f_z). Each enters as
    weight · smoothed_l1(violation, smoothing) (zero when ≤ 0, C², linear beyond the
    smoothing width), so at a stationary point a violation is below its smoothing width as
    long as the weight exceeds the constraint's multiplier.
    """

    weight_cube: float = 2.0e4
    """Weight of each cube-membership violation (per constraint point and axis side)."""
    weight_between: float = 5.0e3
    """Weight of each cube violation of a sample between two constraint points (the penalty
    samples that are not constraint points, each against the cube of the nearer point; see
    :func:`e2eplan.opt.penalties.between_owner`); 0: the constraint points only (the paper's
    formulation, the objective before continuous corridor constraints)."""
    weight_speed: float = 1.0e4
    """Weight of the speed violation at each limit sample."""
    weight_acc: float = 1.0e4
    """Weight of the acceleration violation at each limit sample."""
    weight_thrust: float = 1.0e4
    """Weight of the thrust violations (both bounds) at each limit sample."""
    weight_tilt: float = 1.0e4
    """Weight of the tilt violation at each limit sample."""
    weight_tie: float = 0.0
    """Weight of ‖q_i − c‖² tying each waypoint to the centre of its cube (the last of its
    piece); 0 disables. A small value regularises the Hessian for implicit differentiation."""
    cube_margin: float = 0.0
    """Margin, m, by which each cube is shrunk in the penalty (constraint points and
    between-points samples; the dense check always uses the true cubes). A stationary point
    leaves a penalised sample up to about the smoothing width outside its (shrunk) cube; a
    margin of that width keeps it inside the true one."""
    limit_margin: float = 1.0e-2
    """Relative margin by which the dynamic limits are tightened in the penalty
    (:func:`penalty_limits`; the dense check always uses the true limits). The limits are
    penalised at K samples per piece only, and between two samples the speed or thrust of a
    time-optimal (large ρ) solution peaks above its sampled values: at K = 10 by up to 1.5 %
    of the limit on the benchmark corridors (ρ = 1000). A 1 % margin brings the worst dense
    excess to 0.6 % at no cost in time (doubling K would do the same at 1.5–2× the time)."""
    smoothing_cube: float = 1.0e-2
    """Width μ of the smoothed L1 penalty of the cube violations, m."""
    smoothing_dyn: float = 1.0e-2
    """Width μ of the smoothed L1 penalty of the dynamic-limit violations (m/s, m/s²)."""
    limit_samples: int = 10
    """Penalty samples per piece K, at t = (j/K)·T_i, j = 1..K, a multiple of λ: every one is
    checked against the dynamic limits; those at j = (K/λ)·m are the constraint points, the
    others the between-points samples."""
    duration_floor: float = 0.02
    """Smallest piece duration, s: T = duration_floor + T(τ) with GCOPTER's map."""
    init_speed: float = 2.0
    """Speed of the warm start, m/s: T_i = path length of piece i / init_speed."""
    init_duration_min: float = 0.1
    """Smallest warm-start piece duration, s."""
    max_iterations: int = 300
    """Largest number of solver iterations."""
    memory: int = 8
    """L-BFGS memory (pairs kept)."""
    grad_tol: float = 1.0e-5
    """Converged when ‖∇J‖∞ ≤ grad_tol · max(1, |J|)."""
    rel_cost_tol: float = 1.0e-5
    """…or when J decreased by less than rel_cost_tol · max(1, |J|) over ``past`` iterations."""
    past: int = 3
    """Iterations spanned by the relative cost-decrease test."""
    max_linesearch: int = 40
    """Largest number of trial steps of one line search."""
    check_samples: int = 32
    """Samples per piece of the dense check after the solve."""
    feasibility_tol: float = 2.0e-2
    """A solution is feasible when the dense check's largest violation is ≤ this (units as
    above)."""
    newton_damping: float = 1.0e-6
    """Smallest eigenvalue kept by the torch solver's modified Newton step (relative to the
    largest)."""


def penalty_limits(limits: Limits, options: SolverOptions) -> Limits:
    """The limits the penalty uses: ``limits`` tightened by ``options.limit_margin`` (m):
    v_max, a_max, thrust_max and tilt_max_deg times (1 − m), thrust_min times (1 + m). The one
    place of this rule (numpy, torch and the kernels' parameters all take it from here)."""
    m = float(options.limit_margin)
    return Limits(v_max=limits.v_max * (1.0 - m), a_max=limits.a_max * (1.0 - m),
                  thrust_min=limits.thrust_min * (1.0 + m),
                  thrust_max=limits.thrust_max * (1.0 - m),
                  tilt_max_deg=limits.tilt_max_deg * (1.0 - m))
