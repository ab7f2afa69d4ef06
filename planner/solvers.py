"""The `Solver` protocol of Algorithm 1 and the team-level solver (TDO).

A solver gets the problem, a `Budget` (a deadline, never a global timer) and
the incumbent plan, and returns a plan that passed the continuous-model check
(`planner.verify`), or raises a `PlanningError` that says why not.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Protocol

from planner.build import trajectory_to_plan
from planner.discrete import DiscreteTrajectory
from planner.errors import InfeasibleError, PlanningError, SolverTimeout, VerificationFailed
from planner.greedy import construct_candidates
from planner.plan import Plan
from planner.problem import PlanningProblem
from planner.sampling import build_sampled_system
from planner.tdo import solve_tdo
from planner.verify import VerificationReport, verify

__all__ = ["Budget", "Solver", "SolverResult", "TdoSolver", "verified"]


@dataclass(frozen=True, slots=True)
class Budget:
    """A compute deadline on the monotonic clock, and an optional stop signal.

    Setting `stop` (from any thread) ends the budget at once: the anytime
    property of Algorithm 1 is that the chain then returns its incumbent.
    """

    deadline: float
    stop: threading.Event | None = None

    @staticmethod
    def seconds(s: float, stop: threading.Event | None = None) -> Budget:
        return Budget(time.monotonic() + s, stop)

    def share(self, fraction: float) -> Budget:
        """The first `fraction` of what is left, with the same stop signal."""
        return Budget(time.monotonic() + fraction * self.remaining(), self.stop)

    def first(self, seconds: float) -> Budget:
        """The first `seconds` of what is left (at most all of it), with the same stop signal."""
        return Budget(min(self.deadline, time.monotonic() + max(0.0, seconds)), self.stop)

    def stopped(self) -> bool:
        return self.stop is not None and self.stop.is_set()

    def remaining(self) -> float:
        if self.stopped():
            return 0.0
        return max(0.0, self.deadline - time.monotonic())

    def expired(self) -> bool:
        return self.remaining() <= 0.0


@dataclass(frozen=True)
class SolverResult:
    plan: Plan
    report: VerificationReport
    info: dict[str, object] = field(default_factory=dict)

    @property
    def objective_s(self) -> float:
        """f_S: the time of the final state (Definition "Objective Function")."""
        return self.plan.mission_time_s


class Solver(Protocol):
    name: str

    def solve(
        self, problem: PlanningProblem, budget: Budget, incumbent: Plan | None = None
    ) -> SolverResult: ...


def verified(plan: Plan, problem: PlanningProblem) -> VerificationReport:
    """The continuous-model check; raises `VerificationFailed` with every violation."""
    report = verify(plan, problem.fleet, problem.world, problem.start)
    if not report.ok:
        details = "; ".join(v.message for v in report.violations[:5])
        raise VerificationFailed(f"plan failed the continuous-model check: {details}")
    return report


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
    from planner.retime import retime  # retime builds on this module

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
