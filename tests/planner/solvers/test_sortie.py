"""The sortie search: decoded routes are feasible plans, and the solver beats the hand plans."""

import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner.anytime.horizon import shrinking_horizon
from planner.continuous.verify import verify
from planner.model.problem import PlanningProblem
from planner.solvers.api import Budget
from planner.solvers.greedy import GreedySolver
from planner.solvers.registry import make_solvers
from planner.solvers.sortie import BREAK, Decoder, Routes
from planner.solvers.sortie.search import SortieSolver, routes_of_plan
from tests.paths import ROOT
from tests.planner.scenarios import small_fleet
from vehicle_models.fleet import load_fleet

HAND_PLAN_S = 39.4 * 60  # the structured hand plan of the anytime-planning issue


@pytest.fixture(scope="module")
def corridor():
    problem = PlanningProblem.from_fleet(load_fleet(ROOT / "configs/fleet.yaml"))
    return problem, Decoder(problem)


def _routes(decoder: Decoder, by_vehicle: dict[str, list[str]]) -> Routes:
    index = {s.id: i for i, s in enumerate(decoder.sites)}
    return Routes(
        tuple(
            tuple(BREAK if s == "|" else index[s] for s in by_vehicle.get(v, []))
            for v in decoder.order
        )
    )


def test_ride_out_routes_beat_the_hand_plan(corridor):
    """The hand plan's structure (uav2 rides the UGV out and launches) decodes to a verified plan.

    uav1 flies arm B then arm A to depot A; uav2 hops from depot B's pad onto
    ugv1 and rides it along arm B with a full battery, takes off as soon as its
    charge covers C03..C15 to depot C; ugv1 covers arm B and the first two
    sites of arm C. Flying site to site (within the 50 m visit radius) instead
    of along the road is what makes it shorter than the 39.4-minute hand plan.
    """
    problem, decoder = corridor
    b = [f"B{i:02d}" for i in range(6, 0, -1)]
    a = [f"A{i:02d}" for i in range(10)]
    c = [f"C{i:02d}" for i in range(1, 16)]
    dec = decoder.decode(_routes(decoder, {"ugv1": ["A00", *c[:2]], "uav1": b + a, "uav2": c[2:]}))
    assert dec.feasible and not dec.uncovered
    ride = next(d for d in dec.uavs["uav2"].docks if d[0] == "ugv1")
    assert ride[1] <= 30.0 and ride[2] > 600.0  # hopped on at the start, rode at least 10 min
    plan = decoder.to_plan(dec)
    report = verify(plan, problem.model)
    assert report.ok, report.violations
    assert plan.mission_time_s < HAND_PLAN_S
    assert plan.mission_time_s == pytest.approx(dec.mission_s, abs=1.0)


def _random_routes(decoder: Decoder, rng: random.Random) -> Routes:
    rows: list[list[int]] = [[] for _ in decoder.order]
    for s in range(len(decoder.sites)):
        rows[rng.randrange(len(rows))].append(s)
    for j, vid in enumerate(decoder.order):
        rng.shuffle(rows[j])
        if vid in decoder.uav_ids and len(rows[j]) > 2 and rng.random() < 0.5:
            rows[j].insert(rng.randrange(1, len(rows[j])), BREAK)
    return Routes(tuple(tuple(r) for r in rows))


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 40), strict=st.booleans(), pick=st.integers(0, 10_000))
def test_decoded_candidates_are_verified_plans(seed, strict, pick):
    """Whatever the routes, a candidate the decoder calls feasible passes the continuous check."""
    problem = PlanningProblem.from_fleet(small_fleet(seed, strict=strict))
    decoder = Decoder(problem)
    dec = decoder.decode(_random_routes(decoder, random.Random(pick)))
    if not dec.feasible or dec.uncovered:
        return
    plan = decoder.to_plan(dec)
    report = verify(plan, problem.model)
    assert report.ok, report.violations[:3]


def test_incumbent_routes_cover_every_site(corridor):
    """The incumbent's own assignment is a start: every site on some route, in visit order."""
    problem, decoder = corridor
    incumbent = GreedySolver().solve(problem, Budget.seconds(5)).plan
    routes = routes_of_plan(decoder, incumbent)
    assigned = [s for r in routes.routes for s in r if s != BREAK]
    assert sorted(assigned) == list(range(len(decoder.sites)))


def test_corridor_plan_beats_the_hand_plan(corridor):
    """Seeded with the constructive plan, 400 moves of search end under the 39.4-min hand plan.

    Move counts, not a time budget, so the result does not depend on the machine's
    load; the best of three seeds, because a single short search can stall.
    """
    problem, _ = corridor
    incumbent = GreedySolver().solve(problem, Budget.seconds(5)).plan
    results = [
        SortieSolver(seed=seed, max_moves=400).solve(problem, Budget.seconds(600), incumbent)
        for seed in range(3)
    ]
    for result in results:
        assert verify(result.plan, problem.model).ok
        assert result.objective_s <= incumbent.mission_time_s
    best = min(r.objective_s for r in results)
    print(f"sortie on arl-corridor: {[round(r.objective_s / 60, 1) for r in results]} min")
    assert best < HAND_PLAN_S


@pytest.mark.parametrize(("seed", "strict"), [(1, False), (4, True), (7, False)])
def test_small_scenarios_verified_and_never_worse(seed, strict):
    problem = PlanningProblem.from_fleet(small_fleet(seed, strict=strict))
    incumbent = GreedySolver().solve(problem, Budget.seconds(5)).plan
    result = SortieSolver(seed=seed).solve(problem, Budget.seconds(3), incumbent)
    report = verify(result.plan, problem.model)
    assert report.ok, report.violations[:3]
    assert result.objective_s <= incumbent.mission_time_s + 1e-6


def test_shrinking_horizon_with_sortie_completes():
    """Replanning from mid-mission states (UAVs airborne or riding) works to the end."""
    problem = PlanningProblem.from_fleet(small_fleet(2))
    result = shrinking_horizon(
        problem, make_solvers(["greedy", "sortie"]), step_s=300, budget_s=2.0
    )
    report = verify(result.executed, problem.model)
    assert report.ok, report.violations[:3]
    assert set(report.visit_times) >= {s.id for s in problem.sites}


def test_one_site_left(corridor):
    """Late in a mission a single site may be left: the search still runs and checks its plan."""
    problem, _ = corridor
    last = problem.with_state(problem.start, sites=problem.sites[-1:])
    result = SortieSolver().solve(last, Budget.seconds(2))
    assert verify(result.plan, last.model).ok
