"""AO: never worse than its incumbent, always verified, and the incumbent is a feasible point."""

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner.anytime.iterative import iterative_plan
from planner.continuous.verify import verify
from planner.model.errors import PlanningError
from planner.model.plan import Plan
from planner.model.problem import PlanningProblem
from planner.solvers.ao import AoModel, AoNeedsIncumbent, AoSolver, ao_tasks
from planner.solvers.api import Budget
from planner.solvers.registry import make_solvers
from planner.solvers.tdo import TdoSolver
from tests.paths import ROOT
from tests.planner.scenarios import small_fleet
from vehicle_models.fleet import load_fleet


@pytest.fixture(scope="module")
def corridor():
    problem = PlanningProblem.from_fleet(load_fleet(ROOT / "configs/fleet.yaml"))
    return problem, TdoSolver().solve(problem, Budget.seconds(5)).plan


def test_needs_an_incumbent(corridor):
    """Without an incumbent AO raises a PlanningError that says so."""
    problem, _ = corridor
    with pytest.raises(AoNeedsIncumbent, match="AO needs an incumbent"):
        AoSolver().solve(problem, Budget.seconds(1))
    assert issubclass(AoNeedsIncumbent, PlanningError)


def test_incumbent_order_is_a_feasible_point(corridor):
    """Theorem 3: each UAV's model with the incumbent's arcs fixed is sat within f(incumbent)."""
    problem, incumbent = corridor
    for task in ao_tasks(problem, incumbent):
        assert task.route is not None, f"{task.uav}: incumbent not read as a route"
        model = AoModel(task)
        fixed = model.fix_route(task.route)
        assert model.check(task.ceiling_s, 30.0, fixed) == "sat", task.uav
        route = model.route()
        assert route.bound_s <= incumbent.mission_time_s + 1e-6


def test_corridor_never_worse_and_verified(corridor):
    """On arl-corridor AO returns a verified plan no worse than TDO's; all timelines end at T."""
    problem, incumbent = corridor
    result = AoSolver().solve(problem, Budget.seconds(14), incumbent)
    plan = result.plan
    assert verify(plan, problem.model).ok
    assert plan.mission_time_s <= incumbent.mission_time_s
    assert all(abs(v.end_time - plan.mission_time_s) < 1e-6 for v in plan.vehicles)
    assert verify(Plan.loads(plan.dumps()), problem.model).ok  # the file, too
    gain = incumbent.mission_time_s - plan.mission_time_s
    print(
        f"AO on arl-corridor: {incumbent.mission_time_s:.0f} s -> {plan.mission_time_s:.0f} s "
        f"({100 * gain / incumbent.mission_time_s:.1f} %)"
    )


@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 50), strict=st.booleans())
def test_small_scenarios_never_worse_and_verified(seed, strict):
    """On generated scenarios AO's plan is verified and its objective is at most the incumbent's."""
    problem = PlanningProblem.from_fleet(small_fleet(seed, strict=strict))
    incumbent = TdoSolver().solve(problem, Budget.seconds(3)).plan
    result = AoSolver().solve(problem, Budget.seconds(5), incumbent)
    assert verify(result.plan, problem.model).ok
    assert result.objective_s <= incumbent.mission_time_s


def test_chain_records_tdo_and_ao():
    """Algorithm 1 with [tdo, ao] records both solvers and keeps the best verified plan."""
    problem = PlanningProblem.from_fleet(small_fleet(3))
    result = iterative_plan(problem, make_solvers(["tdo", "ao"]), Budget.seconds(10))
    names = [r.name for r in result.records]
    assert names == ["tdo", "ao"]
    assert result.report.ok
    tdo = result.records[0].objective_s
    assert tdo is not None and result.plan.mission_time_s <= tdo
