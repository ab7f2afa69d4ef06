"""`rules.ugv_carries_uavs: false`: every solver returns plans in which no UGV carries a UAV,
and finds them where plans without rides exist."""

from __future__ import annotations

import time
from dataclasses import replace

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner.anytime.horizon import shrinking_horizon
from planner.anytime.iterative import iterative_plan
from planner.continuous.implementation import simulate
from planner.continuous.verify import ViolationKind, verify
from planner.discrete.construction import construct_candidates
from planner.discrete.system import build_sampled_system
from planner.discrete.trajectory import DiscreteTrajectory, transition_errors
from planner.model.errors import PlanningError
from planner.model.plan import Plan
from planner.model.problem import PlanningProblem
from planner.model.transition import SystemState
from planner.solvers.ao import AoModel, AoSolver, ao_tasks
from planner.solvers.api import Budget, Solver
from planner.solvers.greedy import GreedySolver
from planner.solvers.retime import RetimeSolver, retime
from planner.solvers.sortie import SortieSolver
from planner.solvers.tdo import TdoSolver, solve_tdo
from tests.paths import ROOT
from tests.planner.scenarios import small_fleet
from vehicle_models.fleet import parse_fleet


def _corridor(carries: bool) -> PlanningProblem:
    path = ROOT / "configs" / "fleet.yaml"
    doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    doc["rules"]["ugv_carries_uavs"] = carries
    return PlanningProblem.from_fleet(parse_fleet(doc, str(path)))


def _ok(plan: Plan, problem: PlanningProblem) -> None:
    report = verify(plan, problem.model, problem.start)
    assert report.ok, [str(v) for v in report.violations[:3]]


def _docked_while_driving(plan: Plan, problem: PlanningProblem) -> list[tuple[str, float]]:
    """(UAV, dock start) of every dock on a UGV during which the UGV travels over 1 m."""
    sim = simulate(plan, problem.model)
    return [
        (u, t0)
        for u in sim.uav_specs
        for host, t0, t1 in sim.dock_spans(u)
        if sim.distance_between(host, t0, t1) > 1.0
    ]


@pytest.fixture(scope="module")
def corridor() -> tuple[PlanningProblem, Plan]:
    """arl-corridor under the rule, and the constructive plan for it."""
    problem = _corridor(carries=False)
    return problem, GreedySolver().solve(problem, Budget.seconds(60)).plan


@pytest.fixture(scope="module")
def riding() -> tuple[PlanningProblem, Plan]:
    """arl-corridor as shipped (UGVs carry UAVs) and its constructive plan, which rides."""
    problem = _corridor(carries=True)
    return problem, GreedySolver().solve(problem, Budget.seconds(60)).plan


def test_corridor_greedy_and_sortie_return_verified_plans(corridor, riding):
    """On arl-corridor under the rule, greedy and a 150-move sortie both return plans that
    pass the check; the same scenario's plans without the rule do ride (the rule matters)."""
    problem, greedy = corridor
    _ok(greedy, problem)
    sortie = SortieSolver(max_moves=150).solve(problem, Budget.seconds(120), greedy).plan
    _ok(sortie, problem)
    assert sortie.mission_time_s <= greedy.mission_time_s
    off_problem, off_greedy = riding
    assert _docked_while_driving(off_greedy, off_problem)
    kinds = verify(off_greedy, problem.model, problem.start).kinds()
    assert ViolationKind.RIDE in kinds
    print(
        f"arl-corridor, no carrying: greedy {greedy.mission_time_s / 60:.1f} min "
        f"(carrying {off_greedy.mission_time_s / 60:.1f}), sortie {sortie.mission_time_s / 60:.1f}"
    )


def test_corridor_tdo_retime_and_ao_return_verified_plans(corridor):
    """TDO (5 s), the re-timing of the constructive plan and AO (8 s) on it pass the check."""
    problem, greedy = corridor
    _ok(TdoSolver().solve(problem, Budget.seconds(5)).plan, problem)
    _ok(RetimeSolver().solve(problem, Budget.seconds(5), greedy).plan, problem)
    ao = AoSolver().solve(problem, Budget.seconds(8), greedy).plan
    _ok(ao, problem)
    assert ao.mission_time_s <= greedy.mission_time_s


def test_td_excludes_a_ugv_moving_with_a_uav_docked(corridor, riding):
    """Under the rule, the riding constructive trajectory leaves T_d; the rule's own are in it."""
    problem, _ = corridor
    system = build_sampled_system(problem)
    for traj in construct_candidates(system):
        assert transition_errors(traj) == []
    off = construct_candidates(build_sampled_system(riding[0]))[0]
    moved = DiscreteTrajectory(system, off.horizon, off.uav, off.ugv)
    assert any("is docked on it" in e for e in transition_errors(moved))


def test_retime_does_not_turn_a_ride_into_a_plan(corridor, riding):
    """Re-timing keeps the geometry: an incumbent that carries a UAV cannot be re-timed under
    the rule (it says so); one that does not stays free of rides."""
    problem, greedy = corridor
    with pytest.raises(PlanningError, match="carries"):
        retime(riding[1], problem)
    retimed = retime(greedy, problem)
    _ok(retimed, problem)
    assert not _docked_while_driving(retimed, problem)


def test_ao_rides_only_a_parked_ugv_and_keeps_the_incumbent_feasible(corridor):
    """Every AO ride arc joins two rendezvous between which the UGV stands still; each UAV's
    incumbent order is still a feasible point (Theorem 3)."""
    problem, greedy = corridor
    sim = simulate(greedy, problem.model)
    for task in ao_tasks(problem, greedy):
        for arc in task.arcs:
            if arc.ride:
                a, b = task.nodes[arc.i], task.nodes[arc.j]
                assert sim.distance_between(str(a.host), a.gamma, b.gamma) <= 1e-3
        assert task.route is not None, task.uav
        model = AoModel(task)
        assert model.check(task.ceiling_s, 30.0, model.fix_route(task.route)) == "sat"


def test_z3_alone_parks_the_ugv_under_docked_uavs():
    """TDO's encoding without a warm start: a UGV never moves in a step a UAV docks on it."""
    problem = PlanningProblem.from_fleet(small_fleet(0, uav_battery_j=60_000.0, carries=False))
    system = build_sampled_system(problem)
    result = solve_tdo(system, deadline=time.monotonic() + 20.0)
    assert transition_errors(result.trajectory) == []
    for g, steps in result.trajectory.ugv.items():
        for k, st_g in enumerate(steps[:-1]):
            docked = [u for u, s in result.trajectory.uav.items() if s[k].host == g]
            assert not (st_g.moving and docked)


def _solvers() -> dict[str, Solver]:
    return {"greedy": GreedySolver(), "sortie": SortieSolver(max_moves=40), "tdo": TdoSolver()}


@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 40),
    strict=st.booleans(),
    battery=st.sampled_from([60_000.0, 100_000.0, 287_700.0]),
)
def test_small_scenarios_every_solver_returns_verified_plans(seed, strict, battery):
    """Under the rule, whatever greedy, sortie, TDO, retime and AO return passes the check
    (the new `ride` check included) on small generated fleets."""
    problem = PlanningProblem.from_fleet(
        small_fleet(seed, strict=strict, uav_battery_j=battery, carries=False)
    )
    plans = {}
    for name, solver in _solvers().items():
        budget = Budget.seconds(3.0 if name == "tdo" else 10.0)
        try:
            plans[name] = solver.solve(problem, budget).plan
        except PlanningError:
            continue
        _ok(plans[name], problem)
    assert plans, "no solver found a plan"
    incumbent = min(plans.values(), key=lambda p: p.mission_time_s)
    for solver, seconds in ((RetimeSolver(), 3.0), (AoSolver(), 5.5)):  # AO: one round
        try:
            plan = solver.solve(problem, Budget.seconds(seconds), incumbent).plan
        except PlanningError:
            continue
        _ok(plan, problem)


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 40),
    strict=st.booleans(),
    battery=st.sampled_from([60_000.0, 100_000.0, 287_700.0]),
)
def test_greedy_and_sortie_find_a_plan_where_one_needs_no_ride(seed, strict, battery):
    """Where the chain greedy, sortie finds a plan without the rule in which no UAV rides a
    moving UGV (so a plan exists under the rule), it finds one under the rule too."""
    chain = [GreedySolver(), SortieSolver(max_moves=40)]
    off = PlanningProblem.from_fleet(small_fleet(seed, strict=strict, uav_battery_j=battery))
    on = PlanningProblem.from_fleet(
        small_fleet(seed, strict=strict, uav_battery_j=battery, carries=False)
    )
    try:
        found = iterative_plan(off, chain, Budget.seconds(10)).plan
    except PlanningError:
        return
    if not verify(found, on.model, on.start).ok:
        return  # it needed a ride
    _ok(iterative_plan(on, chain, Budget.seconds(10)).plan, on)


def _starting_on_the_ugv(problem: PlanningProblem) -> PlanningProblem:
    """uav1 starts docked on ugv1 (which starts on the same depot)."""
    ugv = problem.start.vehicle("ugv1")
    states = tuple(
        replace(v, x=ugv.x, y=ugv.y, host="ugv1") if v.id == "uav1" else v
        for v in problem.start.vehicles
    )
    return problem.with_state(SystemState(states, 0.0))


@pytest.mark.parametrize("strict", [False, True])
def test_a_uav_starting_on_a_ugv_takes_off_before_it_drives(strict):
    """A UAV on a UGV at the start (a replan from telemetry): the plans keep the UGV parked
    until it has taken off (sortie's UGV track begins with that hold)."""
    base = PlanningProblem.from_fleet(
        small_fleet(3, strict=strict, uav_battery_j=100_000.0, carries=False)
    )
    problem = _starting_on_the_ugv(base)
    for name, solver in _solvers().items():
        plan = solver.solve(problem, Budget.seconds(3.0 if name == "tdo" else 10.0)).plan
        _ok(plan, problem)
        assert not _docked_while_driving(plan, problem), name


def test_shrinking_horizon_under_the_rule():
    """Algorithm 2 with greedy, sortie under the rule (replans from UAVs on parked UGVs)
    finishes with an executed plan that passes the check."""
    problem = PlanningProblem.from_fleet(small_fleet(0, uav_battery_j=100_000.0, carries=False))
    result = shrinking_horizon(problem, [GreedySolver(), SortieSolver()], step_s=300, budget_s=2.0)
    _ok(result.executed, problem)
    assert set(verify(result.executed, problem.model).visit_times) >= {s.id for s in problem.sites}


def test_a_full_uav_with_nothing_it_can_afford_does_not_hold_its_ugv() -> None:
    """The stock-quad SITL fleet (10 m/s at 1.85x the paper's power, take-off and landing
    windows, no rides) with the live planner's reserve: a UAV charged full on the rover
    that can afford no site must not keep "recharging" on it, which holds a rover that
    cannot carry it parked step after step until the horizon runs out."""
    path = ROOT / "configs" / "fleet-ardupilot-sitl.yaml"
    problem = PlanningProblem.from_fleet(parse_fleet(yaml.safe_load(path.read_text()), str(path)),
                                         reserve_fraction=0.17)  # fmt: skip
    assert construct_candidates(build_sampled_system(problem))  # InfeasibleError before
