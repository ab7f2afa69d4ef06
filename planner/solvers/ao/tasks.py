"""AO's problems read from the incumbent: per UAV, the nodes and arcs of `AoTask`.

The visit set N^v (required and optional sites), the depots N^d, the UGV
rendezvous N^g at the UGV's breakpoint times, and the incumbent UAV's own
stops, so that its order is a feasible point (Theorem 3); see `planner.solvers.ao`.

Where UGVs cannot carry UAVs (`rules.ugv_carries_uavs: false`), a ride arc joins two
rendezvous of a UGV only if the UGV stands still between them, a route ends on a UGV only
where it stands still to its end, and a flight may join two rendezvous of one UGV that
drives in between (take off before it drives on, land on it where it parks next).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Sequence

from planner.continuous.implementation import Simulation, simulate
from planner.continuous.segments import Segment, first_within, segments_of
from planner.model.geometry import segment_distance
from planner.model.plan import Breakpoint, Plan, TaskSitePoint, VehiclePlan
from planner.model.problem import PlanningProblem
from planner.solvers.ao.data import (
    COVER_MARGIN_M,
    ENERGY_MARGIN_J,
    INF,
    PARKED_M,
    SPEED_MARGIN_MPS,
    XY,
    AoTask,
    Arc,
    Node,
)
from vehicle_models.power import UavPowerCurve
from vehicle_models.specs import UavSpec

__all__ = ["ao_tasks", "finish_time", "first_visits"]

_EPS = 1e-6

_Intervals = tuple[tuple[float, float], ...]


# Reading the incumbent --------------------------------------------------------


def finish_time(vp: VehiclePlan, landing_s: float) -> float:
    """When a UAV is in its final rest: after its last airborne segment and a landing."""
    tl = vp.timeline
    for i in range(len(tl) - 2, -1, -1):
        if tl[i].mode in ("move", "hover"):
            nxt = tl[i + 1]
            return nxt.t if nxt.mode == "end" else min(tl[-1].t, nxt.t + landing_s)
    return 0.0


def first_visits(
    segs: Iterable[Segment],
    end: Breakpoint,
    ugvs: set[str],
    sites: Sequence[TaskSitePoint],
    r: float,
) -> dict[str, float]:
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


def _occupancy(sim: Simulation, others: Sequence[str], host: str, pads: int | None) -> _Intervals:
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


def _parked(sim: Simulation, ugv: str, t0: float, t1: float) -> bool:
    """Whether UGV `ugv` may hold a docked UAV over (t0, t1): it carries UAVs (the rules),
    or it stands still then (t1 = inf: to its end)."""
    if sim.rules.ugv_carries_uavs:
        return True
    return sim.distance_between(ugv, t0, min(t1, sim.end_time(ugv))) <= PARKED_M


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
        self.full: dict[str, _Intervals] = {
            d.id: _occupancy(sim, self.others, d.id, d.uav_pads) for d in problem.world.depots
        }
        for g in problem.ugvs:
            pads = g.spec.pads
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
        final_ok = not _overlaps(t, INF, self.full[ugv]) and _parked(sim, ugv, t, INF)
        idx = self.add(Node("rdv", x, y, ugv, t, True, final_ok, can_land, can_take))
        self._rdv[key] = idx
        return idx

    def start(self) -> tuple[int, str]:
        st = self.p.start.vehicle(self.uav)
        kind = self.sim.host_kind(st.host)
        if kind == "ugv" and st.host is not None:
            final_ok = _parked(self.sim, st.host, 0.0, INF)
            idx = self.add(Node("start", st.x, st.y, st.host, 0.0, True, final_ok))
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
    sim = simulate(incumbent, problem.model)
    return [_task(problem, incumbent, sim, u.id, align_depot_charging) for u in problem.uavs]


def _task(problem: PlanningProblem, inc: Plan, sim: Simulation, uav: str, align: bool) -> AoTask:
    """UAV uav's problem: the sites it must or may cover, its nodes and arcs, its energies."""
    rules, world = problem.rules, problem.world
    agent = problem.uav(uav)
    spec = agent.spec
    r = world.visit_radius_m
    sites = problem.sites
    required, optional, floor, finishes = _sites_left(problem, inc, sim, uav)
    book = _Book(problem, sim, uav)
    start, start_mode = book.start()
    route = book.incumbent_route(inc.vehicle(uav), start)
    wanted = {sid for sid in required} | {sid for sid, _ in optional}
    _add_nodes(book, problem, inc, wanted)
    speed_table = _speed_table(problem, inc, uav)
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


def _sites_left(
    problem: PlanningProblem, inc: Plan, sim: Simulation, uav: str
) -> tuple[list[str], list[tuple[str, float]], float, dict[str, float]]:
    """The sites no other UAV covers: required (no UGV does either) and optional (a UGV
    does, at the time given, after the floor: the other UAVs' latest finish); the floor;
    every UAV's finish time."""
    rules, world = problem.rules, problem.world
    ugvs = {g.id for g in problem.ugvs}
    r = world.visit_radius_m
    sites = problem.sites
    seen = {
        v.id: first_visits(sim.segments(v.id), v.timeline[-1], ugvs, sites, r) for v in inc.vehicles
    }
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
    return required, optional, floor, finishes


def _add_nodes(book: _Book, problem: PlanningProblem, inc: Plan, wanted: set[str]) -> None:
    """The depots (charging ones twice), the UGVs' rendezvous at the incumbent's breakpoints,
    and a waypoint on every wanted site no site or depot node already covers."""
    world = problem.world
    ugvs = {g.id for g in problem.ugvs}
    r = world.visit_radius_m
    for d in world.depots:
        for _ in range(2 if d.charges_uavs else 1):
            book.depot(d.id)
    for g in ugvs:
        for bp in inc.vehicle(g).timeline:
            if 0.0 < bp.t < inc.mission_time_s - _EPS:
                book.rdv(g, bp.t)
    nodes_xy = [(n.x, n.y) for n in book.nodes if n.kind in ("site", "depot")]
    for s in problem.sites:
        if s.id in wanted and all(math.dist(p, (s.x, s.y)) > r - COVER_MARGIN_M for p in nodes_xy):
            book.waypoint((s.x, s.y))


def _speed_table(problem: PlanningProblem, inc: Plan, uav: str) -> tuple[tuple[float, float], ...]:
    """(speed, energy per metre) of the speeds the UAV's flights may use, slowest first."""
    rules = problem.rules
    spec = problem.uav(uav).spec
    vcap = spec.max_speed_mps - SPEED_MARGIN_MPS
    speeds = {vcap}
    free_ground = rules.off_pad_landing and not any(
        (rules.landing_time_s, rules.landing_energy_j, rules.takeoff_time_s, rules.takeoff_energy_j)
    )
    if not free_ground:
        # Waiting in the air costs Pe_a(0); a slower leg can be cheaper than dash-and-hover.
        speeds.add(min(vcap, _min_power_speed(spec.power, vcap)))
        for seg in segments_of(inc.vehicle(uav)):
            if seg.mode == "move" and seg.speed > 0.5:
                speeds.add(min(vcap, math.ceil(seg.speed * 100.0) / 100.0))
    return tuple((v, spec.power.power_w(v) / v) for v in sorted(speeds))


def _min_power_speed(power: UavPowerCurve, vcap: float) -> float:
    grid = [vcap * k / 200.0 for k in range(1, 201)]
    return min(grid, key=power.power_w)


def _allowances(
    problem: PlanningProblem, sim: Simulation, inc: Plan, uav: str, charge_w: float
) -> tuple[tuple[str, float], ...]:
    """UGV energy: each UAV may draw at most its share of what the UGV's drive leaves over.

    The UGV's energy without any charging only falls, so the UGV never drops below its
    reserve if the UAVs' total charge is at most E0 - drive - reserve (divided by the
    charging efficiency). Draws are bounded by charge power times docked span.
    """
    out: list[tuple[str, float]] = []
    eff = problem.rules.ugv_charge_efficiency
    for g in problem.ugvs:
        spec = g.spec
        drive = sum(spec.power.power_w(s.speed) * s.duration for s in sim.segments(g.id))
        head = (problem.start.vehicle(g.id).energy_j - drive - g.reserve_j) / eff
        spans: dict[str, float] = {}
        for u in problem.uavs:
            segs = sim.segments(u.id)
            spans[u.id] = sum(s.duration for s in segs if s.mode == "dock" and s.host == g.id)
        others = sum(charge_w * v for k, v in spans.items() if k != uav)
        out.append((g.id, max(charge_w * spans[uav], head - others)))
    return tuple(out)


def _flight_ok(
    a: Node,
    b: Node,
    d: float,
    arrive: float,
    horizon: float,
    lt: float,
    off_pad: bool,
    can_ride: bool = True,
) -> bool:
    """Prune flights that cannot be in a route, or that a ride or a stay does better.

    `can_ride`: whether a ride could join a and b, were they rendezvous of one UGV.
    """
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
    same_host = a.host == b.host and can_ride
    return not (a.kind == "rdv" and (same_host or b.gamma < a.gamma + d / 1e9 + lt))


def _arcs(
    problem: PlanningProblem,
    sim: Simulation,
    nodes: tuple[Node, ...],
    speeds: tuple[tuple[float, float], ...],
    sites: Sequence[TaskSitePoint],
    horizon: float,
    spec: UavSpec,
    full: dict[str, _Intervals],
) -> tuple[Arc, ...]:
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
            one_ugv = a.kind == b.kind == "rdv" and a.host == b.host and a.host is not None
            rides = not one_ugv or _parked(sim, str(a.host), a.gamma, b.gamma)
            if not _flight_ok(
                a, b, d, est[i] + d / vfast, horizon, lt, rules.off_pad_landing, rides
            ):
                continue
            covers = tuple(
                s.id for s in sites if segment_distance((s.x, s.y), (a.x, a.y), (b.x, b.y)) <= r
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
                if not _parked(sim, g, a.gamma, b.gamma):
                    continue  # a UGV that cannot carry UAVs stands still under a docked one
                lim = rules.ugv_max_speed_charging_mps
                chg = _slow_time(sim, g, a.gamma + lt, b.gamma - tt, lim)
                arcs.append(Arc(i, j, True, charge_s=chg, span_s=span))
    return tuple(arcs)
