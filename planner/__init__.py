"""The planner: from a fleet's world and state to a plan that passed the continuous-model check.

Layers, each importing only those above it in this list:

- `planner.model`: the problem, the world, transition-system states, the plan file, errors;
- `planner.continuous`: the implementation zeta(t), flight costs and the verifier (Theorem 1);
- `planner.discrete`: the sampled system S_d, its trajectories, the greedy construction;
- `planner.solvers`: the `Solver` protocol, `Budget`, the registry and the solvers;
- `planner.anytime`: Algorithm 1 (`iterative_plan`) and Algorithm 2 (`shrinking_horizon`).
"""

from planner.anytime import IterativeResult, iterative_plan, shift_plan, shrinking_horizon
from planner.continuous import VerificationReport, simulate, verify
from planner.model import (
    InfeasibleError,
    Plan,
    PlanningError,
    PlanningProblem,
    SolverTimeout,
    VerificationFailed,
    World,
)
from planner.solvers import Budget, Solver, SolverResult, UnknownSolver, make_solvers, verified

__all__ = [
    "Budget",
    "InfeasibleError",
    "IterativeResult",
    "Plan",
    "PlanningError",
    "PlanningProblem",
    "Solver",
    "SolverResult",
    "SolverTimeout",
    "UnknownSolver",
    "VerificationFailed",
    "VerificationReport",
    "World",
    "iterative_plan",
    "make_solvers",
    "shift_plan",
    "shrinking_horizon",
    "simulate",
    "verified",
    "verify",
]
