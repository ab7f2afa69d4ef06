"""A fast constructive solver: multi-start constructive plans in S_d, re-timed in continuous time.

Every start of `planner.discrete.construction` gives a trajectory of S_d; each becomes an
implementation (`planner.discrete.to_plan`), is re-timed (`planner.solvers.retime`) and checked;
the best verified plan wins. It needs no incumbent and takes about a second and
a half on `arl-corridor`, so it can open a chain or close one.

Without an incumbent it runs until it has a plan, whatever its budget: it is
what a chain falls back on. Handed one, it stops at its deadline between its
pieces of work (the sampled system, ~0.5 s; each start, ~0.3 s; each plan's
re-timing and check, ~0.1 s) and reports the timeout, so a chain that holds a
plan is not held up by it.
"""

from __future__ import annotations

from dataclasses import dataclass

from planner.discrete.construction import iter_candidates
from planner.discrete.system import build_sampled_system
from planner.discrete.to_plan import trajectory_to_plan
from planner.model.errors import InfeasibleError, PlanningError, SolverTimeout, VerificationFailed
from planner.model.plan import Plan
from planner.model.problem import PlanningProblem
from planner.solvers.api import Budget, SolverResult, verified
from planner.solvers.retime import retime

__all__ = ["GreedySolver"]


@dataclass
class GreedySolver:
    name: str = "greedy"

    def solve(
        self, problem: PlanningProblem, budget: Budget, incumbent: Plan | None = None
    ) -> SolverResult:
        best: SolverResult | None = None

        def over() -> bool:
            return budget.expired() and (best is not None or incumbent is not None)

        system = build_sampled_system(problem)
        failures: list[str] = []
        tried = 0
        for traj in iter_candidates(system) if not over() else ():
            tried += 1
            plan = trajectory_to_plan(traj)
            try:
                plan = retime(plan, problem)
            except PlanningError as exc:
                failures.append(str(exc))
            try:
                report = verified(plan, problem)
            except VerificationFailed as exc:
                failures.append(str(exc))
            else:
                if best is None or plan.mission_time_s < best.plan.mission_time_s:
                    best = SolverResult(plan, report, {"horizon": traj.horizon})
            if over():
                break
        if best is None:
            if over():
                raise SolverTimeout(f"no constructive plan within the budget ({tried} tried)")
            raise InfeasibleError("; ".join(failures) or "no constructive start found a plan")
        return best
