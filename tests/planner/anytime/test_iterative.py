"""Anytime property of Algorithm 1, and its bounded overrun.

Stopped at any moment, the chain returns a verified plan; once it holds one, it
starts no solver that cannot return within the time it would get.
"""

import random
import threading
import time
from dataclasses import dataclass, field

import pytest
import yaml

from planner.anytime.iterative import SolverNeeds, iterative_plan
from planner.continuous.verify import verify
from planner.model.errors import SolverTimeout
from planner.model.plan import Plan
from planner.model.problem import PlanningProblem
from planner.solvers.api import Budget, SolverResult, verified
from planner.solvers.greedy import GreedySolver
from planner.solvers.registry import make_solvers
from tests.paths import DATA, ROOT
from vehicle_models.fleet import load_fleet, parse_fleet


@pytest.fixture(scope="module")
def corridor():
    return PlanningProblem.from_fleet(load_fleet(ROOT / "configs/fleet.yaml"))


@pytest.mark.parametrize(
    ("seed", "chain", "budget"),
    [(1, "tdo,retime,greedy", 20.0), (2, "tdo,ao", 20.0), (3, "greedy,tdo,retime", 60.0)],
)
def test_stop_at_a_random_moment(corridor, seed, chain, budget):
    """Once the first solver has returned, a stop at a random time still yields a verified plan."""
    stop = threading.Event()
    first = threading.Event()
    out = {}

    def run():
        out["result"] = iterative_plan(
            corridor,
            make_solvers(chain.split(",")),
            Budget.seconds(budget, stop),
            on_plan=lambda _r: first.set(),
        )

    worker = threading.Thread(target=run)
    worker.start()
    assert first.wait(60), "the first solver never returned a plan"
    stop.wait(random.Random(seed).uniform(0.0, 3.0))
    stop.set()
    worker.join(60)
    assert not worker.is_alive(), "the chain did not stop"
    result = out["result"]
    assert verify(result.plan, corridor.model).ok
    assert result.compute_s < budget


def test_budget_stop_signal():
    """A set stop signal empties the budget at once, for every share of it."""
    stop = threading.Event()
    b = Budget.seconds(100, stop)
    assert b.remaining() > 99
    share = b.share(0.5)
    stop.set()
    assert b.expired() and share.expired()


# Bounded overrun: a solver that cannot return in time is not started -------------------


@pytest.fixture(scope="module")
def tiny():
    fleet = parse_fleet(yaml.safe_load((DATA / "tiny.yaml").read_text()), "tiny.yaml")
    problem = PlanningProblem.from_fleet(fleet)
    return problem, Plan.loads((DATA / "tiny-plan.json").read_text())


@dataclass
class _Stub:
    """A solver that returns a fixed verified plan and notes the time it was given."""

    name: str
    plan: Plan
    given: list[float] = field(default_factory=list)

    def solve(self, problem, budget, incumbent=None):
        self.given.append(budget.remaining())
        return SolverResult(self.plan, verified(self.plan, problem))


def test_solver_that_needs_more_than_is_left_is_skipped(tiny):
    """With a plan held, a solver whose learned need exceeds its time is never started."""
    problem, plan = tiny
    first, slow = _Stub("first", plan), _Stub("slow", plan)
    needs = SolverNeeds(seconds={"slow": (100.0, 1.0)})
    result = iterative_plan(problem, [first, slow], Budget.seconds(5), needs=needs)
    assert len(first.given) == 1 and slow.given == []
    assert [(r.name, r.objective_s, r.accepted) for r in result.records] == [
        ("first", plan.mission_time_s, True),
        ("slow", None, False),
    ]
    assert result.report.ok


@dataclass
class _Overrunning(_Stub):
    """A solver with fixed work: it returns 0.3 s of CPU after its budget has ended."""

    def solve(self, problem, budget, incumbent=None):
        self.given.append(budget.remaining())
        while not budget.expired():
            pass
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            pass
        return SolverResult(self.plan, verified(self.plan, problem))


def test_a_solver_that_overran_is_not_started_again_with_as_little(tiny):
    """An overrun is learned: the next run of the chain (Algorithm 2's next step) skips it."""
    problem, plan = tiny
    needs = SolverNeeds()
    first, slow = _Stub("first", plan), _Overrunning("slow", plan)
    iterative_plan(problem, [first, slow], Budget.seconds(0.5), needs=needs)
    assert len(slow.given) == 1 and needs.need_s("slow") >= 0.5 + 0.3 - 0.05
    result = iterative_plan(problem, [first, slow], Budget.seconds(0.5), needs=needs)
    assert len(slow.given) == 1
    assert [r.name for r in result.records if r.objective_s is None] == ["slow"]


def test_without_a_plan_the_first_solver_runs_whatever_it_needs(tiny):
    """Until the chain holds a plan, getting one comes first: a slow solver still runs."""
    problem, plan = tiny
    slow = _Stub("slow", plan)
    needs = SolverNeeds(seconds={"slow": (100.0, 1.0)})
    result = iterative_plan(problem, [slow], Budget.seconds(5), needs=needs)
    assert len(slow.given) == 1 and result.report.ok


def test_an_incumbent_lets_the_chain_skip_its_first_solver(tiny):
    """A verified incumbent counts as a plan held: a first solver that cannot return is skipped."""
    problem, plan = tiny
    slow, fast = _Stub("slow", plan), _Stub("fast", plan)
    needs = SolverNeeds(seconds={"slow": (100.0, 1.0)})
    result = iterative_plan(problem, [slow, fast], Budget.seconds(5), incumbent=plan, needs=needs)
    assert slow.given == [] and len(fast.given) == 1
    assert result.plan.mission_time_s == plan.mission_time_s


def test_earlier_solvers_leave_the_later_ones_what_they_need(tiny):
    """A solver followed by one that needs 6 s of a 10 s budget gets at most the other 4 s."""
    problem, plan = tiny
    first, last = _Stub("first", plan), _Stub("last", plan)
    needs = SolverNeeds(seconds={"last": (6.0, 1.0)})
    iterative_plan(problem, [first, last], Budget.seconds(10), incumbent=plan, needs=needs)
    assert first.given[0] <= 4.0 + 1e-6  # instead of FIRST_SHARE = 70 % of it
    assert len(last.given) == 1


def test_needs_are_learned_from_overruns_and_scaled_by_load():
    """An overrun sets a need, a faster run lowers it, and a slower machine scales it up."""
    needs = SolverNeeds()
    needs.observe("anytime", given_s=2.0, wall_s=2.05, cpu_s=2.05)  # watched its budget
    assert needs.need_s("anytime") == 0.0
    needs.observe("greedy", given_s=1.0, wall_s=1.5, cpu_s=1.5)  # could not return sooner
    assert needs.need_s("greedy") == pytest.approx(1.5)
    needs.observe("tdo", given_s=4.0, wall_s=4.0, cpu_s=2.0)  # half the cores' time elsewhere
    assert needs.slowdown == pytest.approx(2.0)
    assert needs.need_s("greedy") == pytest.approx(3.0)
    needs.observe("greedy", given_s=5.0, wall_s=1.2, cpu_s=1.2)
    assert needs.slowdown == pytest.approx(1.0)
    assert needs.need_s("greedy") == pytest.approx(1.2)


def test_short_runs_are_pooled_into_the_slowdown():
    """Runs too short to time alone (a re-timing) still tell the load once they add up."""
    needs = SolverNeeds(seconds={"greedy": (3.0, 2.0)}, slowdown=2.0)  # measured at half speed
    for _ in range(6):  # 0.18 s in all: too short to say anything yet
        needs.observe("retime", given_s=1.0, wall_s=0.03, cpu_s=0.03)
    assert needs.need_s("greedy") == pytest.approx(3.0)
    needs.observe("retime", given_s=1.0, wall_s=0.03, cpu_s=0.03)  # 0.21 s at full speed
    assert needs.slowdown == 1.0 and needs.need_s("greedy") == pytest.approx(1.5)


def test_the_constructive_solver_stops_on_its_budget_only_when_a_plan_is_held(corridor):
    """Without an incumbent it is the fallback and finishes; with one it reports the timeout."""
    solver = GreedySolver()
    fallback = solver.solve(corridor, Budget.seconds(0.0))
    assert fallback.report.ok
    t0 = time.process_time()
    with pytest.raises(SolverTimeout):
        solver.solve(corridor, Budget.seconds(0.0), incumbent=fallback.plan)
    spent = time.process_time() - t0
    t0 = time.process_time()
    solver.solve(corridor, Budget.seconds(60.0), incumbent=fallback.plan)
    full = time.process_time() - t0
    assert spent < 0.6 * full  # the sampled system alone, not the starts (CPU time: no load)
