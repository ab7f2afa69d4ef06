"""Anytime property of Algorithm 1: stopped at any moment, the chain returns a verified plan."""

import random
import threading
from pathlib import Path

import pytest

from planner.iterative import iterative_plan, make_solvers
from planner.problem import PlanningProblem
from planner.solvers import Budget
from planner.verify import verify
from vehicle_models.fleet import load_fleet

ROOT = Path(__file__).resolve().parents[2]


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
    assert verify(result.plan, corridor.fleet, corridor.world).ok
    assert result.compute_s < budget


def test_budget_stop_signal():
    """A set stop signal empties the budget at once, for every share of it."""
    stop = threading.Event()
    b = Budget.seconds(100, stop)
    assert b.remaining() > 99
    share = b.share(0.5)
    stop.set()
    assert b.expired() and share.expired()
