"""A continuous-time route search over sorties (a solver of Algorithm 1's chain).

Beyond the paper's solvers, which all work on the sampled system S_d or keep
the incumbent's geometry: this one searches the routes themselves, in the
continuous model, with `planner.solvers.sortie.Decoder` as the objective:

* start points: a cheapest-insertion construction from empty routes, and the
  incumbent's own assignment (each site to the vehicle that first visits it,
  in its order, cut where it docked), so the search starts no worse than the
  routes it is handed;
* large neighbourhood search: remove a few sites (at random, a stretch of a
  route, or a site and its neighbours), add or drop a recharge break, and put
  every removed site back where the decoded mission ends earliest, among the
  positions that lengthen the routes least; a site that another vehicle
  already passes is left to it; simulated-annealing acceptance;
* the best candidates are turned into plan files, re-timed
  (`planner.solvers.retime`) and only returned after the continuous-model check.

It needs no sampled system, so a plan for `arl-corridor` is a matter of
seconds; with an incumbent it never returns anything worse.
"""

from __future__ import annotations

import contextlib
import math
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from planner.continuous.implementation import simulate
from planner.continuous.segments import first_within
from planner.model.errors import InfeasibleError, PlanningError, VerificationFailed
from planner.model.plan import Plan
from planner.model.problem import PlanningProblem
from planner.solvers.api import Budget, SolverResult, verified
from planner.solvers.retime import retime
from planner.solvers.sortie.decoder import Decoder
from planner.solvers.sortie.model import BREAK, Decoded, Routes

__all__ = ["SortieSolver", "routes_of_plan"]

XY = tuple[float, float]
_CANDIDATES = 3  # decoded insertion positions per site (the cheapest by geometry)
_ELITE = 6  # distinct best candidates kept for the final check
_MIN_SEARCH_S = 0.3
_STALL_MOVES = 40  # moves without a new best before a restart
_KICK_SHARE = 0.7  # of the restarts: from a perturbed elite (else from the best itself)


@dataclass
class SortieSolver:
    name: str = "sortie"
    seed: int = 0
    max_moves: int | None = None  # stop after this many moves (reproducible runs), else the budget

    def solve(
        self, problem: PlanningProblem, budget: Budget, incumbent: Plan | None = None
    ) -> SolverResult:
        if not problem.uavs and not problem.ugvs:
            raise InfeasibleError("no vehicles")
        decoder = Decoder(problem)
        search = _Search(decoder, random.Random(self.seed))
        starts = [search.construct(order) for order in ("far", "near", "random")]
        if incumbent is not None:
            # a plan of other vehicles or sites than the problem's cannot seed the search
            with contextlib.suppress(PlanningError, ValueError, KeyError):
                starts.append(decoder.decode(routes_of_plan(decoder, incumbent)))
        # Leave time for turning the best few into checked plan files.
        finish_s = min(3.0, 0.25 * budget.remaining())
        search.run(starts, budget.deadline - finish_s, budget.stopped, self.max_moves)
        best: SolverResult | None = None
        failures: list[str] = []
        for dec in search.elite():
            if not dec.feasible or dec.uncovered:
                continue
            if best is not None and dec.mission_s >= best.objective_s:
                break
            for plan in _plans(decoder, dec, problem):
                try:
                    report = verified(plan, problem)
                except VerificationFailed as exc:
                    failures.append(str(exc))
                    continue
                if best is None or plan.mission_time_s < best.objective_s:
                    best = SolverResult(
                        plan, report, {"decoded_s": round(dec.mission_s, 1), "moves": search.moves}
                    )
            if best is not None and budget.expired():
                break
        if incumbent is not None and (best is None or incumbent.mission_time_s < best.objective_s):
            # never worse than what it was handed (as AO): the incumbent itself, if it checks
            with contextlib.suppress(VerificationFailed):
                return SolverResult(incumbent, verified(incumbent, problem), {"incumbent": True})
        if best is None:
            raise VerificationFailed("; ".join(failures[:3]) or "no feasible route set found")
        return best


def _plans(decoder: Decoder, dec: Decoded, problem: PlanningProblem) -> list[Plan]:
    plan = decoder.to_plan(dec)
    out = [plan]
    with contextlib.suppress(PlanningError):  # the decoded timing is the fallback
        out.insert(0, retime(plan, problem))
    return out


class _Search:
    def __init__(self, decoder: Decoder, rng: random.Random) -> None:
        self.d = decoder
        self.rng = rng
        self.cache: dict[Routes, Decoded] = {}
        self.best: dict[Routes, Decoded] = {}
        self.moves = 0
        self.lanes = 1
        n = len(decoder.sites)
        xy = decoder.site_xy
        self.near = [_nearest_sites(xy, n, i) for i in range(n)]
        self._road = decoder.world.roads.distances_between(
            [*xy, *(decoder.problem.start.vehicle(g).position for g in decoder.ugv_ids)]
        )

    # -- evaluation ----------------------------------------------------------------------------

    def eval(self, cand: Routes) -> Decoded:
        dec = self.cache.get(cand)
        if dec is None:
            dec = self.d.decode(cand)
            if len(self.cache) > 20000:
                self.cache.clear()
            self.cache[cand] = dec
            self._keep(dec)
        return dec

    def _keep(self, dec: Decoded) -> None:
        if not dec.feasible or dec.uncovered:
            return
        self.best[dec.routes] = dec
        if len(self.best) > 4 * _ELITE:
            keep = sorted(self.best.values(), key=lambda x: x.cost)[:_ELITE]
            self.best = {x.routes: x for x in keep}

    def elite(self) -> list[Decoded]:
        return sorted(self.best.values(), key=lambda x: x.cost)[:_ELITE]

    # -- moves ---------------------------------------------------------------------------------

    def _start_xy(self, j: int) -> XY:
        vid = self.d.order[j]
        return self.d.problem.start.vehicle(vid).position

    def _delta(self, j: int, route: tuple[int, ...], i: int, s: int) -> float:
        """Geometric insertion cost of site s at position i of vehicle j's route (seconds)."""
        vid = self.d.order[j]
        real = [k for k in route[:i] if k != BREAK]
        after = [k for k in route[i:] if k != BREAK]
        if vid in self.d.ugv_ids:
            home = len(self.d.sites) + self.d.ugv_ids.index(vid)
            prev = real[-1] if real else home
            r = self._road
            add = r[prev][s] + (r[s][after[0]] - r[prev][after[0]] if after else 0.0)
            return add / self.d.ugv_speed(vid)
        xy = self.d.site_xy
        p = xy[real[-1]] if real else self._start_xy(j)
        add = math.dist(p, xy[s])
        if after:
            q = xy[after[0]]
            add += math.dist(xy[s], q) - math.dist(p, q)
        return add / self.d.problem.uav(vid).max_speed_mps

    def insert(self, cand: Routes, s: int) -> Routes:
        dec = self.eval(cand)
        if s not in dec.uncovered:
            return cand  # another vehicle passes it
        options = []
        for j, route in enumerate(cand.routes):
            if s in route:
                continue  # assigned but not reached: the route is cut before it
            for i in range(len(route) + 1):
                options.append((self._delta(j, route, i, s), j, i))
        options.sort()
        picks = options[:_CANDIDATES]
        if len(options) > _CANDIDATES:
            picks.append(self.rng.choice(options[_CANDIDATES:]))
        best: tuple[float, Routes] | None = None
        for _, j, i in picks:
            longer = list(cand.routes[j])
            longer.insert(i, s)
            nxt = cand.with_route(j, longer)
            c = self.eval(nxt).cost
            if best is None or c < best[0]:
                best = (c, nxt)
        return best[1] if best is not None else cand

    def construct(self, order: str = "near") -> Decoded:
        """Cheapest insertion from empty routes, sites taken nearest (or farthest) first."""
        cand = Routes(tuple(() for _ in self.d.order))
        xy = self.d.site_xy
        starts = [self._start_xy(j) for j in range(len(self.d.order))]
        sign = -1.0 if order == "far" else 1.0
        sites = sorted(
            range(len(xy)), key=lambda s: sign * min(math.dist(xy[s], p) for p in starts)
        )
        if order == "random":
            self.rng.shuffle(sites)
        for s in sites:
            cand = self.insert(cand, s)
        return self.eval(cand)

    def _critical(self, cand: Routes) -> int:
        """The row of the vehicle that ends the mission."""
        dec = self.eval(cand)
        ends = {gid: g.last_site_t for gid, g in dec.ugvs.items()}
        ends |= {uid: u.end_t for uid, u in dec.uavs.items()}
        return self.d.index[max(ends, key=lambda v: ends[v])]

    def destroy(self, cand: Routes) -> tuple[Routes, list[int]]:
        routes = [list(r) for r in cand.routes]
        kind = self.rng.random()
        if self.rng.random() < 0.3:
            # take work off the vehicle that ends the mission: its last sites, or some
            j = self._critical(cand)
            real = [s for s in routes[j] if s != BREAK]
            if real:
                k = self.rng.randint(1, min(3, len(real)))
                targets = (
                    set(real[-k:]) if self.rng.random() < 0.5 else set(self.rng.sample(real, k))
                )
                routes[j] = [s for s in routes[j] if s not in targets]
                taken = list(targets)
                self.rng.shuffle(taken)
                return Routes(tuple(tuple(_squeeze(_trim(x))) for x in routes)), taken
        removed: list[int] = []
        uav_rows = [self.d.index[u] for u in self.d.uav_ids]
        if kind < 0.1 and uav_rows:
            j = self.rng.choice(uav_rows)
            r = routes[j]
            breaks = [i for i, s in enumerate(r) if s == BREAK]
            if breaks and self.rng.random() < 0.5:
                del r[self.rng.choice(breaks)]
            elif r:
                r.insert(self.rng.randrange(1, len(r) + 1), BREAK)
            if self.rng.random() < 0.5:
                return Routes(tuple(tuple(x) for x in routes)), removed
        assigned = [(j, i) for j, r in enumerate(routes) for i, s in enumerate(r) if s != BREAK]
        if not assigned:
            return Routes(tuple(tuple(x) for x in routes)), removed
        if kind < 0.3:
            j, i = self.rng.choice(assigned)
            if self.rng.random() < 0.5 and i + 2 <= len(routes[j]):
                # reverse a stretch of one route (2-opt)
                k = self.rng.randint(i + 2, min(len(routes[j]), i + 8))
                routes[j][i:k] = reversed(routes[j][i:k])
            elif self.near[routes[j][i]]:
                # a vehicle goes to a neighbouring site instead (a UGV stops short or goes on)
                t = self.rng.choice(self.near[routes[j][i]])
                for r in routes:
                    while t in r:
                        r.remove(t)
                if i < len(routes[j]):
                    routes[j][i] = t
            return Routes(tuple(tuple(_squeeze(_trim(x))) for x in routes)), removed
        if kind < 0.5:
            k = self.rng.randint(1, 4)
            picks = self.rng.sample(assigned, min(k, len(assigned)))
            targets = {routes[j][i] for j, i in picks}
        elif kind < 0.75:
            j, i = self.rng.choice(assigned)
            n = self.rng.randint(2, 5)
            targets = {s for s in routes[j][i : i + n] if s != BREAK}
        else:
            _, i0 = j0 = self.rng.choice(assigned)
            s0 = routes[j0[0]][i0]
            targets = {s0, *self.near[s0][: self.rng.randint(1, 4)]}
        for r in routes:
            for s in list(r):
                if s in targets:
                    r.remove(s)
                    removed.append(s)
        self.rng.shuffle(removed)
        return Routes(tuple(tuple(_squeeze(_trim(x))) for x in routes)), removed

    def kick(self, cand: Routes) -> Decoded:
        """A large random perturbation: a quarter of the sites removed and put back."""
        routes = [list(r) for r in cand.routes]
        sites = [s for r in routes for s in r if s != BREAK]
        if not sites:
            return self.eval(cand)
        out = set(self.rng.sample(sites, max(1, len(sites) // 4)))
        kept = Routes(tuple(tuple(_squeeze(_trim([s for s in r if s not in out]))) for r in routes))
        removed = list(out)
        self.rng.shuffle(removed)
        for s in removed:
            kept = self.insert(kept, s)
        for s in sorted(self.eval(kept).uncovered):
            kept = self.insert(kept, s)
        return self.eval(kept)

    def run(
        self,
        starts: list[Decoded],
        deadline: float,
        stopped: Callable[[], bool],
        max_moves: int | None = None,
    ) -> None:
        """Simulated-annealing LNS in independent lanes, one per start, taken in turn.

        A lane that finds nothing better for a while restarts from the best
        candidate so far or from a fresh random construction.
        """
        for dec in starts:
            self._keep(dec)
        lanes = [_Lane(dec) for dec in sorted(starts, key=lambda x: x.cost)][: self.lanes]
        t0 = time.monotonic()
        span = max(_MIN_SEARCH_S, deadline - t0)
        while time.monotonic() < deadline and not stopped():
            lane = lanes[self.moves % len(lanes)]
            partial, removed = self.destroy(lane.current.routes)
            cand = partial
            for s in removed:
                cand = self.insert(cand, s)
            # sites that a removal uncovered are put back too
            for s in sorted(self.eval(cand).uncovered):
                cand = self.insert(cand, s)
            new = self.eval(cand)
            self.moves += 1
            if max_moves is not None:
                frac = self.moves / max_moves
                if self.moves >= max_moves:
                    break
            else:
                frac = min(1.0, (time.monotonic() - t0) / span)
            temp = max(1e-6, 0.01 * min(lane.best, 1e5) * (1.0 - frac))
            delta = new.cost - lane.current.cost
            if delta <= 0 or self.rng.random() < math.exp(-delta / temp):
                lane.current = new
            if lane.current.cost < lane.best - 1e-6:
                lane.best, lane.since = lane.current.cost, 0
            else:
                lane.since += 1
            if lane.since >= _STALL_MOVES:
                elite = self.elite()
                if elite and self.rng.random() < _KICK_SHARE:
                    lane.current = self.kick(self.rng.choice(elite[:3]).routes)
                elif elite:
                    lane.current = elite[0]
                else:
                    lane.current = self.construct("random")
                lane.best, lane.since = lane.current.cost, 0


@dataclass
class _Lane:
    current: Decoded
    best: float = math.inf
    since: int = 0

    def __post_init__(self) -> None:
        self.best = self.current.cost


def _nearest_sites(xy: Sequence[XY], n: int, i: int) -> list[int]:
    """The five sites nearest to site i among the first n (i itself sorts first)."""
    return sorted(range(n), key=lambda j: math.dist(xy[i], xy[j]))[1:6]


def _trim(route: list[int]) -> list[int]:
    """No route starts or ends with a recharge break."""
    while route and route[0] == BREAK:
        route.pop(0)
    while route and route[-1] == BREAK:
        route.pop()
    return route


def _squeeze(route: list[int]) -> list[int]:
    out: list[int] = []
    for s in route:
        if s == BREAK and out and out[-1] == BREAK:
            continue
        out.append(s)
    return out


def routes_of_plan(decoder: Decoder, plan: Plan) -> Routes:
    """The routes a plan flies: each site to the vehicle that reaches it first, in order.

    A UAV's route is cut (BREAK) wherever it was on the ground between two of its sites.
    """
    problem = decoder.problem
    sim = simulate(plan, problem.model)
    radius = decoder.radius
    first: dict[int, tuple[float, str]] = {}
    for vid in decoder.order:
        for seg in sim.segments(vid):
            if seg.mode in ("dock", "landed") or seg.duration <= 0:
                continue
            for i, c in enumerate(decoder.site_xy):
                t = first_within(seg, c, radius)
                if t is not None and (i not in first or t < first[i][0]):
                    first[i] = (t, vid)
    routes: list[tuple[int, ...]] = []
    for vid in decoder.order:
        mine = sorted((t, i) for i, (t, v) in first.items() if v == vid)
        route: list[int] = []
        grounds = [(s.t0, s.t1) for s in sim.segments(vid) if s.mode in ("dock", "landed")]
        prev_t: float | None = None
        for t, i in mine:
            if (
                vid in decoder.uav_ids
                and prev_t is not None
                and any(prev_t < a < t for a, _ in grounds)
            ):
                route.append(BREAK)
            route.append(i)
            prev_t = t
        routes.append(tuple(route))
    return Routes(tuple(routes))
