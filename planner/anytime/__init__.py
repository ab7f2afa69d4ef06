"""Anytime planning: Algorithm 1 (a chain of solvers under one budget, keep-best) and
Algorithm 2 (the shrinking-horizon execution that replans every step)."""

from planner.anytime.horizon import ExecutionResult, StepRecord, shift_plan, shrinking_horizon
from planner.anytime.iterative import IterativeResult, SolverNeeds, iterative_plan

__all__ = [
    "ExecutionResult",
    "IterativeResult",
    "SolverNeeds",
    "StepRecord",
    "iterative_plan",
    "shift_plan",
    "shrinking_horizon",
]
