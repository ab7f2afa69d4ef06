"""A fast constructive solver: multi-start constructive plans in S_d, re-timed in continuous time.

Every start of `planner.greedy` gives a trajectory of S_d; each becomes an
implementation (`planner.build`), is re-timed (`planner.retime`) and checked;
the best verified plan wins. It needs no incumbent and takes about a second on
`arl-corridor`, so it can open a chain or close one.
"""

from __future__ import annotations

from dataclasses import dataclass

from planner.build import trajectory_to_plan
from planner.errors import InfeasibleError, PlanningError, VerificationFailed
from planner.greedy import construct_candidates
from planner.plan import Plan
from planner.problem import PlanningProblem
from planner.retime import retime
from planner.sampling import build_sampled_system
from planner.solvers import Budget, SolverResult, verified

__all__ = ["ConstructiveSolver"]


@dataclass
class ConstructiveSolver:
    name: str = "greedy"

    def solve(
        self, problem: PlanningProblem, budget: Budget, incumbent: Plan | None = None
    ) -> SolverResult:
        system = build_sampled_system(problem)
        best: SolverResult | None = None
        failures: list[str] = []
        for traj in construct_candidates(system):
            if budget.expired() and best is not None:
                break
            plan = trajectory_to_plan(traj)
            try:
                plan = retime(plan, problem)
            except PlanningError as exc:
                failures.append(str(exc))
            try:
                report = verified(plan, problem)
            except VerificationFailed as exc:
                failures.append(str(exc))
                continue
            if best is None or plan.mission_time_s < best.plan.mission_time_s:
                best = SolverResult(plan, report, {"horizon": traj.horizon})
        if best is None:
            raise InfeasibleError("; ".join(failures) or "no constructive plan")
        return best
