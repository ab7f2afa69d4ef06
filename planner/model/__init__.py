"""What a plan is about: the problem, the world, transition-system states, the plan file, errors.

Nothing here solves or simulates; every other layer of the planner builds on it.
"""

from planner.model.errors import InfeasibleError, PlanningError, SolverTimeout, VerificationFailed
from planner.model.plan import Breakpoint, Plan, PlanFormatError, TaskSitePoint, VehiclePlan
from planner.model.problem import Agent, PlanningProblem
from planner.model.transition import SystemState, VehicleState
from planner.model.world import RoadNetwork, World

__all__ = [
    "Agent",
    "Breakpoint",
    "InfeasibleError",
    "Plan",
    "PlanFormatError",
    "PlanningError",
    "PlanningProblem",
    "RoadNetwork",
    "SolverTimeout",
    "SystemState",
    "TaskSitePoint",
    "VehiclePlan",
    "VehicleState",
    "VerificationFailed",
    "World",
]
