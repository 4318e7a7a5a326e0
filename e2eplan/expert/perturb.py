"""Perturbed starts (issue 19, 3a): more states near the expert's, labelled by the expert itself.

At every recorded position of a train-world episode, ``record_experts.perturbed_per_state``
starts are drawn with the position kept and a new velocity, acceleration and yaw, and the
expert plans one step from each (:func:`e2eplan.expert.planner.plan_step`, towards the same
local goal); each verified trajectory is one more row of ``/trajectories`` with ``step = -1``
(:data:`PERTURBED_STEP`), the parent's episode number and ``start_yaw`` the drawn yaw (the
planning frame's heading, which render-dataset turns the camera to).

The draw (world frame; ψ_g the bearing of the local goal from the position):

- velocity: speed s ~ U(0, v_max), horizontal bearing ψ_g + U(−perturb_heading_deg,
  +perturb_heading_deg), elevation U(−perturb_climb_deg, +perturb_climb_deg);
- acceleration: direction uniform on the sphere, magnitude ~ U(0, a_max), redrawn until the
  speed, acceleration, thrust (‖a + g e_z‖ in [thrust_min, thrust_max]) and tilt limits all hold
  (:func:`e2eplan.opt.objective.limit_violations` ≤ 0); zero after ``MAX_TRIES`` draws;
- yaw: the heading rule's (:func:`e2eplan.frames.heading_of` of the new velocity, else the goal
  direction) + U(−perturb_yaw_deg, +perturb_yaw_deg), wrapped to (−π, π].

Each perturbed start draws from its own seed sequence (seed, world, episode, step, j,
:data:`PERTURB_STREAM`), so the rows do not depend on the sharding or the worker count.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from e2eplan.expert.config import RecordExpertsConfig
from e2eplan.expert.grid import OccupancyGrid
from e2eplan.frames import heading_of
from e2eplan.geometry import World
from e2eplan.opt.config import Limits
from e2eplan.opt.objective import limit_violations

PERTURBED_STEP = -1
"""``step`` of a perturbed row in ``/trajectories`` (episode rows count attempts from 0)."""
PERTURB_STREAM = 0x9E57
"""Last entry of a perturbed start's seed sequence (keeps it apart from the episode's streams)."""
MAX_TRIES = 64
"""Acceleration draws before a perturbed start falls back to zero acceleration."""


def perturb_seed(seed: int, world_index: int, episode_index: int, step: int, j: int) -> np.random.SeedSequence:
    """Seed sequence of the j-th perturbed start at recorded step ``step`` of an episode."""
    return np.random.SeedSequence([int(seed), int(world_index), int(episode_index), int(step), int(j), PERTURB_STREAM])


def within_limits(velocity: np.ndarray, acceleration: np.ndarray, limits: Limits) -> bool:
    """Whether (3,) velocity and acceleration satisfy every dynamic limit (the optimizer's violations ≤ 0)."""
    viol = limit_violations(np.asarray(velocity)[None], np.asarray(acceleration)[None], limits)
    return all(float(v[0]) <= 0.0 for v in viol.values())


def wrap_angle(angle: float) -> float:
    """Angle (rad) wrapped to (−π, π]."""
    a = math.remainder(float(angle), 2.0 * math.pi)
    return math.pi if a == -math.pi else a


def draw_start(rng: np.random.Generator, position: np.ndarray, local_goal: np.ndarray, limits: Limits,
               cfg: RecordExpertsConfig) -> tuple[np.ndarray, float]:
    """A perturbed start at ``position`` (3,) world → (head (3, 3) rows p, v, a; yaw rad); see the module docstring."""
    to_goal = np.asarray(local_goal, dtype=np.float64) - position
    bearing = math.atan2(to_goal[1], to_goal[0]) if math.hypot(to_goal[0], to_goal[1]) > 1e-9 else 0.0
    speed = rng.uniform(0.0, limits.v_max)
    psi = bearing + math.radians(rng.uniform(-cfg.perturb_heading_deg, cfg.perturb_heading_deg))
    elev = math.radians(rng.uniform(-cfg.perturb_climb_deg, cfg.perturb_climb_deg))
    v = speed * np.array([math.cos(elev) * math.cos(psi), math.cos(elev) * math.sin(psi), math.sin(elev)])
    a = np.zeros(3)
    for _ in range(MAX_TRIES):
        d = rng.normal(size=3)
        n = float(np.linalg.norm(d))
        cand = rng.uniform(0.0, limits.a_max) * d / n if n > 1e-12 else np.zeros(3)
        if within_limits(v, cand, limits):
            a = cand
            break
    yaw = wrap_angle(heading_of(v, to_goal) + math.radians(rng.uniform(-cfg.perturb_yaw_deg, cfg.perturb_yaw_deg)))
    return np.stack([np.asarray(position, dtype=np.float64), v, a]), yaw


@dataclass
class PerturbedResult:
    """The verified perturbed steps of one episode, in (recorded step, j) order."""

    steps: list = field(default_factory=list)
    """:class:`~e2eplan.expert.planner.Step` of each verified perturbed start."""
    start_yaw: list[float] = field(default_factory=list)
    """Drawn yaw (the planning frame's heading) of each."""
    failures: Counter = field(default_factory=Counter)
    """Failed perturbed starts by reason (:data:`e2eplan.expert.planner.FAILURE_REASONS`)."""
    attempted: int = 0
    """Perturbed starts planned."""


def perturb_episode(world: World, grid: OccupancyGrid, cfg: RecordExpertsConfig, settings, episode, world_index: int,
                    episode_index: int, timings: dict[str, float] | None = None) -> PerturbedResult:
    """``cfg.perturbed_per_state`` expert steps from perturbed starts at each recorded step of
    ``episode`` (an :class:`~e2eplan.expert.planner.EpisodeResult`), towards that step's local goal."""
    from e2eplan.expert.planner import plan_step

    out = PerturbedResult()
    for step, attempt, local in zip(episode.steps, episode.step_index, episode.local_goal):
        for j in range(cfg.perturbed_per_state):
            rng = np.random.default_rng(perturb_seed(cfg.seed, world_index, episode_index, attempt, j))
            head, yaw = draw_start(rng, step.head[0], local, settings.limits, cfg)
            out.attempted += 1
            result = plan_step(world, grid, cfg, settings, head, local, timings)
            if result.step is None:
                out.failures[result.reason] += 1
                continue
            out.steps.append(result.step)
            out.start_yaw.append(yaw)
    return out
