"""TDO as a `Solver`: Z3 on the sampled system S_d, warm-started by a constructive plan."""

from __future__ import annotations

import time
from dataclasses import dataclass

from planner.discrete.construction import construct_candidates
from planner.discrete.system import build_sampled_system
from planner.discrete.to_plan import trajectory_to_plan
from planner.discrete.trajectory import DiscreteTrajectory
from planner.model.errors import InfeasibleError, PlanningError, SolverTimeout, VerificationFailed
from planner.model.plan import Plan
from planner.model.problem import PlanningProblem
from planner.solvers.api import Budget, SolverResult, verified
from planner.solvers.retime import retime
from planner.solvers.tdo.search import solve_tdo

__all__ = ["TdoSolver"]


@dataclass
class TdoSolver:
    """Team-level discrete optimisation: Z3 on S_d, warm-started by a constructive plan.

    Only Z3's search can stop at any moment. Before it, the sampled system and the
    constructive start (~1.3 s on arl-corridor) must be built; after it, TDO's plan is
    checked. The search therefore ends early by about what checking the warm start's plan
    took, and once the budget has ended TDO starts no more work that an incumbent makes
    unnecessary.
    """

    name: str = "tdo"
    seed: int = 0

    def solve(
        self, problem: PlanningProblem, budget: Budget, incumbent: Plan | None = None
    ) -> SolverResult:
        if budget.expired():
            raise SolverTimeout("TDO was given no time")
        system = build_sampled_system(problem)
        if budget.stopped() or (budget.expired() and incumbent is not None):
            raise SolverTimeout("the budget ended while TDO built its sampled system")
        warm: DiscreteTrajectory | None
        try:
            warm = construct_candidates(system)[0]
        except InfeasibleError:
            warm = None
        info: dict[str, object] = {}
        t_check = time.monotonic()
        warm_checked = None if warm is None else _checked(warm, problem, info)
        headroom = CHECK_HEADROOM * (time.monotonic() - t_check)
        tdo_checked: tuple[SolverResult | None, str | None] | None = None
        try:
            result = solve_tdo(
                system,
                budget.deadline - headroom,
                warm=warm,
                seed=self.seed,
                stopped=budget.stopped,
            )
            if result.trajectory is not warm:
                tdo_checked = _checked(result.trajectory, problem, info)
            info["horizon"] = result.horizon
            info["proven_optimal"] = result.proven_optimal
            info["checks"] = [(c.horizon, c.result, round(c.seconds, 2)) for c in result.checks]
        except PlanningError:
            if warm is None:
                raise
        if warm is not None:
            info.setdefault("horizon", warm.horizon)
        # TDO's own plan first: it wins a tie with the warm start.
        best: SolverResult | None = None
        failures: list[str] = []
        for checked in (tdo_checked, warm_checked):
            if checked is None:
                continue
            res, failure = checked
            if res is None:
                failures.append(str(failure))
            elif best is None or res.objective_s < best.objective_s:
                best = res
        if best is None:
            raise VerificationFailed("; ".join(failures))
        return best


CHECK_HEADROOM = 2.0  # times the warm start's check, kept back from Z3 for checking TDO's plan


def _checked(
    traj: DiscreteTrajectory, problem: PlanningProblem, info: dict[str, object]
) -> tuple[SolverResult | None, str | None]:
    """A trajectory's plan with its report, or why it failed the continuous-model check.

    A plan that fails on its timing alone (a step-0 flight squeezed behind a take-off
    window from the start's pad, say) gets one re-timing on the same geometry.
    """
    plan = trajectory_to_plan(traj)
    try:
        return SolverResult(plan, verified(plan, problem), info), None
    except VerificationFailed as exc:
        failure = str(exc)
    try:
        plan = retime(plan, problem)
        return SolverResult(plan, verified(plan, problem), {**info, "retimed": True}), None
    except PlanningError:
        return None, failure
