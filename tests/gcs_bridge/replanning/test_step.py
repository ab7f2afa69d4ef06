"""The live loop's planning step: its reserve, and Algorithm 1's learned needs from step to step."""

from __future__ import annotations

import asyncio
from concurrent.futures import ThreadPoolExecutor

import pytest
import yaml

from gcs_bridge.replanning.loop import LiveLoop
from gcs_bridge.replanning.step import StepRequest, plan_step, planning_reserve
from planner.anytime.iterative import SolverNeeds
from planner.model.plan import Plan
from planner.model.problem import PlanningProblem
from tests.paths import DATA
from vehicle_models.fleet import FleetConfig, parse_fleet


@pytest.fixture(scope="module")
def tiny():
    fleet = parse_fleet(yaml.safe_load((DATA / "tiny.yaml").read_text()), "tiny.yaml")
    return PlanningProblem.from_fleet(fleet), Plan.loads((DATA / "tiny-plan.json").read_text())


def test_a_need_sent_with_the_request_skips_the_solver(tiny):
    """With the shifted incumbent held, a solver known to need more than the step is not run."""
    problem, plan = tiny
    needs = SolverNeeds(seconds={"greedy": (100.0, 1.0)})
    req = StepRequest(problem, ("greedy",), 2.0, plan, 0.0, needs)
    res = plan_step(req)
    assert res.error is None and res.plan is not None
    assert [(r.name, r.objective_s) for r in res.records] == [("greedy", None)]
    assert res.plan.mission_time_s == pytest.approx(res.shifted_s)
    assert res.needs is not None and res.needs.need_s("greedy") == pytest.approx(100.0)


def test_the_loop_sends_its_needs_and_keeps_what_the_worker_learned(tiny):
    problem, _ = tiny
    loop = LiveLoop(
        None,  # type: ignore[arg-type]  # _solve touches only the pool and the needs
        problem,
        ThreadPoolExecutor(1),
        solvers=("greedy",),
        first_budget_s=5.0,
        step_budget_s=5.0,
        step_s=300.0,
    )
    loop.needs = SolverNeeds(seconds={"greedy": (100.0, 1.0)})
    # No plan is held, so greedy runs whatever it needs, returns in far less and says so.
    res = asyncio.run(loop._solve(StepRequest(problem, ("greedy",), 5.0)))
    assert res.plan is not None
    assert loop.needs is res.needs
    assert loop.needs.need_s("greedy") < 10.0


def test_planning_reserve_adds_the_margin_to_the_reserve(mavlink_fleet: FleetConfig):
    """The live planner plans with the file's reserve plus the execution margin."""
    fraction = planning_reserve(mavlink_fleet, 0.12)
    problem = PlanningProblem.from_fleet(mavlink_fleet, reserve_fraction=fraction)
    uav = mavlink_fleet.vehicle("uav1")
    want = mavlink_fleet.reserve_j(uav) + 0.12 * uav.battery_j
    assert problem.agent("uav1").reserve_j == pytest.approx(want)
