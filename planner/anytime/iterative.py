"""Algorithm 1 (Iterative Planning): a chain of solvers under one compute budget.

Each solver gets the time that is left; a solver's plan replaces the
incumbent only if its objective is no worse (keep-best); every plan in the
chain has passed the continuous-model check, so whatever the chain holds when
the budget runs out can be executed.

Not every solver can stop at any moment: TDO and the constructive solver first
build the sampled system and the constructive starts, and re-timing runs to
its end. Once the chain holds a plan, a solver is started only if what it is
given covers what it needs to return one (`SolverNeeds`, learned from its
earlier runs in the same chain), and the solvers before it leave it that
time, so the chain ends within its budget instead of after it.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from planner.continuous.verify import VerificationReport
from planner.model.errors import PlanningError, SolverTimeout
from planner.model.plan import Plan, SolverRecord
from planner.model.problem import PlanningProblem
from planner.solvers.api import Budget, Solver, SolverResult, verified

__all__ = ["IterativeResult", "SolverNeeds", "iterative_plan"]

log = logging.getLogger(__name__)


FIRST_SHARE = 0.7  # of the remaining budget for a solver that others follow
# A solver that returns more than OVERRUN_S, and more than OVERRUN_SHARE of its time, after
# its budget could not return sooner; less is the slop of one that stops on its budget (a Z3
# timeout, a final check). It is also the slack kept for that slop.
OVERRUN_S = 0.1
OVERRUN_SHARE = 0.1
MIN_SAMPLE_S = 0.2  # a shorter run says little about how loaded the machine is


@dataclass
class SolverNeeds:
    """How long each solver of a chain needs to return a plan, learned from its runs.

    A run that overran its budget (by more than `OVERRUN_S` and `OVERRUN_SHARE` of it)
    measured what the solver needs: it could not return sooner. A later run that
    returned sooner than that lowers it. Other processes share the cores, so a need is
    kept with the machine's slowdown at the time (wall over CPU time of this process
    and its workers, at least 1) and scaled by the slowdown now: a solver skipped under
    load runs again once the load is gone. A solver that stops on its budget (TDO's
    search, AO's rounds) needs nothing.
    """

    seconds: dict[str, tuple[float, float]] = field(default_factory=dict)  # (wall, slowdown)
    slowdown: float = 1.0
    # Wall and CPU seconds of runs not yet in `slowdown`.
    _sample: tuple[float, float] = field(default=(0.0, 0.0), init=False, repr=False)

    def need_s(self, name: str) -> float:
        wall, then = self.seconds.get(name, (0.0, 1.0))
        return wall * self.slowdown / then

    def observe(self, name: str, given_s: float, wall_s: float, cpu_s: float) -> None:
        """One run of `name`: it was given `given_s` and returned after `wall_s`."""
        # Short runs (a re-timing takes ~20 ms) are pooled until they say something.
        wall, cpu = self._sample[0] + wall_s, self._sample[1] + cpu_s
        self._sample = (wall, cpu)
        if wall >= MIN_SAMPLE_S:
            if cpu > 0.0:
                self.slowdown = max(1.0, wall / cpu)
            self._sample = (0.0, 0.0)
        overran = wall_s - given_s > max(OVERRUN_S, OVERRUN_SHARE * given_s)
        if overran or (name in self.seconds and wall_s < self.need_s(name)):
            self.seconds[name] = (wall_s, self.slowdown)


def _cpu_s() -> float:
    """CPU seconds of this process and of its finished workers (AO's process pool)."""
    children = os.times()
    return time.process_time() + children.children_user + children.children_system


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
    needs: SolverNeeds | None = None,
) -> IterativeResult:
    """Run the chain; raise the first solver's error if no solver produced a plan.

    A verified `incumbent` (the shifted plan of the previous step, in Algorithm 2)
    is the starting point: a solver's plan replaces it only if it is no worse.
    `needs` carries what the solvers needed in earlier runs of the same chain (the
    steps of Algorithm 2); it is updated with this run.
    """
    t_start = time.monotonic()
    needs = needs if needs is not None else SolverNeeds()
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
        share = _share(budget, solvers[i + 1 :], needs, best is not None)
        given = share.remaining()
        if best is not None and needs.need_s(solver.name) > given + OVERRUN_S:
            # It could not return within what it is given: the incumbent stays.
            log.info(
                "skipping %s: needs %.1f s, given %.1f s",
                solver.name,
                needs.need_s(solver.name),
                given,
            )
            records.append(SolverRecord(solver.name, None, 0.0, False))
            continue
        t0, cpu0 = time.monotonic(), _cpu_s()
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
        finally:
            needs.observe(solver.name, given, time.monotonic() - t0, _cpu_s() - cpu0)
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


def _share(budget: Budget, later: Sequence[Solver], needs: SolverNeeds, have_plan: bool) -> Budget:
    """What a solver gets of the budget.

    The last one gets all that is left; one that others follow gets FIRST_SHARE of it
    (so the improvement solvers always run) and, once a plan is held, no more than
    leaves each later solver what it needs, plus OVERRUN_S for this one's slop.
    """
    if not later:
        return budget
    left = budget.remaining()
    seconds = FIRST_SHARE * left
    if have_plan:
        wanted = [needs.need_s(s.name) for s in later]
        seconds = min(seconds, left - sum(w + OVERRUN_S for w in wanted if w > 0.0))
    return budget.first(seconds)
