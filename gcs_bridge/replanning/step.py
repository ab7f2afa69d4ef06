"""One step of Algorithm 2 as a worker-process job: plan, shift the incumbent, check both.

The live loop sends a `StepRequest` (the problem from the fleet's state, the
chain, the budget, the incumbent and its plan time now) to a process pool;
`plan_step` runs Algorithm 1 there and returns the new plan, the shifted
incumbent's remaining time (if it still passes the continuous-model check)
and the chain's records.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

from planner.anytime.horizon import shift_plan
from planner.anytime.iterative import SolverNeeds, iterative_plan
from planner.model.errors import PlanningError
from planner.model.plan import Plan, SolverRecord
from planner.model.problem import PlanningProblem
from planner.solvers.api import Budget, verified
from planner.solvers.registry import make_solvers
from vehicle_models.fleet import FleetConfig

__all__ = ["StepRequest", "StepResult", "plan_step", "planning_reserve", "warm_up"]

log = logging.getLogger(__name__)


def planning_reserve(fleet: FleetConfig, margin_fraction: float) -> float:
    """The reserve the live planner plans with: the file's reserve plus an execution margin.

    The paper's model takes off and lands in no time; a real copter (and the mock)
    climbs to cruise altitude and descends again, and may hover over a rendezvous
    until the UGV is there. The margin keeps that energy in hand.
    """
    return min(0.9, fleet.planner.reserve_fraction + margin_fraction)


@dataclass(frozen=True)
class StepRequest:
    problem: PlanningProblem
    solvers: tuple[str, ...]
    budget_s: float
    incumbent: Plan | None = None
    shift_s: float = 0.0  # the incumbent's plan time at the moment of this request
    # What each solver needed in the earlier steps: the worker's chain is new every step,
    # so Algorithm 1's learned needs travel with the request and come back with the result.
    needs: SolverNeeds | None = None


@dataclass(frozen=True)
class StepResult:
    plan: Plan | None
    shifted_s: float | None  # remaining objective of the shifted incumbent, if it verified
    records: tuple[SolverRecord, ...]
    compute_s: float
    error: str | None = None
    needs: SolverNeeds | None = None  # updated with this step's runs


def plan_step(req: StepRequest) -> StepResult:
    """One step of Algorithm 2, in a worker process: new plan, shifted incumbent, both checked."""
    t0 = time.monotonic()
    budget = Budget.seconds(req.budget_s)  # the shifted incumbent's check is part of the step
    needs = req.needs if req.needs is not None else SolverNeeds()
    shifted_s = None
    shifted: Plan | None = None
    if req.incumbent is not None:
        try:
            sites = [s.id for s in req.problem.sites]
            shifted = shift_plan(req.incumbent, req.problem, req.shift_s, sites)
            verified(shifted, req.problem)
            shifted_s = shifted.mission_time_s
        except (PlanningError, ValueError) as exc:
            log.info("shifted incumbent dropped: %s", exc)
            shifted = None
    try:
        chain = make_solvers(req.solvers)
        # The shifted incumbent seeds the chain, so re-timing and AO can improve it even
        # when the constructive solvers find nothing from a mid-mission state.
        seed = shifted if shifted_s is not None else None
        result = iterative_plan(req.problem, chain, budget, incumbent=seed, needs=needs)
        verified(result.plan, req.problem)  # the chain checks; never upload on its word alone
    except PlanningError as exc:
        return StepResult(None, shifted_s, (), time.monotonic() - t0, str(exc), needs)
    return StepResult(result.plan, shifted_s, result.records, time.monotonic() - t0, None, needs)


def warm_up() -> bool:
    """Import the planner in the worker before the first real request."""
    return True
