"""TDO's horizon search: the smallest K for which Z3 finds a plan of S_d within a deadline.

The model (`planner.solvers.tdo.encoding`) grows step by step and `not running_K`
as an assumption asks for a plan of at most K steps. The search goes up from a
lower bound until a plan is found, then down until Z3 proves the next smaller
horizon infeasible (unsat) or the deadline passes (unknown); before each step
down, neighbourhoods of the incumbent (some vehicles fixed on it) are tried first.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import z3

from planner.discrete.system import SampledSystem
from planner.discrete.trajectory import DiscreteTrajectory
from planner.model.errors import InfeasibleError, SolverTimeout
from planner.solvers.tdo.assignment import decode, warm_start
from planner.solvers.tdo.connectives import not_
from planner.solvers.tdo.encoding import _Model

__all__ = ["TdoCheck", "TdoResult", "lower_bound", "solve_tdo"]


@dataclass(frozen=True, slots=True)
class TdoCheck:
    horizon: int
    result: str  # "sat", "unsat" or "unknown"
    seconds: float


@dataclass(frozen=True)
class TdoResult:
    trajectory: DiscreteTrajectory
    horizon: int
    proven_optimal: bool
    checks: tuple[TdoCheck, ...] = field(default=())


def lower_bound(system: SampledSystem) -> int:
    """Steps no plan can beat: each vehicle stands on at most one new site per step."""
    p = system.problem
    start_nodes = {system.start_node[a.id] for a in p.uavs}
    start_road = {system.start_node[a.id] for a in p.ugvs}
    todo = [
        site
        for site, node in system.site_node.items()
        if node not in start_nodes and system.site_road_node.get(site) not in start_road
    ]
    vehicles = max(1, len(p.agents))
    return max(1, math.ceil(len(todo) / vehicles))


def solve_tdo(
    system: SampledSystem,
    deadline: float,
    *,
    warm: DiscreteTrajectory | None = None,
    max_horizon: int | None = None,
    seed: int = 0,
    stopped: Callable[[], bool] = lambda: False,
) -> TdoResult:
    """The smallest-horizon plan Z3 finds before `deadline` (a `time.monotonic()` instant).

    With a `warm` trajectory (a known plan of S_d) the search starts below its
    horizon and Z3's phases are initialised from it. Raises `InfeasibleError`
    if Z3 proves there is no plan within `max_horizon` steps, and
    `SolverTimeout` if the deadline passes before any plan is found.
    """
    k_max = max_horizon or system.problem.settings.max_horizon_steps
    if warm is not None and (time.monotonic() >= deadline or stopped()):
        # No time to search: building the model (a step at a time) would only overrun.
        return TdoResult(trajectory=warm, horizon=warm.horizon, proven_optimal=False)
    model = _Model(system, seed=seed)
    if warm is not None and not warm_start(model, warm, deadline, stopped):
        # Building the model took the whole budget: the warm start is the answer.
        return TdoResult(trajectory=warm, horizon=warm.horizon, proven_optimal=False)
    k = min(lower_bound(system), k_max)
    search = _Search(model, deadline, stopped, lowest_open=k)
    best = warm if warm is not None else search.first_plan(k, k_max)
    best, proven = search.improve(best)
    return TdoResult(
        trajectory=best, horizon=best.horizon, proven_optimal=proven, checks=tuple(search.checks)
    )


@dataclass
class _Search:
    """One search on one model: its deadline and stop signal, and what the checks found."""

    model: _Model
    deadline: float
    stopped: Callable[[], bool]
    lowest_open: int  # every horizon below this is proven infeasible
    checks: list[TdoCheck] = field(default_factory=list)

    def run(self, k: int, share: float) -> str:
        """Z3 on horizon k with `share` of the time left (at least 0.5 s of it)."""
        left = self.deadline - time.monotonic()
        if left <= 0 or self.stopped():
            return "unknown"
        t0 = time.monotonic()
        r = self.model.check(k, min(left, max(0.5, share * left)), self.stopped)
        self.checks.append(TdoCheck(k, r, time.monotonic() - t0))
        return r

    def first_plan(self, k: int, k_max: int) -> DiscreteTrajectory:
        """Up from horizon k (by a fifth at a time) until Z3 finds a plan."""
        saw_unknown = False
        while True:
            r = self.run(k, 0.25)
            if r == "sat":
                return decode(self.model)
            if r == "unsat":
                self.lowest_open = k + 1
            else:
                saw_unknown = True
                if time.monotonic() >= self.deadline:
                    break
            if k >= k_max:
                break
            k = min(k_max, k + max(1, round(0.2 * k)))
        if saw_unknown or time.monotonic() >= self.deadline:
            raise SolverTimeout(f"TDO found no plan within the deadline (horizons up to {k} steps)")
        raise InfeasibleError(f"no plan of at most {k_max} steps exists in the sampled system")

    def improve(self, best: DiscreteTrajectory) -> tuple[DiscreteTrajectory, bool]:
        """Down from `best` one step at a time; the best plan and whether it is proven optimal."""
        proven = False
        while (
            best.horizon > self.lowest_open
            and time.monotonic() < self.deadline
            and not self.stopped()
        ):
            # Neighbourhoods of the incumbent first (fast), then the whole team.
            improved = self.neighbourhoods(best)
            if improved is not None:
                best = improved
                continue
            r = self.run(best.horizon - 1, 1.0)
            if r == "sat":
                best = decode(self.model)
            elif r == "unsat":
                self.lowest_open = best.horizon
                proven = True
            else:
                break
        if best.horizon == self.lowest_open and self.lowest_open > 0 and not proven:
            proven = any(c.result == "unsat" and c.horizon == best.horizon - 1 for c in self.checks)
        return best, proven

    def neighbourhoods(self, best: DiscreteTrajectory) -> DiscreteTrajectory | None:
        """Large-neighbourhood search: keep some vehicles on the incumbent, let Z3 re-plan the rest.

        Each neighbourhood fixes the positions of the vehicles outside it (as
        assumptions, so the model is shared) and asks for one step less. Smaller
        neighbourhoods are tried first; the first improvement is returned.
        """
        model = self.model
        target = best.horizon - 1
        vehicles = [*model.ugvs, *model.uavs]
        free_sets = [[v] for v in vehicles] + [
            [a, b] for i, a in enumerate(vehicles) for b in vehicles[i + 1 :]
        ]
        for free in free_sets:
            left = self.deadline - time.monotonic()
            if left <= 0 or self.stopped():
                return None
            fixed = _fixed_outside(model, best, free, target)
            model.solver.set("timeout", max(1, int(min(left, 1.5 * len(free)) * 1000)))
            t0 = time.monotonic()
            r = str(model.solver.check(not_(model.running[target]), *fixed))
            self.checks.append(
                TdoCheck(target, f"{r} (free {'+'.join(free)})", time.monotonic() - t0)
            )
            if r == "sat":
                return decode(model)
        return None


def _fixed_outside(
    model: _Model, best: DiscreteTrajectory, free: list[str], target: int
) -> list[z3.BoolRef]:
    """The incumbent's positions, boundaries 0..target, of every vehicle not in `free`."""
    fixed: list[z3.BoolRef] = []
    for u in model.uavs:
        if u not in free:
            fixed += [model.at[u][k][best.uav[u][k].node] for k in range(target + 1)]
    for g in model.ugvs:
        if g not in free:
            fixed += [model.atg[g][k][best.ugv[g][k].node] for k in range(target + 1)]
    return fixed
