"""TDO: verified plans on arl-corridor and generated scenarios, and distinct failure outcomes."""

import threading
import time

import pytest

from planner.anytime.iterative import iterative_plan
from planner.continuous.verify import verify
from planner.discrete.construction import construct_discrete
from planner.discrete.system import build_sampled_system
from planner.discrete.trajectory import transition_errors
from planner.model.errors import InfeasibleError, SolverTimeout
from planner.model.problem import PlanningProblem
from planner.solvers.api import Budget
from planner.solvers.registry import make_solvers
from planner.solvers.tdo import TdoSolver
from planner.solvers.tdo.encoding import _Model
from planner.solvers.tdo.search import solve_tdo
from tests.paths import ROOT
from tests.planner.scenarios import small_fleet, unreachable_doc
from vehicle_models.fleet import load_fleet, parse_fleet


@pytest.fixture(scope="module")
def corridor():
    return PlanningProblem.from_fleet(load_fleet(ROOT / "configs/fleet.yaml"))


def test_constructive_plan_is_in_td(corridor):
    """The warm start is an execution trajectory of S_d that stands on every site."""
    system = build_sampled_system(corridor)
    traj = construct_discrete(system)
    assert transition_errors(traj) == []
    assert set(traj.visited_sites()) == set(system.site_node)


def test_corridor_plan_verifies(corridor):
    """TDO on arl-corridor returns a plan that passes the continuous-model check."""
    result = TdoSolver().solve(corridor, Budget.seconds(8))
    report = verify(result.plan, corridor.model)
    assert report.ok, report.violations
    assert set(report.visit_times) >= {s.id for s in corridor.sites}
    assert result.plan.mission_time_s <= 120 * 60  # the paper's TDO: 120 min


@pytest.mark.parametrize("seed", range(4))
def test_small_scenarios_verify(seed):
    """On generated maps the TDO plan is verified and Z3's trajectories stay in T_d."""
    problem = PlanningProblem.from_fleet(small_fleet(seed))
    system = build_sampled_system(problem)
    result = solve_tdo(system, time.monotonic() + 5, warm=None)
    assert transition_errors(result.trajectory) == []
    plan = TdoSolver().solve(problem, Budget.seconds(5)).plan
    assert verify(plan, problem.model).ok


def test_z3_alone_finds_small_plans():
    """Without a warm start Z3 searches the horizon upward and finds a plan."""
    problem = PlanningProblem.from_fleet(small_fleet(1, uavs=1))
    system = build_sampled_system(problem)
    result = solve_tdo(system, time.monotonic() + 20)
    assert result.horizon >= 1
    assert any(c.result == "sat" for c in result.checks)


def _unreachable_fleet():
    return parse_fleet(unreachable_doc())


def test_unreachable_site_is_infeasible():
    """A battery too small to reach a task site gives InfeasibleError, not a crash or a timeout."""
    problem = PlanningProblem.from_fleet(_unreachable_fleet())
    with pytest.raises(InfeasibleError):
        TdoSolver().solve(problem, Budget.seconds(60))


def test_no_time_is_a_timeout():
    """A deadline already past gives SolverTimeout, which is not InfeasibleError."""
    problem = PlanningProblem.from_fleet(small_fleet(2))
    system = build_sampled_system(problem)
    with pytest.raises(SolverTimeout):
        solve_tdo(system, 0.0)
    assert not issubclass(SolverTimeout, InfeasibleError)


def test_chain_records_and_keeps_best(corridor):
    """Algorithm 1 with the paper's first solver records compute time and accepts it."""
    result = iterative_plan(corridor, make_solvers(["tdo"]), Budget.seconds(5))
    assert [r.name for r in result.records] == ["tdo"]
    assert result.records[0].accepted
    assert result.plan.compute_total_s >= result.records[0].compute_s - 1e-6


def _no_model(*_args, **_kwargs):
    raise AssertionError("a TDO model was built")


@pytest.mark.parametrize("why", ["expired", "stopped"])
def test_no_time_left_builds_no_model(corridor, monkeypatch, why):
    """With the deadline past or a stop set, TDO returns its warm start and builds no model."""
    system = build_sampled_system(corridor)
    warm = construct_discrete(system)
    monkeypatch.setattr("planner.solvers.tdo.encoding._Model.__init__", _no_model)
    deadline = 0.0 if why == "expired" else time.monotonic() + 60
    result = solve_tdo(system, deadline, warm=warm, stopped=lambda: why == "stopped")
    assert result.trajectory is warm and result.checks == ()


def test_a_stop_ends_the_model_build_at_the_next_boundary(corridor):
    """A stop set while the model grows ends the build before the next boundary."""
    model = _Model(build_sampled_system(corridor))
    assert not model.grow_to(30, stopped=lambda: model.built >= 2)
    assert model.built == 2


def test_a_build_that_cannot_finish_in_time_stops_at_once(corridor):
    """Building a whole model whose last boundary would come after the deadline stops early."""
    model = _Model(build_sampled_system(corridor))
    # 200 boundaries in 1 s would need 5 ms each (they take ~0.25 s on arl-corridor).
    assert not model.grow_to(200, time.monotonic() + 1.0, whole=True)
    assert model.built <= 2


def test_a_stop_during_the_sampled_system_skips_the_rest(corridor, monkeypatch):
    """TDO stopped while it builds S_d raises SolverTimeout and starts no constructive plan."""
    stop = threading.Event()
    real = build_sampled_system

    def build_then_stop(problem):
        system = real(problem)
        stop.set()
        return system

    monkeypatch.setattr("planner.solvers.tdo.solver.build_sampled_system", build_then_stop)
    monkeypatch.setattr("planner.solvers.tdo.solver.construct_candidates", _no_model)
    with pytest.raises(SolverTimeout):
        TdoSolver().solve(corridor, Budget.seconds(60, stop))
