"""Planners of the closed loop: the :class:`~e2eplan.sim.planners.base.Planner` protocol, its
shared types, and the classical map-based planner (:mod:`e2eplan.sim.planners.classical`)."""

from e2eplan.sim.planners.base import (PLANNERS, PlanOutcome, Planner, PlannerBase, PlannerKind, Stopwatch,
                                       Trajectory, VehicleState, local_goal, state_in_planning,
                                       trajectory_from_planning)

__all__ = ["PLANNERS", "PlanOutcome", "Planner", "PlannerBase", "PlannerKind", "Stopwatch", "Trajectory",
           "VehicleState", "local_goal", "state_in_planning", "trajectory_from_planning"]
