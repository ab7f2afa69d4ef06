"""Agent-level optimisation (AO): paper, Section "Agent-level Optimization (AO)".

AO re-plans one UAV at a time while every other vehicle keeps the incumbent's
timeline, as a vehicle-routing problem in Z3 over discrete spatial nodes with
continuous (Real) time and energy:

* N^v, the sites to visit: the task sites that no other *UAV* visits in the
  incumbent. A site only this UAV visits is required; a site that a UGV also
  visits is optional with the UGV's first-visit time c_s: the team may stop
  the UGVs at the mission end T (their prefix up to T is kept), so a site the
  UGV reaches after T must be covered by this UAV (``covered or T >= c_s``).
  This is how AO can shorten a mission that a UGV ends: the UAV takes over the
  UGV's last sites. Sites another UAV visits are covered whatever this one does.
* N^d, the depots (charging or not), each with a few copies so that the route
  can charge there more than once; N^g, the UGV rendezvous nodes: the UGV's
  position at each of its breakpoint times gamma^g (and at the incumbent's dock
  instants), active exactly then (``rho = N^g_q => gamma = gamma^g_q``);
  Y~, the incumbent UAV's own breakpoint positions (one node per visit), so
  that the incumbent's order is a feasible point (Theorem 3).
* The route rho(0), rho(1), ... is a path of successor arcs from the start
  node (rho(k+1) = next(rho(k))): the same sequence as the paper's rho(k) for
  k <= K = number of nodes, with N^2 transition constraints instead of K N^2.
* A flight arc i -> j of length d is flown as pieces at speeds v_s (distances
  D_s >= 0, sum D_s = d): time sum D_s / v_s and energy sum D_s Pe_a(v_s) / v_s,
  linear in D_s and exact for the plan that flies those pieces (phi_gamma,
  psi_eta of the paper at the chosen speed). A ride arc q -> q' between two
  rendezvous of one UGV is docked: it lasts gamma_q' - gamma_q and charges.
* Slack at a node (the paper's gamma_j, eta_j, here continuous): a hover
  (Pe_a(0) per second), a landing off-pad (if the scenario allows it) or a
  dock at a depot, with the landing / take-off time and energy of the rules.
* Energy >= reserve (+ a small margin for the plan file's millisecond
  rounding) after every drain; the end is a dock at a depot or on a UGV.

Conservative on purpose (Theorem 1 must hold for the re-simulated plan):
charging is counted at the constant 310.8 W of Eq. (aircharge) and only up to
the knee (a charge ends at or below the knee, or is zero), while the real
dock keeps charging along the tail until take-off; a charge on a UGV excludes
the landing and take-off windows and the time the UGV drives faster than the
charging limit; a charge at a depot starts at a multiple of gamma_d (the
paper's depot-timing constraint, on by default); the UGV is billed for the
*most* a ride could deliver. The model's energy is therefore a lower bound
of the continuous model's (the system is monotone, Corollary 1).

AO requires f(new) <= f(incumbent) and pushes for strict improvement by
bisection on the objective bound, per UAV in a process pool; it verifies
every candidate with the continuous-model check and returns the incumbent
itself when nothing better passes.
"""

from __future__ import annotations

import concurrent.futures as cf
import itertools
import math
import multiprocessing
import os
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace

import z3

from planner.errors import PlanningError, VerificationFailed
from planner.implementation import Segment, Simulation, first_within, segments_of, simulate
from planner.plan import Breakpoint, Mode, Plan, VehiclePlan
from planner.problem import PlanningProblem
from planner.solvers import Budget, SolverResult, verified

__all__ = ["AoNeedsIncumbent", "AoRoute", "AoSolver", "AoTask", "ao_tasks", "build_model"]

XY = tuple[float, float]
INF = math.inf
SPEED_MARGIN_MPS = 0.02  # plan files round times to 1 ms; 16 m/s * 1 ms would exceed 1 cm
ENERGY_MARGIN_J = 50.0  # and the rounding moves energies by a fraction of a joule per segment
COVER_MARGIN_M = 1.0
_EPS = 1e-6


class AoNeedsIncumbent(PlanningError):
    """AO improves a plan; it cannot start from nothing."""


# Plain data sent to the worker processes (Z3 objects do not pickle) ----------


@dataclass(frozen=True, slots=True)
class Node:
    kind: str  # "start" | "site" | "depot" | "rdv"
    x: float
    y: float
    host: str | None = None  # depot id or UGV id
    gamma: float = 0.0  # rdv: the UGV's timestamp gamma^g_q
    charges: bool = False
    final_ok: bool = False  # the route may end here (every pad not already taken)
    can_land: bool = True  # rdv: landing on the UGV at gamma is allowed (speed, single pad)
    can_takeoff: bool = True
    windows: tuple[tuple[float, float], ...] = ()  # depot: other UAVs' landing/take-off windows
    full: tuple[tuple[float, float], ...] = ()  # depot: intervals when others take every pad


@dataclass(frozen=True, slots=True)
class Arc:
    i: int
    j: int
    ride: bool
    length_m: float = 0.0
    charge_s: float = 0.0  # ride: seconds the UAV surely charges
    span_s: float = 0.0  # ride: gamma_j - gamma_i
    covers: tuple[str, ...] = ()  # flight: sites within the visit radius of the leg


@dataclass(frozen=True)
class AoTask:
    """One UAV's AO problem, as plain data."""

    uav: str
    nodes: tuple[Node, ...]
    arcs: tuple[Arc, ...]
    speeds: tuple[tuple[float, float], ...]  # (v m/s, Pe_a(v) / v J per metre)
    hover_w: float
    energy0_j: float
    reserve_j: float
    knee_j: float
    charge_w: float
    landing: tuple[float, float]  # (s, J)
    takeoff: tuple[float, float]
    off_pad: bool
    start_mode: str  # "depot" | "ground" | "air" | "ugv"
    depot_step_s: float | None
    required: tuple[str, ...]
    optional: tuple[tuple[str, float], ...]  # (site, c_s: when the fixed vehicles cover it)
    start_covers: tuple[str, ...]
    floor_s: float  # the other UAVs' finish: the bound cannot go below
    ceiling_s: float  # the incumbent's mission time
    allowance: tuple[tuple[str, float], ...]  # UGV -> most this UAV may draw (J, P * span)
    route: tuple[tuple[int, bool], ...] | None  # the incumbent: (node, arrived by ride)
    finish_s: float  # the incumbent's finish for this UAV


@dataclass(frozen=True, slots=True)
class Visit:
    node: int
    ride_in: bool
    arrive_s: float
    stay_s: float
    leave_s: float
    energy_j: float
    ground: bool
    prelanded: bool
    splits: tuple[tuple[float, float], ...]  # the leg out: (speed, metres)


@dataclass(frozen=True)
class AoRoute:
    uav: str
    visits: tuple[Visit, ...]
    finish_s: float
    bound_s: float
    checks: tuple[tuple[str, float, str, float], ...] = ()  # (phase, bound, result, s)


# Reading the incumbent --------------------------------------------------------


def finish_time(vp: VehiclePlan, landing_s: float) -> float:
    """When a UAV is in its final rest: after its last airborne segment and a landing."""
    tl = vp.timeline
    for i in range(len(tl) - 2, -1, -1):
        if tl[i].mode in ("move", "hover"):
            nxt = tl[i + 1]
            return nxt.t if nxt.mode == "end" else min(tl[-1].t, nxt.t + landing_s)
    return 0.0


def _visits(segs: Iterable[Segment], end: Breakpoint, ugvs: set[str], sites, r: float):
    """First time a vehicle's own implementation comes within r of each site."""
    out: dict[str, float] = {}
    for s in segs:
        if s.mode == "dock" and s.host in ugvs:
            continue  # riding: the UGV sees the same points itself
        for site in sites:
            if site.id not in out:
                t = first_within(s, (site.x, site.y), r)
                if t is not None:
                    out[site.id] = t
    for site in sites:
        if math.dist((end.x, end.y), (site.x, site.y)) <= r + 1e-9:
            out.setdefault(site.id, end.t)
    return out


def _occupancy(sim: Simulation, others: Sequence[str], host: str, pads: int | None):
    """Intervals in which the other UAVs take every pad of `host` (the last may be open)."""
    if pads is None:
        return ()
    ev = list(sim.events)
    probes = [(a, b, 0.5 * (a + b)) for a, b in itertools.pairwise(ev)]
    probes.append((ev[-1], INF, ev[-1] + 1.0))
    out: list[tuple[float, float]] = []
    for a, b, mid in probes:
        if sum(sim.host_at(u, mid) == host for u in others) >= pads:
            if out and abs(out[-1][1] - a) < 1e-9:
                out[-1] = (out[-1][0], b)
            else:
                out.append((a, b))
    return tuple(out)


def _overlaps(lo: float, hi: float, intervals: Iterable[tuple[float, float]]) -> bool:
    return any(lo < b - 1e-9 and a < hi - 1e-9 for a, b in intervals)


def _slow_time(sim: Simulation, ugv: str, t0: float, t1: float, limit: float | None) -> float:
    if t1 <= t0:
        return 0.0
    if limit is None:
        return t1 - t0
    total = 0.0
    for s in sim.segments(ugv):
        lo, hi = max(t0, s.t0), min(t1, s.t1)
        if hi > lo and s.speed <= limit + 1e-9:
            total += hi - lo
    return total + max(0.0, t1 - max(t0, sim.end_time(ugv)))


class _Book:
    """Creates the nodes of one UAV's problem and reads its incumbent route."""

    def __init__(self, problem: PlanningProblem, sim: Simulation, uav: str) -> None:
        self.p, self.sim, self.uav = problem, sim, uav
        self.rules = problem.rules
        self.others = [a.id for a in problem.uavs if a.id != uav]
        self.nodes: list[Node] = []
        self._rdv: dict[tuple[str, float], int] = {}
        self.windows: dict[str, list[tuple[float, float]]] = {}
        if self.rules.single_pad_operations:
            for w in self.others:
                for ph in sim.ground_phases(w):
                    if ph.segment.mode == "dock" and ph.segment.host:
                        self.windows.setdefault(ph.segment.host, []).extend(ph.windows)
        self.full = {
            d.id: _occupancy(sim, self.others, d.id, d.uav_pads) for d in problem.world.depots
        }
        for g in problem.ugvs:
            pads = g.ugv.pads if g.ugv else 0
            self.full[g.id] = _occupancy(sim, self.others, g.id, pads)

    def add(self, node: Node) -> int:
        self.nodes.append(node)
        return len(self.nodes) - 1

    def waypoint(self, xy: XY) -> int:
        return self.add(Node("site", xy[0], xy[1]))

    def depot(self, depot_id: str) -> int:
        d = self.p.world.depot(depot_id)
        win = tuple(self.windows.get(d.id, ()))
        full = self.full[d.id]
        final_ok = not any(b == INF for _, b in full)
        return self.add(
            Node("depot", d.x, d.y, d.id, 0.0, d.charges_uavs, final_ok, True, True, win, full)
        )

    def rdv(self, ugv: str, t: float) -> int:
        key = (ugv, round(t, 6))
        if key in self._rdv:
            return self._rdv[key]
        r, sim = self.rules, self.sim
        x, y = sim.position_at(ugv, t)
        lim = r.ugv_max_speed_docking_mps
        wins = self.windows.get(ugv, ())
        land = (t, t + r.landing_time_s)
        take = (t - r.takeoff_time_s, t)
        can_land = (lim is None or sim.max_speed_between(ugv, *land) <= lim + 1e-9) and not (
            r.landing_time_s > 0 and _overlaps(*land, wins)
        )
        can_take = (lim is None or sim.max_speed_between(ugv, *take) <= lim + 1e-9) and not (
            r.takeoff_time_s > 0 and _overlaps(*take, wins)
        )
        final_ok = not _overlaps(t, INF, self.full[ugv])
        idx = self.add(Node("rdv", x, y, ugv, t, True, final_ok, can_land, can_take))
        self._rdv[key] = idx
        return idx

    def start(self) -> tuple[int, str]:
        st = self.p.start.vehicle(self.uav)
        kind = self.sim.host_kind(st.host)
        if kind == "ugv" and st.host is not None:
            idx = self.add(Node("start", st.x, st.y, st.host, 0.0, True, True))
            self._rdv[(st.host, 0.0)] = idx
            return idx, "ugv"
        if kind == "depot" and st.host is not None:
            d = self.p.world.depot(st.host)
            return self.add(Node("start", d.x, d.y, d.id, 0.0, d.charges_uavs, True)), "depot"
        return self.add(Node("start", st.x, st.y)), "air" if st.airborne else "ground"

    def incumbent_route(self, vp: VehiclePlan, start: int) -> list[tuple[int, bool]] | None:
        """The incumbent's order as nodes of this problem (new nodes for its stops)."""
        tl, ugvs = vp.timeline, {g.id for g in self.p.ugvs}
        route: list[tuple[int, bool]] = [(start, False)]
        cur, i = start, 0
        while i < len(tl) - 1:
            bp, nxt = tl[i], tl[i + 1]
            node = self.nodes[cur]
            if bp.mode == "move":
                host = nxt.host if nxt.mode in ("dock", "end") else None
                if host in ugvs and host is not None:
                    cur = self.rdv(host, nxt.t)
                elif host is not None and self.sim.host_kind(host) == "depot":
                    cur = self.depot(host)
                elif nxt.mode == "end":
                    depot = self.p.world.depot_at(nxt.x, nxt.y)
                    if depot is None:
                        return None
                    cur = self.depot(depot.id)
                else:
                    cur = self.waypoint((nxt.x, nxt.y))
                route.append((cur, False))
                i += 1
            elif bp.mode == "dock" and bp.host in ugvs and bp.host is not None:
                if not (node.host == bp.host and abs(node.gamma - bp.t) < 1e-6):
                    cur = self.rdv(bp.host, bp.t)  # a zero-length flight onto the UGV
                    route.append((cur, False))
                j = i
                while tl[j].mode == "dock" and tl[j].host == bp.host:
                    j += 1
                if tl[j].mode == "end":
                    break
                cur = self.rdv(bp.host, tl[j].t)
                route.append((cur, True))
                i = j
            elif bp.mode == "dock":
                if not (node.kind in ("depot", "start") and node.host == bp.host):
                    if bp.host is None:
                        return None
                    cur = self.depot(bp.host)
                    route.append((cur, False))
                i += 1
            else:  # hover / landed: a stay, off the UGV
                if node.kind == "rdv" or (node.kind == "start" and node.host in ugvs):
                    cur = self.waypoint((bp.x, bp.y))
                    route.append((cur, False))
                i += 1
        last = self.nodes[cur]
        return route if last.final_ok and last.kind in ("depot", "rdv", "start") else None


def ao_tasks(
    problem: PlanningProblem, incumbent: Plan, *, align_depot_charging: bool = True
) -> list[AoTask]:
    """Every UAV's AO problem against `incumbent` (the other vehicles fixed)."""
    sim = simulate(incumbent, problem.fleet, problem.world)
    return [_task(problem, incumbent, sim, u.id, align_depot_charging) for u in problem.uavs]


def _task(problem: PlanningProblem, inc: Plan, sim: Simulation, uav: str, align: bool) -> AoTask:
    rules, world = problem.rules, problem.world
    agent = problem.agent(uav)
    spec = agent.uav
    if spec is None:
        raise PlanningError(f"{uav} is not a UAV")
    ugvs = {g.id for g in problem.ugvs}
    r = world.visit_radius_m
    sites = problem.sites
    seen = {v.id: _visits(sim.segments(v.id), v.timeline[-1], ugvs, sites, r) for v in inc.vehicles}
    finishes = {u.id: finish_time(inc.vehicle(u.id), rules.landing_time_s) for u in problem.uavs}
    others = [u.id for u in problem.uavs if u.id != uav]
    floor = max((finishes[w] for w in others), default=0.0)
    required, optional = [], []
    for s in sites:
        if any(s.id in seen[w] for w in others):
            continue
        c = min((seen[g][s.id] for g in ugvs if s.id in seen[g]), default=INF)
        if c == INF:
            required.append(s.id)
        elif c > floor + _EPS:
            optional.append((s.id, c))

    book = _Book(problem, sim, uav)
    start, start_mode = book.start()
    route = book.incumbent_route(inc.vehicle(uav), start)
    for d in world.depots:
        for _ in range(2 if d.charges_uavs else 1):
            book.depot(d.id)
    for g in ugvs:
        for bp in inc.vehicle(g).timeline:
            if 0.0 < bp.t < inc.mission_time_s - _EPS:
                book.rdv(g, bp.t)
    wanted = {sid for sid in required} | {sid for sid, _ in optional}
    nodes_xy = [(n.x, n.y) for n in book.nodes if n.kind in ("site", "depot")]
    for s in sites:
        if s.id in wanted and all(math.dist(p, (s.x, s.y)) > r - COVER_MARGIN_M for p in nodes_xy):
            book.waypoint((s.x, s.y))

    vcap = spec.max_speed_mps - SPEED_MARGIN_MPS
    speeds = {vcap}
    free_ground = rules.off_pad_landing and not any(
        (rules.landing_time_s, rules.landing_energy_j, rules.takeoff_time_s, rules.takeoff_energy_j)
    )
    if not free_ground:
        # Waiting in the air costs Pe_a(0); a slower leg can be cheaper than dash-and-hover.
        speeds.add(min(vcap, _min_power_speed(spec.power, vcap)))
        for s in segments_of(inc.vehicle(uav)):
            if s.mode == "move" and s.speed > 0.5:
                speeds.add(min(vcap, math.ceil(s.speed * 100.0) / 100.0))
    speed_table = tuple((v, spec.power.power_w(v) / v) for v in sorted(speeds))
    nodes = tuple(book.nodes)
    wanted_sites = [s for s in sites if s.id in wanted]
    arcs = _arcs(
        problem, sim, nodes, speed_table, wanted_sites, inc.mission_time_s, spec, book.full
    )
    st = nodes[start]
    start_covers = tuple(
        s.id for s in wanted_sites if math.dist((st.x, st.y), (s.x, s.y)) <= r - COVER_MARGIN_M
    )
    return AoTask(
        uav=uav,
        nodes=nodes,
        arcs=arcs,
        speeds=speed_table,
        hover_w=spec.power.hover_w(),
        energy0_j=problem.start.vehicle(uav).energy_j,
        reserve_j=agent.reserve_j + ENERGY_MARGIN_J,
        knee_j=min(spec.charge.knee_j, spec.capacity_j),
        charge_w=spec.charge.power_w,
        landing=(rules.landing_time_s, rules.landing_energy_j),
        takeoff=(rules.takeoff_time_s, rules.takeoff_energy_j),
        off_pad=rules.off_pad_landing,
        start_mode=start_mode,
        depot_step_s=problem.settings.time_step_s if align else None,
        required=tuple(required),
        optional=tuple(optional),
        start_covers=start_covers,
        floor_s=floor,
        ceiling_s=inc.mission_time_s,
        allowance=_allowances(problem, sim, inc, uav, spec.charge.power_w),
        route=None if route is None else tuple(route),
        finish_s=finishes[uav],
    )


def _min_power_speed(power, vcap: float) -> float:
    grid = [vcap * k / 200.0 for k in range(1, 201)]
    return min(grid, key=power.power_w)


def _allowances(problem, sim: Simulation, inc: Plan, uav: str, charge_w: float):
    """UGV energy: each UAV may draw at most its share of what the UGV's drive leaves over.

    The UGV's energy without any charging only falls, so the UGV never drops below its
    reserve if the UAVs' total charge is at most E0 - drive - reserve (divided by the
    charging efficiency). Draws are bounded by charge power times docked span.
    """
    out = []
    eff = problem.rules.ugv_charge_efficiency
    for g in problem.ugvs:
        spec = g.ugv
        if spec is None:
            continue
        drive = sum(spec.power.power_w(s.speed) * s.duration for s in sim.segments(g.id))
        head = (problem.start.vehicle(g.id).energy_j - drive - g.reserve_j) / eff
        spans = {}
        for u in problem.uavs:
            segs = sim.segments(u.id)
            spans[u.id] = sum(s.duration for s in segs if s.mode == "dock" and s.host == g.id)
        others = sum(charge_w * v for k, v in spans.items() if k != uav)
        out.append((g.id, max(charge_w * spans[uav], head - others)))
    return tuple(out)


def _seg_dist(p: XY, a: XY, b: XY) -> float:
    ax, ay = b[0] - a[0], b[1] - a[1]
    den = ax * ax + ay * ay
    s = 0.0 if den == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * ax + (p[1] - a[1]) * ay) / den))
    return math.dist(p, (a[0] + s * ax, a[1] + s * ay))


def _flight_ok(
    a: Node, b: Node, d: float, arrive: float, horizon: float, lt: float, off_pad: bool
) -> bool:
    """Prune flights that cannot be in a route, or that a ride or a stay does better."""
    if arrive > horizon:
        return False
    if d < 1e-6 and "rdv" not in (a.kind, b.kind) and not (a.kind != "depot" == b.kind):
        return False  # a zero-length hop could close a zero-time cycle (only site -> depot)
    if a.kind == "depot" and b.kind == "depot" and a.host == b.host:
        return False
    if b.kind != "rdv":
        return True
    if not (b.can_land or off_pad) or arrive > b.gamma + 1e-9:
        return False
    # Between two rendezvous of one UGV, riding along is never worse than flying.
    return not (a.kind == "rdv" and (a.host == b.host or b.gamma < a.gamma + d / 1e9 + lt))


def _arcs(problem, sim, nodes, speeds, sites, horizon, spec, full) -> tuple[Arc, ...]:
    rules = problem.rules
    lt, tt = rules.landing_time_s, rules.takeoff_time_s
    vfast, jpm_min = speeds[-1][0], min(w for _, w in speeds)
    reach = spec.capacity_j / jpm_min
    r = problem.world.visit_radius_m - COVER_MARGIN_M
    start = next(n for n in nodes if n.kind == "start")
    est = [  # the earliest time the UAV can be at each node
        n.gamma if n.kind == "rdv" else math.dist((start.x, start.y), (n.x, n.y)) / vfast
        for n in nodes
    ]
    arcs: list[Arc] = []
    for i, a in enumerate(nodes):
        if a.kind == "start" and a.host in sim.ugv_specs:
            continue  # a UAV docked on a UGV leaves it at one of its rendezvous, by a ride
        if a.kind == "rdv" and not a.can_takeoff:
            continue
        for j, b in enumerate(nodes):
            d = math.dist((a.x, a.y), (b.x, b.y))
            if j == i or b.kind == "start" or d > reach:
                continue
            if not _flight_ok(a, b, d, est[i] + d / vfast, horizon, lt, rules.off_pad_landing):
                continue
            covers = tuple(
                s.id for s in sites if _seg_dist((s.x, s.y), (a.x, a.y), (b.x, b.y)) <= r
            )
            arcs.append(Arc(i, j, False, d, covers=covers))
    by_ugv: dict[str, list[int]] = {}
    for i, n in enumerate(nodes):
        if n.kind == "rdv" or (n.kind == "start" and n.host in sim.ugv_specs):
            by_ugv.setdefault(str(n.host), []).append(i)
    for g, idx in by_ugv.items():
        idx.sort(key=lambda k: nodes[k].gamma)
        for ii, i in enumerate(idx):
            for j in idx[ii + 1 :]:
                a, b = nodes[i], nodes[j]
                span = b.gamma - a.gamma
                if span < lt + tt or _overlaps(a.gamma, b.gamma, full.get(g, ())):
                    continue  # the windows must fit; a pad must be free the whole ride
                lim = rules.ugv_max_speed_charging_mps
                chg = _slow_time(sim, g, a.gamma + lt, b.gamma - tt, lim)
                arcs.append(Arc(i, j, True, charge_s=chg, span_s=span))
    return tuple(arcs)


# The Z3 model -----------------------------------------------------------------


class AoModel:
    """The per-UAV SMT problem; `bound` is the objective's upper bound B."""

    def __init__(self, task: AoTask) -> None:
        self.task = task
        self.s = z3.SimpleSolver()  # the SMT core: it takes initial values (warm start)
        n = len(task.nodes)
        self.bound = z3.Real("B")
        self.finish = z3.Real("F")
        self.x = [z3.Bool(f"x{k}") for k in range(len(task.arcs))]
        self.used = [z3.Bool(f"u{i}") for i in range(n)]
        self.gnd = [z3.Bool(f"g{i}") for i in range(n)]
        self.pre = [z3.Bool(f"p{i}") for i in range(n)]
        self.fa = [z3.Real(f"fa{i}") for i in range(n)]
        self.a = [z3.Real(f"a{i}") for i in range(n)]
        self.d = [z3.Real(f"d{i}") for i in range(n)]
        self.e = [z3.Real(f"e{i}") for i in range(n)]
        self.f = [z3.Real(f"f{i}") for i in range(n)]
        self.c = [z3.Real(f"c{i}") for i in range(n)]
        self.cr = [z3.Real(f"cr{i}") for i in range(n)]
        self.split = [[z3.Real(f"D{i}_{s}") for s in range(len(task.speeds))] for i in range(n)]
        sp = task.speeds
        self.length = [z3.Real(f"L{i}") for i in range(n)]
        self.leg_time = [
            z3.Sum([d / v for d, (v, _) in zip(row, sp, strict=True)]) for row in self.split
        ]
        self.leg_energy = [
            z3.Sum([d * w for d, (_, w) in zip(row, sp, strict=True)]) for row in self.split
        ]
        self.outs: list[list[int]] = [[] for _ in range(n)]
        self.ins: list[list[int]] = [[] for _ in range(n)]
        for k, arc in enumerate(task.arcs):
            self.outs[arc.i].append(k)
            self.ins[arc.j].append(k)
        self.last = [
            z3.And(self.used[i], z3.Not(z3.Or([self.x[k] for k in self.outs[i]] or [False])))
            for i in range(n)
        ]
        self._graph()
        for i in range(n):
            self._node(i)
        self._objective()
        self._guards: list[z3.BoolRef] = []

    # helpers
    def _any(self, ks: Iterable[int], ride: bool | None = None) -> z3.BoolRef:
        terms = [self.x[k] for k in ks if ride is None or self.task.arcs[k].ride == ride]
        return z3.Or(terms) if terms else z3.BoolVal(False)

    def _graph(self) -> None:
        t, s, x = self.task, self.s, self.x
        for i, node in enumerate(t.nodes):
            if node.kind == "start":
                s.add(self.used[i])
            else:
                s.add(self.used[i] == self._any(self.ins[i]))
                if len(self.ins[i]) > 1:
                    s.add(z3.AtMost(*[x[k] for k in self.ins[i]], 1))
            if len(self.outs[i]) > 1:
                s.add(z3.AtMost(*[x[k] for k in self.outs[i]], 1))
            if not node.final_ok:
                s.add(z3.Not(self.last[i]))
        for k, arc in enumerate(t.arcs):
            i, j = arc.i, arc.j
            cond = [self.used[i]]
            if arc.ride:
                # Docked from gamma_i to gamma_j: charge at most P * (sure charging time),
                # and only up to the knee (conservative, see the module docstring).
                cond += [
                    self.e[j] == self.f[i] + self.cr[i],
                    self.cr[i] >= 0,
                    self.cr[i] <= t.charge_w * arc.charge_s,
                    z3.Or(self.cr[i] == 0, self.f[i] + self.cr[i] <= t.knee_j),
                ]
            else:
                cond += [
                    self.length[i] == arc.length_m,
                    self.fa[j] == self.d[i] + self.leg_time[i],
                    self.e[j] == self.f[i] - self.leg_energy[i],
                ]
            s.add(z3.Implies(x[k], z3.And(cond)))
        for i in range(len(t.nodes)):
            s.add([v >= 0 for v in self.split[i]])
            s.add(self.length[i] == z3.Sum(self.split[i]))
        for g, cap in t.allowance:
            draws = [
                z3.If(x[k], z3.RealVal(t.charge_w * a.span_s), z3.RealVal(0))
                for k, a in enumerate(t.arcs)
                if a.ride and t.nodes[a.i].host == g
            ]
            if draws:
                s.add(z3.Sum(draws) <= cap)

    def _node(self, i: int) -> None:
        t, s, node = self.task, self.s, self.task.nodes[i]
        u, last = self.used[i], self.last[i]
        e, f, a, d, c, fa = self.e[i], self.f[i], self.a[i], self.d[i], self.c[i], self.fa[i]
        lt, le = t.landing
        tt, te = t.takeoff
        res = t.reserve_j
        s.add(z3.Implies(u, z3.And(e >= res, f >= res, c >= 0, d >= a)))
        if node.kind != "rdv":
            s.add(z3.Implies(u, a == fa))
        if node.kind == "start":
            s.add(fa == 0, e == t.energy0_j)
            self._start(i)
            return
        if node.kind == "rdv":
            self._rdv(i)
            return
        if node.kind == "site" or not node.charges:
            s.add(c == 0)
        ground_ok = node.kind == "depot" or t.off_pad
        if not ground_ok:
            s.add(z3.Not(self.gnd[i]))
        hover = f == e - t.hover_w * (d - a)
        s.add(z3.Implies(z3.And(u, z3.Not(self.gnd[i])), z3.And(hover, c == 0)))
        stay = z3.And(
            d - a >= lt + tt,
            f == e - le - te + c,
            e - le >= res,
            self._charge(i, a + lt, d - tt, e - le),
        )
        s.add(z3.Implies(z3.And(u, self.gnd[i], z3.Not(last)), stay))
        s.add(z3.Implies(last, z3.And(self.gnd[i], e - le >= res, self.finish == a + lt)))
        if node.kind == "depot":
            self._pads(i)

    def _charge(self, i: int, w0: z3.ArithRef, w1: z3.ArithRef, base: z3.ArithRef) -> z3.BoolRef:
        t, c = self.task, self.c[i]
        knee = z3.Or(c == 0, base + c <= t.knee_j)
        if t.depot_step_s is None:
            return z3.And(knee, z3.Or(c == 0, c <= t.charge_w * (w1 - w0)))
        # The paper's depot-timing constraint: a depot charge starts at m * gamma_d.
        m = z3.Int(f"m{i}")
        start = m * z3.RealVal(t.depot_step_s)
        return z3.And(
            knee, m >= 0, z3.Or(c == 0, z3.And(start >= w0, c <= t.charge_w * (w1 - start)))
        )

    def _pads(self, i: int) -> None:
        t, s, node = self.task, self.s, self.task.nodes[i]
        a, d = self.a[i], self.d[i]
        on = z3.And(self.used[i], self.gnd[i])
        lt, tt = t.landing[0], t.takeoff[0]
        for o0, o1 in node.windows:  # single-pad operations: one landing/take-off at a time
            if lt > 0:
                s.add(z3.Implies(on, z3.Or(a + lt <= o0, a >= o1)))
            if tt > 0:
                s.add(z3.Implies(z3.And(on, z3.Not(self.last[i])), z3.Or(d <= o0, d - tt >= o1)))
        for f0, f1 in node.full:
            leaves_before = z3.And(z3.Not(self.last[i]), d <= f0)
            s.add(z3.Implies(on, z3.Or(leaves_before, a >= f1) if f1 < INF else leaves_before))

    def _start(self, i: int) -> None:
        t, s = self.task, self.s
        e, f, a, d, c, last = self.e[i], self.f[i], self.a[i], self.d[i], self.c[i], self.last[i]
        tt, te = t.takeoff
        s.add(z3.Implies(last, self.finish == 0))
        if t.start_mode == "ugv":
            s.add(d == 0, f == e, c == 0)
            return
        if t.start_mode == "air":
            s.add(z3.Not(self.gnd[i]), c == 0, f == e - t.hover_w * (d - a))
            return
        s.add(self.gnd[i])
        if not t.nodes[i].charges:
            s.add(c == 0)
        s.add(
            z3.Implies(
                z3.Not(last), z3.And(d >= tt, f == e - te + c, self._charge(i, a, d - tt, e))
            )
        )

    def _rdv(self, i: int) -> None:
        t, s, node = self.task, self.s, self.task.nodes[i]
        u, last = self.used[i], self.last[i]
        e, f, fa = self.e[i], self.f[i], self.fa[i]
        lt, le = t.landing
        te = t.takeoff[1]
        gamma = node.gamma
        rin = self._any(self.ins[i], ride=True)
        fout = self._any(self.outs[i], ride=False)
        s.add(z3.Implies(u, z3.And(self.a[i] == gamma, self.d[i] == gamma, self.c[i] == 0)))
        # Flown in: wait for the UGV (hover, or landed off-pad), land on it at gamma^g_q,
        # then ride on (a take-off straight away would gain nothing) or end here.
        wait = gamma - fa
        pre = self.pre[i]
        if not t.off_pad:
            s.add(z3.Not(pre))
        if not node.can_land:
            s.add(z3.Implies(z3.And(u, z3.Not(rin)), pre))
        flown = z3.And(u, z3.Not(rin))
        s.add(z3.Implies(flown, z3.And(fa <= gamma, z3.Not(fout))))
        s.add(z3.Implies(z3.And(flown, pre), z3.And(wait >= lt, f == e - le)))
        hover_left = e - t.hover_w * wait
        s.add(
            z3.Implies(
                z3.And(flown, z3.Not(pre)), z3.And(hover_left >= t.reserve_j, f == hover_left - le)
            )
        )
        s.add(z3.Implies(last, self.finish == gamma + z3.If(pre, 0, lt)))
        # Ridden in: docked at gamma; take off (its energy) or ride further.
        ridden = z3.And(u, rin)
        s.add(z3.Implies(ridden, z3.And(fa == gamma, z3.Not(last), z3.Not(pre))))
        s.add(z3.Implies(z3.And(ridden, fout), f == e - te))
        s.add(z3.Implies(z3.And(ridden, z3.Not(fout)), f == e))

    def _objective(self) -> None:
        t, s = self.task, self.s
        s.add(self.finish <= self.bound, self.bound >= t.floor_s)
        for sid in t.required:
            s.add(self.covered(sid))
        for sid, c in t.optional:
            s.add(z3.Or(self.covered(sid), self.bound >= c))

    def covered(self, sid: str) -> z3.BoolRef:
        if sid in self.task.start_covers:
            return z3.BoolVal(True)
        return self._any(k for k, a in enumerate(self.task.arcs) if sid in a.covers)

    # using the model
    def fix_route(self, route: Sequence[tuple[int, bool]]) -> list[z3.BoolRef]:
        """The arcs of `route` (node, arrived by ride) as literals."""
        lits = []
        for (i, _), (j, ride) in itertools.pairwise(route):
            k = next(
                (
                    k
                    for k in self.outs[i]
                    if self.task.arcs[k].j == j and self.task.arcs[k].ride == ride
                ),
                None,
            )
            if k is None:
                raise PlanningError(f"incumbent arc {i}->{j} (ride={ride}) is not in the model")
            lits.append(self.x[k])
        return lits

    def check(self, bound: float | None, timeout_s: float, extra: Sequence = ()) -> str:
        """Check under assumptions (a bound, fixed arcs), so learnt lemmas carry over."""
        lits = list(extra)
        if bound is not None:
            lit = z3.Bool(f"bound<={bound!r}")
            self.s.add(z3.Implies(lit, self.bound <= bound))
            lits.append(lit)
        guards = []
        for k, c in enumerate(lits):
            if z3.is_const(c) and c.decl().kind() == z3.Z3_OP_UNINTERPRETED:
                guards.append(c)
            else:
                g = z3.Bool(f"assume{len(self._guards)}_{k}")
                self.s.add(z3.Implies(g, c))
                guards.append(g)
        self._guards.extend(guards)
        self.s.set("timeout", max(1, int(timeout_s * 1000)))
        result = self.s.check(*guards)
        if result == z3.sat:
            self._model = self.s.model()
        return str(result)

    def route(self) -> AoRoute:
        m, t = self._model, self.task

        def val(v: z3.ExprRef) -> float:
            r = m.eval(v, model_completion=True)
            return (
                float(r.as_fraction())
                if z3.is_rational_value(r)
                else float(r.as_decimal(12).rstrip("?"))
            )

        def true(b: z3.ExprRef) -> bool:
            return z3.is_true(m.eval(b, model_completion=True))

        start = next(i for i, n in enumerate(t.nodes) if n.kind == "start")
        visits, cur, ride_in = [], start, False
        for _ in range(len(t.nodes)):
            out = next((k for k in self.outs[cur] if true(self.x[k])), None)
            splits = ()
            if out is not None and not t.arcs[out].ride:
                splits = tuple(
                    (v, val(dv)) for dv, (v, _) in zip(self.split[cur], t.speeds, strict=True)
                )
            visits.append(
                Visit(
                    cur,
                    ride_in,
                    val(self.fa[cur]),
                    val(self.a[cur]),
                    val(self.d[cur]),
                    val(self.e[cur]),
                    true(self.gnd[cur]),
                    true(self.pre[cur]),
                    splits,
                )
            )
            if out is None:
                break
            cur, ride_in = t.arcs[out].j, t.arcs[out].ride
        finish = val(self.finish)
        uncovered = [c for sid, c in t.optional if not true(self.covered(sid))]
        bound = max([finish, t.floor_s, *uncovered])
        return AoRoute(t.uav, tuple(visits), finish, bound)


def build_model(task: AoTask) -> AoModel:
    return AoModel(task)


def solve_task(task: AoTask, seconds: float, tol_s: float = 1.0) -> AoRoute | None:
    """Bisection on B, then on the UAV's own finish: the best route found in time, if any."""
    deadline = time.monotonic() + seconds
    t_build = time.monotonic()
    model = AoModel(task)
    checks: list[tuple[str, float, str, float]] = [("build", 0.0, "ok", time.monotonic() - t_build)]
    best: AoRoute | None = None

    def run(phase: str, target: float, timeout_s: float, extra: Sequence = ()) -> str:
        t0 = time.monotonic()
        res = model.check(target if phase != "finish" else None, timeout_s, extra)
        checks.append((phase, round(target, 3), res, round(time.monotonic() - t0, 3)))
        return res

    if task.route is not None:
        # The incumbent's order is a feasible point (Theorem 3): start the descent there.
        try:
            fixed = model.fix_route(task.route)
        except PlanningError:
            fixed = []
        if fixed and run("incumbent", task.ceiling_s, _check_s(deadline, True), fixed) == "sat":
            best = model.route()

    # Phase 1: the team bound B. Descend from the incumbent's objective in steps that
    # grow while Z3 answers sat and halve when it does not (unsat raises the floor).
    # Each target is tried as a large-neighbourhood search: the best route's first p
    # arcs fixed (longest prefix first), Z3 re-plans the rest; p = 0 is the full problem.
    lo, hi = task.floor_s, task.ceiling_s if best is None else best.bound_s
    step = max(tol_s, 0.1 * (hi - lo))
    while hi - lo > tol_s and time.monotonic() < deadline - 0.05:
        target = hi if best is None else max(lo + 0.5 * tol_s, hi - step)
        res = _try_target(model, best, target, deadline, run)
        if res == "sat":
            best = model.route()
            hi = min(hi, best.bound_s)
            step *= 2.0
            continue
        if best is None:
            return None  # not even the incumbent's objective in time: nothing to offer
        if res == "unsat":
            lo = target
        step = min(0.5 * step, 0.5 * (hi - lo))
        if step < 0.5 * tol_s:
            break
    if best is None:
        return None
    # Phase 2: the UAV's own finish, under the bound found (finishing earlier frees pads).
    lo_f, hi_f = 0.0, best.finish_s
    step = max(5 * tol_s, 0.1 * hi_f)
    cap = best.bound_s
    while hi_f - lo_f > 5 * tol_s and time.monotonic() < deadline - 0.05:
        target = max(lo_f, hi_f - step)
        extra = [model.bound <= cap, model.finish <= target]
        res = run("finish", target, _check_s(deadline, False), extra)
        if res == "sat":
            best, hi_f = model.route(), min(hi_f, model.route().finish_s)
            step *= 2.0
        else:
            if res == "unsat":
                lo_f = target
            step *= 0.5
            if step < 5 * tol_s:
                break
    return replace(best, checks=tuple(checks))


def _try_target(model: AoModel, best: AoRoute | None, target: float, deadline: float, run) -> str:
    """Moves for one target bound, cheapest first; "sat" leaves the model for `route()`."""
    route = [] if best is None else [(v.node, v.ride_in) for v in best.visits]
    for cand in _insertions(model, route, target)[:4]:
        left = deadline - time.monotonic()
        if left <= 0.05:
            return "unknown"
        if run("insert", target, min(left, 2.0), model.fix_route(cand)) == "sat":
            return "sat"
    n = len(route)
    prefixes = sorted({p for p in (n - 2, (2 * n) // 3, n // 3) if p > 0}, reverse=True)
    for p in [*prefixes, 0]:
        left = deadline - time.monotonic()
        if left <= 0.05:
            return "unknown"
        timeout = left / 3.0 if p == 0 else min(left, 1.0 + 0.2 * (len(route) - p))
        res = run("bound", target, timeout, model.fix_route(route[: p + 1]) if p else [])
        if res == "sat" or (res == "unsat" and p == 0):
            return res
    return "unknown"


def _insertions(model: AoModel, route: list[tuple[int, bool]], target: float):
    """Routes that add the sites a bound of `target` requires, each at its cheapest place.

    With an extra charging stop (an unused charging depot copy) before the first one as a
    second variant. Z3 then only has to time them (fixed arcs), which it does in ~1 s.
    """
    t = model.task
    if not route:
        return []
    used = {n for n, _ in route}
    arcs = {(a.i, a.j): a for a in t.arcs if not a.ride}
    have = set(t.start_covers)
    for (i, _), (j, ride) in itertools.pairwise(route):
        if not ride and (i, j) in arcs:
            have |= set(arcs[i, j].covers)
    missing = [sid for sid, c in t.optional if c > target and sid not in have]
    out = list(route)
    for sid in missing:
        if sid in have:
            continue
        options = []
        for node in range(len(t.nodes)):
            if node in used:
                continue
            for k in range(len(out) - 1):
                (i, _), (j, ride) = out[k], out[k + 1]
                a1, a2 = arcs.get((i, node)), arcs.get((node, j))
                if ride or a1 is None or a2 is None or sid not in a1.covers + a2.covers:
                    continue
                if t.nodes[i].kind == "rdv" and not out[k][1]:
                    continue  # flown onto a UGV: it rides on before it flies again
                extra = a1.length_m + a2.length_m - (arcs[i, j].length_m if (i, j) in arcs else 0)
                options.append((extra, k, node))
        if not options:
            return []
        _, k, node = min(options)
        out.insert(k + 1, (node, False))
        used.add(node)
        have |= set(arcs[out[k][0], node].covers) | set(arcs[node, out[k + 2][0]].covers)
    if out == route:
        return []
    cands = [out]
    first = next((k for k, (n, _) in enumerate(out) if n not in {m for m, _ in route}), None)
    depots = [i for i, n in enumerate(t.nodes) if n.kind == "depot" and n.charges and i not in used]
    if first is not None and depots:
        best_extra = None
        for k in range(first):
            (i, _), (j, ride) = out[k], out[k + 1]
            if ride or (t.nodes[i].kind == "rdv" and not out[k][1]):
                continue
            for dep in depots:
                a1, a2 = arcs.get((i, dep)), arcs.get((dep, j))
                if a1 and a2:
                    extra = a1.length_m + a2.length_m
                    if best_extra is None or extra < best_extra[0]:
                        best_extra = (extra, k, dep)
        if best_extra is not None:
            _, k, dep = best_extra
            cands.append([*out[: k + 1], (dep, False), *out[k + 1 :]])
    return cands


def _check_s(deadline: float, first: bool) -> float:
    """The first check may use everything left; later ones a third, so that several run."""
    left = deadline - time.monotonic()
    return left if first else max(min(left, 2.0), left / 3.0)


def _solve_entry(task: AoTask, seconds: float) -> AoRoute | None:
    return solve_task(task, seconds)


# Building the plan --------------------------------------------------------------


def _put(out: list[Breakpoint], bp: Breakpoint) -> None:
    """Append on the millisecond grid of the plan file; a later breakpoint at the same
    millisecond replaces the earlier one (it describes the segment that follows)."""
    bp = replace(bp, t=round(bp.t, 3))
    if out and bp.t <= out[-1].t:
        out[-1] = replace(bp, t=out[-1].t)
    else:
        out.append(bp)


def route_breakpoints(task: AoTask, route: AoRoute) -> list[Breakpoint]:
    """The UAV's timeline up to its final rest (the `end` is added by the caller)."""
    out: list[Breakpoint] = []
    visits = route.visits
    for k, v in enumerate(visits):
        node = task.nodes[v.node]
        final = k == len(visits) - 1
        xy = (node.x, node.y)
        e = v.energy_j
        if node.kind == "rdv":
            if not v.ride_in:
                if v.arrive_s < node.gamma - 1e-6:
                    mode: Mode = "landed" if v.prelanded else "hover"
                    _put(out, Breakpoint(v.arrive_s, *xy, mode, energy_j=e))
                _put(out, Breakpoint(node.gamma, *xy, "dock", host=node.host))
            elif not final and visits[k + 1].ride_in is False:
                _put(out, Breakpoint(node.gamma, *xy, "move"))
        elif node.kind == "start" and task.start_mode == "ugv":
            _put(out, Breakpoint(0.0, *xy, "dock", host=node.host, energy_j=e))
        elif v.leave_s > v.stay_s + 1e-6 or final or k == 0:
            if v.ground and node.kind in ("depot", "start") and node.host is not None:
                _put(out, Breakpoint(v.stay_s, *xy, "dock", host=node.host, energy_j=e))
            elif v.ground:
                _put(out, Breakpoint(v.stay_s, *xy, "landed", energy_j=e))
            else:
                _put(out, Breakpoint(v.stay_s, *xy, "hover", energy_j=e))
        if final or not v.splits:
            continue
        nxt = task.nodes[visits[k + 1].node]
        total = sum(m for _, m in v.splits)
        t, done = v.leave_s, 0.0
        for speed, metres in v.splits:
            if metres <= 1e-6:
                continue
            s = done / total
            p = (node.x + s * (nxt.x - node.x), node.y + s * (nxt.y - node.y))
            _put(out, Breakpoint(t, *p, "move"))
            t += metres / speed
            done += metres
    return out


def _ends(
    timeline: Sequence[Breakpoint], t_end: float, xy: XY, host: str | None, vtype: str = "uav"
) -> tuple[Breakpoint, ...]:
    kept = [bp for bp in timeline if round(bp.t, 3) < t_end]
    if kept and kept[-1].mode == "end":
        # The vehicle had ended earlier: it rests there until the new mission end.
        last = kept[-1]
        rest = "wait" if vtype == "ugv" else ("dock" if last.host else "landed")
        kept[-1] = replace(last, mode=rest)  # type: ignore[arg-type]
    return (*kept, Breakpoint(t_end, xy[0], xy[1], "end", host=host))


def assemble(
    problem: PlanningProblem,
    incumbent: Plan,
    sim: Simulation,
    tasks: dict[str, AoTask],
    routes: dict[str, AoRoute],
) -> Plan | None:
    """The incumbent with these UAVs' routes; every timeline ends at the new mission end."""
    rules, world = problem.rules, problem.world
    ugvs = {g.id for g in problem.ugvs}
    r = world.visit_radius_m
    uav_tl: dict[str, list[Breakpoint]] = {}
    finish: dict[str, float] = {}
    for u in problem.uavs:
        if u.id in routes:
            uav_tl[u.id] = route_breakpoints(tasks[u.id], routes[u.id])
            finish[u.id] = routes[u.id].finish_s
        else:
            uav_tl[u.id] = list(incumbent.vehicle(u.id).timeline)
            finish[u.id] = finish_time(incumbent.vehicle(u.id), rules.landing_time_s)
    covered: set[str] = set()
    for u, tl in uav_tl.items():
        if u in routes:
            tl = [*tl, replace(tl[-1], t=tl[-1].t + 1.0, mode="end")]
        vp = VehiclePlan(u, "uav", 0.0, tuple(tl))
        covered |= set(_visits(segments_of(vp), tl[-1], ugvs, problem.sites, r))
    t_end = max([1e-3, *finish.values()])
    ugv_seen = {
        g: _visits(sim.segments(g), incumbent.vehicle(g).timeline[-1], ugvs, problem.sites, r)
        for g in ugvs
    }
    for s in problem.sites:
        if s.id not in covered:
            first = min((ugv_seen[g][s.id] for g in ugvs if s.id in ugv_seen[g]), default=INF)
            t_end = max(t_end, first)
    if t_end == INF:
        return None  # a site nobody would visit (the model's coverage is only a model)
    t_end = math.ceil(t_end * 1000.0 - 1e-6) / 1000.0
    if not t_end < incumbent.mission_time_s - 1e-3:
        return None
    vehicles = []
    for vp in incumbent.vehicles:
        if vp.type == "ugv":
            tl = _ends(vp.timeline, t_end, sim.position_at(vp.id, t_end), None, "ugv")
        elif vp.id in routes:
            last = uav_tl[vp.id][-1]
            host = last.host
            xy = sim.position_at(host, t_end) if host in ugvs else (last.x, last.y)
            tl = _ends(uav_tl[vp.id], t_end, xy, host)
        else:
            host = sim.host_at(vp.id, t_end)
            tl = _ends(vp.timeline, t_end, sim.position_at(vp.id, t_end), host)
        vehicles.append(replace(vp, timeline=tl))
    draft = replace(
        incumbent,
        vehicles=tuple(vehicles),
        mission_time_s=t_end,
        coverage_time_s=None,
        solvers=(),
        compute_total_s=0.0,
    )
    new_sim = simulate(draft, problem.fleet, world)
    return replace(draft, coverage_time_s=new_sim.coverage_time_s)


# The solver -------------------------------------------------------------------


@dataclass
class AoSolver:
    """Agent-level optimisation of an incumbent plan, one Z3 problem per UAV, in parallel."""

    name: str = "ao"
    workers: int | None = None
    align_depot_charging: bool = True
    reserve_s: float = 1.5  # kept back from the budget to build and verify candidates
    min_round_s: float = 2.0  # a round builds the models (~2 s on arl-corridor) and solves

    def solve(
        self, problem: PlanningProblem, budget: Budget, incumbent: Plan | None = None
    ) -> SolverResult:
        if incumbent is None:
            raise AoNeedsIncumbent("AO needs an incumbent")
        best, report = incumbent, verified(incumbent, problem)
        info: dict[str, object] = {"rounds": 0, "objective_in_s": incumbent.mission_time_s}
        history: list[dict[str, object]] = []
        rejected: list[str] = []
        rounds = 0
        while budget.remaining() > self.reserve_s + self.min_round_s:
            sim = simulate(best, problem.fleet, problem.world)
            tasks = {
                t.uav: t
                for t in ao_tasks(problem, best, align_depot_charging=self.align_depot_charging)
            }
            routes = self._run(list(tasks.values()), budget.remaining() - self.reserve_s)
            history.append(
                {
                    u: {"finish_s": r.finish_s, "bound_s": r.bound_s, "checks": r.checks}
                    for u, r in routes.items()
                }
            )
            found = self._best_candidate(problem, best, sim, tasks, routes, rejected)
            rounds += 1
            if found is None:
                break
            best, report = found
        info.update(rounds=rounds, routes=history, rejected=rejected)
        info["objective_out_s"] = best.mission_time_s
        return SolverResult(best, report, info)

    def _run(
        self, tasks: list[AoTask], seconds: float, workers: int | None = None
    ) -> dict[str, AoRoute]:
        t0 = time.monotonic()
        if seconds <= 0.2 or not tasks:
            return {}
        if workers is None:
            workers = self.workers if self.workers is not None else min(len(tasks), _cpus())
        out: dict[str, AoRoute] = {}
        if workers <= 1 or len(tasks) == 1:
            deadline = time.monotonic() + seconds
            for t in tasks:
                left = (deadline - time.monotonic()) / max(1, len(tasks) - len(out))
                r = solve_task(t, left)
                if r is not None:
                    out[t.uav] = r
            return out
        try:
            return self._pool(tasks, seconds, workers)
        except (cf.process.BrokenProcessPool, OSError, RuntimeError):
            # No worker processes here (a daemon, a restricted sandbox): solve in turn.
            return self._run(tasks, seconds - (time.monotonic() - t0), workers=1)

    def _pool(self, tasks: list[AoTask], seconds: float, workers: int) -> dict[str, AoRoute]:
        # Workers get plain data and build their own Z3 model. "fork" starts them without
        # re-importing the caller's main module; nothing of the parent's Z3 state is used.
        methods = multiprocessing.get_all_start_methods()
        ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
        out: dict[str, AoRoute] = {}
        with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            rounds = math.ceil(len(tasks) / workers)
            per = max(0.2, seconds / rounds - 0.3)
            futures = {pool.submit(_solve_entry, t, per): t.uav for t in tasks}
            for fut in cf.as_completed(futures, timeout=seconds + 30.0):
                r = fut.result()
                if r is not None:
                    out[futures[fut]] = r
        return out

    def _best_candidate(self, problem, inc, sim, tasks, routes, rejected: list[str]):
        """The best verified plan among all improved UAVs together and each alone."""
        subsets = [dict(routes)] if len(routes) > 1 else []
        subsets += [{u: r} for u, r in routes.items()]
        plans = []
        for sub in subsets:
            plan = assemble(problem, inc, sim, tasks, sub)
            if plan is not None:
                plans.append(plan)
        failures = []
        for plan in sorted(plans, key=lambda p: p.mission_time_s):
            try:
                return plan, verified(plan, problem)
            except VerificationFailed as exc:
                failures.append(str(exc))
        rejected.extend(failures)
        return None


def _cpus() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1)
