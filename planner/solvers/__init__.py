"""Solvers of Algorithm 1: the `Solver` protocol and `Budget`, the registry, one module per solver.

`tdo` (Z3 on S_d), `greedy` (constructive plans in S_d, re-timed), `retime`
(continuous re-timing of the incumbent), `ao` (agent-level optimisation in Z3)
and `sortie` (a route search in continuous time). Every plan a solver returns
has passed the continuous-model check.
"""

from planner.solvers.api import Budget, Solver, SolverResult, verified
from planner.solvers.registry import SOLVERS, UnknownSolver, make_solvers

__all__ = [
    "SOLVERS",
    "Budget",
    "Solver",
    "SolverResult",
    "UnknownSolver",
    "make_solvers",
    "verified",
]
