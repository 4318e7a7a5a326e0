"""Planners of the closed loop: the :class:`~e2eplan.sim.planners.base.LoopPlanner` protocol, its
shared types, and the classical map-based planner (:mod:`e2eplan.sim.planners.classical`)."""

from e2eplan.sim.planners.base import (
                                       PLANNERS,
                                       LoopPlanner,
                                       LoopPlannerBase,
                                       PlannerKind,
                                       ReplanOutcome,
                                       Stopwatch,
                                       Trajectory,
                                       VehicleState,
                                       local_goal,
                                       state_in_planning,
                                       trajectory_from_planning,
)

__all__ = ["PLANNERS", "ReplanOutcome", "LoopPlanner", "LoopPlannerBase", "PlannerKind", "Stopwatch", "Trajectory",
           "VehicleState", "local_goal", "state_in_planning", "trajectory_from_planning"]
