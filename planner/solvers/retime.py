"""Continuous re-timing: every vehicle runs at its own pace between rendezvous.

A solver in the chain of Algorithm 1 that keeps the incumbent's geometry (the
same straight legs, road paths, rendezvous points and docking hosts, so every
task site is still passed) and recomputes its timing in continuous time:

- every move runs at the vehicle's top speed (for both vehicle types the
  energy per metre falls with speed up to the limit, and time is the
  objective); a vehicle that must wait for a partner waits in the cheapest way
  the rules allow (`planner.discrete.system.flight_energy` picks cruise, dash and
  hover, or dash and land);
- waits that synchronise nothing disappear;
- each charge lasts only as long as the next leg needs (down to the reserve),
  computed from the exact continuous model and corrected over a few
  re-simulations;
- a UAV's docking on a UGV stays tied to the same two UGV breakpoints, so the
  order of events on every UGV, and its pad occupancy, is the incumbent's;
- where UGVs cannot carry UAVs (`rules.ugv_carries_uavs: false`), a UGV's move never
  overlaps a UAV's dock on it: the UGV parks before the UAV lands and waits until it
  takes off (or, for a UAV resting on it after its end, to the end); an incumbent that
  carries a UAV cannot be re-timed into one that does not.

The schedule is a longest-path problem over the breakpoints (synchronised
breakpoints of a UAV and its host are one event), solved in integer
milliseconds so rounding never makes a move faster than the limit.
"""

from __future__ import annotations

import itertools
import math
from collections import defaultdict
from dataclasses import dataclass, field, replace
from typing import Literal

from planner.continuous.flight import FlightOption, flight_energy
from planner.continuous.implementation import Simulation, simulate
from planner.continuous.verify import STATIONARY_TOL_M
from planner.model.errors import PlanningError, VerificationFailed
from planner.model.plan import Breakpoint, Plan, VehiclePlan
from planner.model.problem import PlanningProblem, UavAgent
from planner.solvers.api import Budget, SolverResult, verified

__all__ = ["RetimeSolver", "retime"]

XY = tuple[float, float]
_SYNC_S = 1e-3  # breakpoints this close in time are the same instant


@dataclass
class _Vehicle:
    id: str
    type: Literal["uav", "ugv"]
    points: list[Breakpoint]
    vmax: float


@dataclass
class _Graph:
    parent: dict[tuple[str, int], tuple[str, int]] = field(default_factory=dict)
    edges: list[tuple[tuple[str, int], tuple[str, int], int]] = field(default_factory=list)

    def find(self, k: tuple[str, int]) -> tuple[str, int]:
        self.parent.setdefault(k, k)
        while self.parent[k] != k:
            self.parent[k] = self.parent[self.parent[k]]
            k = self.parent[k]
        return k

    def union(self, a: tuple[str, int], b: tuple[str, int]) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            self.parent[rb] = ra


def _split_at(points: list[Breakpoint], t: float) -> int:
    """The index of the breakpoint at time t, inserting one inside a segment if needed."""
    for i, bp in enumerate(points):
        if abs(bp.t - t) <= _SYNC_S:
            return i
        if bp.t > t:
            a = points[i - 1]
            s = (t - a.t) / (bp.t - a.t)
            x, y = a.x + s * (bp.x - a.x), a.y + s * (bp.y - a.y)
            points.insert(i, Breakpoint(t, x, y, a.mode, host=a.host))
            return i
    raise ValueError(f"time {t} is after the timeline ends")


def _vehicles(plan: Plan, problem: PlanningProblem) -> dict[str, _Vehicle]:
    out = {}
    for vp in plan.vehicles:
        agent = problem.agent(vp.id)
        out[vp.id] = _Vehicle(vp.id, vp.type, list(vp.timeline), agent.max_speed_mps)
    return out


def _dock_spans(v: _Vehicle) -> list[tuple[float, float, str]]:
    """(start, end, host) of a UAV's docks on UGVs, and of a final landing on one."""
    spans = []
    pts = v.points
    for a, b in itertools.pairwise(pts):
        if a.mode == "dock" and a.host is not None:
            spans.append((a.t, b.t, a.host))
    return spans


def _build_graph(
    vehicles: dict[str, _Vehicle], problem: PlanningProblem, need_ms: dict[tuple[str, float], int]
) -> tuple[_Graph, dict[tuple[str, float], tuple[str, int]]]:
    """Breakpoints as events, sync pairs merged, minimum durations as edges."""
    ugvs = {vid for vid, v in vehicles.items() if v.type == "ugv"}
    # Make every UAV dock start / end on a UGV a breakpoint of that UGV.
    for v in vehicles.values():
        if v.type != "uav":
            continue
        for t0, t1, host in _dock_spans(v):
            if host in ugvs:
                _split_at(vehicles[host].points, t0)
                _split_at(vehicles[host].points, min(t1, vehicles[host].points[-1].t))
    g = _Graph()
    index_of_time: dict[tuple[str, float], tuple[str, int]] = {}
    for v in vehicles.values():
        for i, bp in enumerate(v.points):
            g.find((v.id, i))
            index_of_time[(v.id, round(bp.t, 3))] = (v.id, i)
    rules = problem.rules
    for v in vehicles.values():
        pts = v.points
        for i, (a, b) in enumerate(itertools.pairwise(pts)):
            w = 0.0
            if a.mode == "move":
                w = math.dist((a.x, a.y), (b.x, b.y)) / v.vmax
            elif a.mode in ("dock", "landed") and v.type == "uav":
                prev_air = i > 0 and pts[i - 1].mode in ("move", "hover")
                next_air = b.mode in ("move", "hover")
                w = rules.landing_time_s * prev_air + rules.takeoff_time_s * next_air
                if a.mode == "dock":
                    w += need_ms.get((v.id, round(a.t, 3)), 0) / 1000.0
            g.edges.append(((v.id, i), (v.id, i + 1), math.ceil(w * 1000.0 - 1e-6)))
        if v.type == "uav":
            for i, (a, b) in enumerate(itertools.pairwise(pts)):
                if a.mode == "dock" and a.host in ugvs:
                    ugv = vehicles[a.host]
                    j0 = _index_at(ugv, a.t)
                    j1 = _index_at(ugv, min(b.t, ugv.points[-1].t))
                    g.union((ugv.id, j0), (v.id, i))
                    if b.t <= ugv.points[-1].t + _SYNC_S:
                        g.union((ugv.id, j1), (v.id, i + 1))
    if rules.single_pad_operations:
        g.edges += _pad_order(vehicles, problem)
    if not rules.ugv_carries_uavs:
        # (a UGV arriving as a UAV lands on it is one event already: no edge needed)
        parked = _parked_under_docks(vehicles, problem)
        g.edges += [e for e in parked if g.find(e[0]) != g.find(e[1])]
    # Every vehicle's first breakpoint is the same event: the start (vehicle ids are not empty).
    for vid in vehicles:
        g.union((vid, 0), (next(iter(vehicles)), 0))
    return g, index_of_time


def _pad_order(
    vehicles: dict[str, _Vehicle], problem: PlanningProblem
) -> list[tuple[tuple[str, int], tuple[str, int], int]]:
    """One landing or take-off at a time on each host, in the incumbent's order.

    A landing window opens at its ground segment's first breakpoint and lasts
    `landing_time_s`; a take-off window closes at the breakpoint after its ground
    segment and lasts `takeoff_time_s` (planner.continuous.segments.GroundPhase). Each
    window on a host must close before the next one opens: an edge from the anchor
    of one to the anchor of the next, for the pairs the incumbent already keeps apart.
    """
    rules = problem.rules
    land, lift = rules.landing_time_s, rules.takeoff_time_s
    air = ("move", "hover")
    # host -> (lo, hi, anchor, offset of lo from the anchor, offset of hi, uav)
    windows: dict[str, list[tuple[float, float, tuple[str, int], float, float, str]]] = {}
    for v in vehicles.values():
        if v.type != "uav":
            continue
        pts = v.points
        for i in range(len(pts) - 1):
            a = pts[i]
            if a.mode not in ("dock", "landed") or a.host is None:
                continue
            if i > 0 and pts[i - 1].mode in air:
                w = (a.t, a.t + land, (v.id, i), 0.0, land, v.id)
                windows.setdefault(a.host, []).append(w)
            if pts[i + 1].mode in air:
                b = pts[i + 1]
                w = (b.t - lift, b.t, (v.id, i + 1), -lift, 0.0, v.id)
                windows.setdefault(a.host, []).append(w)
    edges = []
    for ws in windows.values():
        ws.sort()
        for w1, w2 in itertools.pairwise(ws):
            if w1[5] != w2[5] and w1[1] <= w2[0] + 1e-6:
                weight = w1[4] - w2[3]  # hi1 <= lo2
                edges.append((w1[2], w2[2], math.ceil(weight * 1000.0 - 1e-6)))
    return edges


def _parked_under_docks(
    vehicles: dict[str, _Vehicle], problem: PlanningProblem
) -> list[tuple[tuple[str, int], tuple[str, int], int]]:
    """No UGV carries a UAV: each UGV move ends before a dock on it starts, or starts after
    the dock ends (edges in the incumbent's order); a UAV resting on a UGV after its end
    comes after the UGV's last move. Raises if the incumbent itself carries one."""
    draft = replace(
        _plan_of(vehicles, problem), mission_time_s=max(v.points[-1].t for v in vehicles.values())
    )
    sim = simulate(draft, problem.model)
    edges = []
    for v in vehicles.values():
        if v.type != "uav":
            continue
        end = len(v.points) - 1
        for host, t0, t1 in sim.dock_spans(v.id):
            ugv = vehicles[host]
            i0 = _index_at(v, t0)
            i1 = end if t1 >= v.points[-1].t - _SYNC_S else _index_at(v, t1)
            open_end = i1 == end  # resting on it from its end: to the UGV's own end
            for j, (a, b) in enumerate(itertools.pairwise(ugv.points)):
                d = math.dist((a.x, a.y), (b.x, b.y))
                if a.mode != "move" or d <= 1e-9:
                    continue
                if b.t <= t0 + _SYNC_S:
                    edges.append(((host, j + 1), (v.id, i0), 0))
                    continue
                if a.t >= t1 - _SYNC_S and not open_end:
                    edges.append(((v.id, i1), (host, j), 0))
                    continue
                # An overlap: the incumbent's millisecond rounding (a UGV parking a few ms
                # after the UAV landed) is put in order; a real drive cannot be.
                lo, hi = max(a.t, t0), min(b.t, t1)
                if d * (hi - lo) / (b.t - a.t) > STATIONARY_TOL_M:
                    raise PlanningError(f"the incumbent carries {v.id} on {host} at t={lo:.1f}s")
                if a.t < t0 and b.t <= t1:
                    edges.append(((host, j + 1), (v.id, i0), 0))
                elif b.t > t1 and a.t >= t0 and not open_end:
                    edges.append(((v.id, i1), (host, j), 0))
    return edges


def _plan_of(vehicles: dict[str, _Vehicle], problem: PlanningProblem) -> Plan:
    """The vehicles' breakpoints (those the graph splits in included) as a plan."""
    return Plan(
        scenario=problem.world.scenario,
        origin_lat=problem.world.origin_lat,
        origin_lon=problem.world.origin_lon,
        task_sites=problem.sites,
        vehicles=tuple(
            VehiclePlan(v.id, v.type, _initial(problem, v.id), tuple(v.points))
            for v in vehicles.values()
        ),
        mission_time_s=0.0,
        coverage_time_s=None,
    )


def _index_at(v: _Vehicle, t: float) -> int:
    for i, bp in enumerate(v.points):
        if abs(bp.t - t) <= _SYNC_S:
            return i
    raise ValueError(f"{v.id} has no breakpoint at {t}")


def _schedule(g: _Graph) -> dict[tuple[str, int], int]:
    """Earliest event times (ms): the longest path from the common start."""
    out_edges: dict[tuple[str, int], list[tuple[tuple[str, int], int]]] = defaultdict(list)
    indeg: dict[tuple[str, int], int] = defaultdict(int)
    nodes = {g.find(k) for k in g.parent}
    for a, b, w in g.edges:
        ra, rb = g.find(a), g.find(b)
        out_edges[ra].append((rb, w))
        indeg[rb] += 1
    tau = {n: 0 for n in nodes}
    ready = [n for n in nodes if indeg[n] == 0]
    seen = 0
    while ready:
        n = ready.pop()
        seen += 1
        for m, w in out_edges[n]:
            tau[m] = max(tau[m], tau[n] + w)
            indeg[m] -= 1
            if indeg[m] == 0:
                ready.append(m)
    if seen != len(nodes):
        raise PlanningError("the incumbent's synchronisations form a cycle")
    return {k: tau[g.find(k)] for k in g.parent}


def _timelines(
    vehicles: dict[str, _Vehicle], tau: dict[tuple[str, int], int], problem: PlanningProblem
) -> list[VehiclePlan]:
    rules = problem.rules
    world = problem.world
    out = []
    for v in vehicles.values():
        pts = v.points
        new: list[Breakpoint] = []
        agent = problem.agent(v.id)
        spec = agent.spec if isinstance(agent, UavAgent) else None
        for i, (a, b) in enumerate(itertools.pairwise(pts)):
            t0, t1 = tau[(v.id, i)] / 1000.0, tau[(v.id, i + 1)] / 1000.0
            if t1 <= t0:
                continue
            bp = replace(a, t=t0, energy_j=None)
            if a.mode != "move":
                new.append(bp)
                continue
            d = math.dist((a.x, a.y), (b.x, b.y))
            dash = math.ceil(d / v.vmax * 1000.0 - 1e-6) / 1000.0
            if t1 - t0 <= dash + 1e-3:
                new.append(bp)
                continue
            if v.type == "ugv":
                new += [bp, Breakpoint(t0 + dash, b.x, b.y, "wait")]
                continue
            if spec is None:
                raise PlanningError(f"{v.id} has no UAV spec")
            _, option = flight_energy(spec, rules, d, t1 - t0)
            if option is FlightOption.CRUISE:
                new.append(bp)
            elif option is FlightOption.DASH_HOVER:
                new += [bp, Breakpoint(t0 + dash, b.x, b.y, "hover")]
            else:
                depot = world.depot_at(b.x, b.y)
                wait = (
                    Breakpoint(t0 + dash, b.x, b.y, "dock", host=depot.id)
                    if depot is not None
                    else Breakpoint(t0 + dash, b.x, b.y, "landed")
                )
                new += [bp, wait]
        last = pts[-1]
        new.append(replace(last, t=tau[(v.id, len(pts) - 1)] / 1000.0, energy_j=None))
        if len(new) == 1:
            new.insert(0, replace(pts[0], t=0.0, mode="dock" if v.type == "uav" else "wait"))
            new[-1] = replace(new[-1], t=max(new[-1].t, 0.001))
        out.append(VehiclePlan(v.id, v.type, _initial(problem, v.id), tuple(_dedupe(new))))
    return out


def _initial(problem: PlanningProblem, vid: str) -> float:
    return problem.start.vehicle(vid).energy_j


def _dedupe(points: list[Breakpoint]) -> list[Breakpoint]:
    out: list[Breakpoint] = []
    for bp in points:
        if out and bp.t <= out[-1].t:
            out[-1] = replace(bp, t=out[-1].t) if bp.mode == "end" else out[-1]
            continue
        same = out and out[-1].mode == bp.mode and out[-1].host == bp.host and bp.mode != "move"
        if same and math.dist((out[-1].x, out[-1].y), (bp.x, bp.y)) < 1e-6:
            continue
        out.append(bp)
    return out


def _charge_needs(
    plan: Plan, sim: Simulation, problem: PlanningProblem, margin_j: float
) -> dict[tuple[str, float], int]:
    """For every UAV dock: how long it must last (ms) for the next leg to keep the reserve."""
    needs: dict[tuple[str, float], int] = {}
    for vp in plan.vehicles:
        if vp.type != "uav":
            continue
        agent = problem.agent(vp.id)
        if not isinstance(agent, UavAgent):
            continue
        spec, reserve = agent.spec, agent.reserve_j
        tl = vp.timeline
        # A dock span: consecutive dock segments on one host; the next leg runs to the next span.
        spans: list[tuple[int, int]] = []
        for i, bp in enumerate(tl[:-1]):
            if bp.mode != "dock":
                continue
            if spans and spans[-1][1] == i and tl[spans[-1][0]].host == bp.host:
                spans[-1] = (spans[-1][0], i + 1)
            else:
                spans.append((i, i + 1))
        for n, (i, j) in enumerate(spans):
            t_start, t_end = tl[i].t, tl[j].t
            leg_end = tl[spans[n + 1][0]].t if n + 1 < len(spans) else tl[-1].t
            e_out = sim.energy_at(vp.id, t_end)
            trace = [e for t, e in sim.energy_trace(vp.id) if t_end <= t <= leg_end]
            low = min([e_out, *trace])
            target = min(spec.capacity_j * 0.9995, e_out - (low - reserve) + margin_j)
            e_in = sim.energy_at(vp.id, t_start)
            seconds = spec.time_to_charge(e_in, target) if target > e_in else 0.0
            needs[(vp.id, round(t_start, 3))] = math.ceil(seconds * 1000.0)
    return needs


def retime(plan: Plan, problem: PlanningProblem, *, iterations: int = 6) -> Plan:
    """The incumbent's geometry on its fastest schedule; raises if no verified retiming."""
    margin = 0.0
    current = plan
    sim = simulate(current, problem.model)
    needs = _charge_needs(current, sim, problem, margin)
    last_error = "no iteration ran"
    for attempt in range(iterations):
        vehicles = _vehicles(plan, problem)
        # The needs are keyed by the incumbent's dock start times.
        g, _ = _build_graph(vehicles, problem, needs)
        tau = _schedule(g)
        timelines = _timelines(vehicles, tau, problem)
        t_end = max(vp.end_time for vp in timelines)
        candidate = replace(
            plan, vehicles=tuple(timelines), mission_time_s=t_end, coverage_time_s=None
        )
        sim = simulate(candidate, problem.model)
        candidate = replace(candidate, coverage_time_s=sim.coverage_time_s)
        try:
            verified(candidate, problem)
            return candidate
        except VerificationFailed as exc:
            last_error = str(exc)
        # Map the new dock energies back to the incumbent's dock keys and grow the needs.
        low = {vid: sim.min_energy_j.get(vid, 0.0) for vid in sim.vehicles}
        short = [vid for vid, e in low.items() if e < problem.agent(vid).reserve_j]
        if not short:
            break
        margin += 0.01 * max((a.capacity_j for a in problem.uavs), default=0.0) * (attempt + 1)
        needs = {k: int(v * 1.15) + 5000 for k, v in needs.items()}
    raise VerificationFailed(f"re-timing did not verify: {last_error}")


@dataclass
class RetimeSolver:
    """Algorithm 1 solver: the incumbent re-timed in continuous time (needs an incumbent)."""

    name: str = "retime"

    def solve(
        self, problem: PlanningProblem, budget: Budget, incumbent: Plan | None = None
    ) -> SolverResult:
        if incumbent is None:
            raise PlanningError("re-timing needs an incumbent plan")
        plan = retime(incumbent, problem)
        report = verified(plan, problem)
        return SolverResult(plan, report, {"from_s": incumbent.mission_time_s})
