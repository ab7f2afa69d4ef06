"""The `Solver` protocol of Algorithm 1, its `Budget` and the check every plan passes.

A solver gets the problem, a `Budget` (a deadline, never a global timer) and
the incumbent plan, and returns a plan that passed the continuous-model check
(`planner.continuous.verify`), or raises a `PlanningError` that says why not.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Protocol

from planner.continuous.verify import VerificationReport, verify
from planner.model.errors import VerificationFailed
from planner.model.plan import Plan
from planner.model.problem import PlanningProblem

__all__ = ["Budget", "Solver", "SolverResult", "verified"]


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
    report = verify(plan, problem.model, problem.start)
    if not report.ok:
        details = "; ".join(v.message for v in report.violations[:5])
        raise VerificationFailed(f"plan failed the continuous-model check: {details}")
    return report
