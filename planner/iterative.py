"""Algorithm 1 (Iterative Planning): a chain of solvers under one compute budget.

Each solver gets the time that is left; a solver's plan replaces the
incumbent only if its objective is no worse (keep-best); every plan in the
chain has passed the continuous-model check, so whatever the chain holds when
the budget runs out can be executed.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from planner.ao import AoSolver
from planner.constructive import ConstructiveSolver
from planner.errors import PlanningError, SolverTimeout
from planner.plan import Plan, SolverRecord
from planner.problem import PlanningProblem
from planner.retime import RetimeSolver
from planner.solvers import Budget, Solver, SolverResult, TdoSolver, verified
from planner.sortie import SortieSolver
from planner.verify import VerificationReport

__all__ = ["IterativeResult", "UnknownSolver", "iterative_plan", "make_solvers"]

log = logging.getLogger(__name__)


class UnknownSolver(ValueError):
    """A solver name in a chain that no solver answers to."""


FIRST_SHARE = 0.7  # of the remaining budget for a solver that others follow

SOLVERS: dict[str, type] = {
    "tdo": TdoSolver,
    "retime": RetimeSolver,
    "ao": AoSolver,
    "greedy": ConstructiveSolver,
    "sortie": SortieSolver,
}


def make_solvers(names: Sequence[str]) -> list[Solver]:
    chain: list[Solver] = []
    for name in names:
        cls = SOLVERS.get(name)
        if cls is None:
            known = ", ".join(sorted(SOLVERS))
            raise UnknownSolver(f"unknown solver {name!r} (known: {known})")
        chain.append(cls())
    return chain


@dataclass(frozen=True)
class IterativeResult:
    plan: Plan  # with the compute records filled in
    report: VerificationReport
    records: tuple[SolverRecord, ...]
    compute_s: float


def iterative_plan(
    problem: PlanningProblem,
    solvers: Sequence[Solver],
    budget: Budget,
    incumbent: Plan | None = None,
    on_plan: Callable[[SolverResult], None] | None = None,
) -> IterativeResult:
    """Run the chain; raise the first solver's error if no solver produced a plan.

    A verified `incumbent` (the shifted plan of the previous step, in Algorithm 2)
    is the starting point: a solver's plan replaces it only if it is no worse.
    """
    t_start = time.monotonic()
    best: SolverResult | None = None
    if incumbent is not None:
        try:
            best = SolverResult(incumbent, verified(incumbent, problem), {"incumbent": True})
        except PlanningError:
            best = None
    records: list[SolverRecord] = []
    first_error: PlanningError | None = None
    for i, solver in enumerate(solvers):
        if budget.expired():
            break
        t0 = time.monotonic()
        # Each solver gets the time that is left; one followed by others keeps some of it
        # for them (once a first plan exists), so the improvement solvers always run.
        share = budget
        if i < len(solvers) - 1:
            share = budget.share(FIRST_SHARE)
        try:
            result = solver.solve(problem, share, best.plan if best else None)
        except PlanningError as exc:
            records.append(SolverRecord(solver.name, None, time.monotonic() - t0, False))
            first_error = first_error or exc
            continue
        except Exception as exc:  # a faulty solver must not cost the incumbent
            log.exception("solver %s failed; keeping the incumbent", solver.name)
            records.append(SolverRecord(solver.name, None, time.monotonic() - t0, False))
            first_error = first_error or PlanningError(f"{solver.name} failed: {exc}")
            continue
        accepted = best is None or result.objective_s <= best.objective_s
        records.append(
            SolverRecord(solver.name, result.objective_s, time.monotonic() - t0, accepted)
        )
        if accepted:
            best = result
            if on_plan is not None:
                on_plan(result)
    if best is None:
        raise first_error or SolverTimeout("no solver ran within the budget")
    total = time.monotonic() - t_start
    plan = best.plan.with_compute(total, records)
    return IterativeResult(plan=plan, report=best.report, records=tuple(records), compute_s=total)
