"""Re-timing and Algorithm 2: never worse, always verified, every site visited."""

import pytest

from planner.anytime.horizon import shift_plan, shrinking_horizon
from planner.anytime.iterative import iterative_plan
from planner.continuous.implementation import simulate
from planner.continuous.verify import verify
from planner.model.problem import PlanningProblem
from planner.solvers.api import Budget
from planner.solvers.registry import make_solvers
from planner.solvers.retime import retime
from planner.solvers.tdo import TdoSolver
from tests.paths import ROOT
from tests.planner.scenarios import small_fleet
from vehicle_models.fleet import load_fleet


@pytest.fixture(scope="module")
def corridor():
    problem = PlanningProblem.from_fleet(load_fleet(ROOT / "configs/fleet.yaml"))
    return problem, TdoSolver().solve(problem, Budget.seconds(3)).plan


def test_retime_is_verified_and_not_worse(corridor):
    """Re-timing the TDO plan keeps every site and the checks, and ends no later."""
    problem, tdo = corridor
    fast = retime(tdo, problem)
    report = verify(fast, problem.model)
    assert report.ok, report.violations
    assert fast.mission_time_s <= tdo.mission_time_s
    assert set(report.visit_times) >= {s.id for s in problem.sites}


@pytest.mark.parametrize("seed", range(3))
def test_retime_on_small_scenarios(seed):
    """On generated maps re-timing verifies and never loses time."""
    problem = PlanningProblem.from_fleet(small_fleet(seed))
    tdo = TdoSolver().solve(problem, Budget.seconds(2)).plan
    fast = retime(tdo, problem)
    assert verify(fast, problem.model).ok
    assert fast.mission_time_s <= tdo.mission_time_s + 1e-6


def test_shifted_incumbent_stays_feasible(corridor):
    """Theorem 3 in practice: the incumbent shifted by a step verifies for the sites left."""
    problem, tdo = corridor
    sim = simulate(tdo, problem.model)
    left = [s.id for s in problem.sites if sim.visit_times.get(s.id, 1e9) > 300]
    shifted = shift_plan(tdo, problem, 300.0, left)
    assert verify(shifted, problem.model).ok
    assert shifted.mission_time_s <= tdo.mission_time_s - 300 + 1e-3


def test_chain_keeps_best(corridor):
    """tdo then retime: both recorded; the result is the better one.

    The budget leaves retime (a fraction of a second) its 30 % even when a loaded
    machine makes TDO overrun its share.
    """
    problem, _ = corridor
    result = iterative_plan(problem, make_solvers(["tdo", "retime"]), Budget.seconds(12))
    assert [r.name for r in result.records] == ["tdo", "retime"]
    objectives = [r.objective_s for r in result.records if r.objective_s is not None]
    assert result.plan.mission_time_s == min(objectives)


@pytest.mark.slow
def test_shrinking_horizon_completes_on_corridor():
    """Algorithm 2 on arl-corridor reaches every site visited and every UAV landed, verified."""
    problem = PlanningProblem.from_fleet(load_fleet(ROOT / "configs/fleet.yaml"))
    result = shrinking_horizon(problem, make_solvers(["tdo", "retime"]), step_s=300, budget_s=2)
    report = verify(result.executed, problem.model)
    assert report.ok, report.violations
    assert set(report.visit_times) >= {s.id for s in problem.sites}
    assert result.steps[0].sites_left == len(problem.sites)


@pytest.mark.parametrize("seed", range(2))
def test_shrinking_horizon_on_small_scenarios(seed):
    """Algorithm 2 on small generated maps finishes with a verified executed plan."""
    problem = PlanningProblem.from_fleet(small_fleet(seed))
    result = shrinking_horizon(problem, make_solvers(["tdo", "retime"]), step_s=300, budget_s=1.5)
    assert verify(result.executed, problem.model).ok


@pytest.mark.parametrize("seed", range(2))
def test_steps_never_end_inside_a_landing_or_take_off_window(seed):
    """Ground rules: a state carries no memory of a landing under way, so Algorithm 2's steps
    run on to the window's end; the executed plan of short steps is verified."""
    problem = PlanningProblem.from_fleet(small_fleet(seed, strict=True))
    result = shrinking_horizon(problem, make_solvers(["greedy", "sortie"]), step_s=60, budget_s=1.5)
    report = verify(result.executed, problem.model)
    assert report.ok, report.violations
    sim = simulate(result.executed, problem.model)
    windows = [w for u in sim.uav_specs for ph in sim.ground_phases(u) for w in ph.windows]
    assert windows  # the UAVs did land and take off
    for step in result.steps:
        assert not [(lo, hi) for lo, hi in windows if lo + 1e-6 < step.t_s < hi - 1e-6]
