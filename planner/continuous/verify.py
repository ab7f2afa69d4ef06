"""The continuous-model verifier: is a plan file feasible, and what does it cost?

The paper's Theorem 1 says a plan found in a sampled system is feasible in
the continuous one; this module checks that claim on the file itself. It
re-simulates the plan with nothing but the power curves
(`planner.continuous.implementation`) and checks every rule of plan-format.md plus the
fleet's ground rules. It collects every violation and never raises on a
semantically bad plan (a malformed file is `PlanFormatError`, raised by
`planner.model.plan` while parsing).

Given the state the plan starts from (`start`, a planning problem's), it also
checks what the file alone cannot say: a plan file's first segment in the air
reads as a UAV already flying at t = 0, so a UAV standing on the ground in
`start` must first stand its take-off window (ground rules), or it would take
off for free.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from enum import Enum

from shapely.geometry import LineString, Point
from shapely.geometry.base import BaseGeometry

from planner.continuous.implementation import Simulation, simulate
from planner.continuous.segments import AIRBORNE_MODES, Segment
from planner.model.plan import Plan
from planner.model.problem import PlanningModel
from planner.model.transition import SystemState
from planner.model.world import World

__all__ = ["VerificationReport", "Violation", "ViolationKind", "verify"]

SPEED_TOL_M = 0.01  # a move may overshoot max speed by 1 cm over the segment
STATIONARY_TOL_M = 1.0
# A UGV holding its place under a docked UAV moves a few metres (ArduRover's NAV_LOITER_UNLIM
# settles onto its point and keeps within LOIT_RADIUS, 2 m): the UAV is still on its pad,
# well inside the dock radius. Driving on is more than this.
RIDE_TOL_M = 10.0
TIME_TOL_S = 0.5
BELIEF_REL, BELIEF_ABS_J = 0.01, 1.0  # plan-format: beliefs may exceed by 1 % (+1 J)
_QUAD_SEGS = 16


class ViolationKind(Enum):
    ENERGY = "energy"
    CAPACITY = "capacity"
    SPEED = "speed"
    STATIONARY = "stationary"
    OFF_ROAD = "off_road"
    OUT_OF_MAP = "out_of_map"
    DOCK_POSITION = "dock_position"
    UNKNOWN_HOST = "unknown_host"
    PAD_CAPACITY = "pad_capacity"
    LANDING = "landing"
    SITE_MISSED = "site_missed"
    END_STATE = "end_state"
    TIMES = "times"
    BELIEF = "belief"
    VEHICLES = "vehicles"
    RIDE = "ride"


@dataclass(frozen=True, slots=True)
class Violation:
    kind: ViolationKind
    vehicle: str | None
    t: float | None
    message: str

    def __str__(self) -> str:
        who = self.vehicle or "-"
        when = "" if self.t is None else f" t={self.t:.1f}s"
        return f"{self.kind.name} {who}{when}: {self.message}"


@dataclass(frozen=True)
class VerificationReport:
    ok: bool
    violations: tuple[Violation, ...]
    min_energy_j: dict[str, float]
    mission_time_s: float
    coverage_time_s: float | None
    visit_times: dict[str, float] = field(default_factory=dict)

    def kinds(self) -> set[ViolationKind]:
        return {v.kind for v in self.violations}

    def summary(self) -> str:
        cov = "-" if self.coverage_time_s is None else f"{self.coverage_time_s:.1f} s"
        head = f"mission {self.mission_time_s:.1f} s, coverage {cov}"
        if self.ok:
            return f"feasible: {head}"
        counts = Counter(v.kind.name for v in self.violations)
        listed = ", ".join(f"{k} x{n}" for k, n in sorted(counts.items()))
        return f"infeasible ({len(self.violations)} violations: {listed}): {head}"


@dataclass(frozen=True)
class _Context:
    plan: Plan
    model: PlanningModel
    world: World
    sim: Simulation
    road: BaseGeometry  # the road network buffered by its tolerance


Check = Callable[[_Context], Iterator[Violation]]


def verify(
    plan: Plan, model: PlanningModel, start: SystemState | None = None
) -> VerificationReport:
    """Re-simulate `plan` and check every rule of the continuous model (and of `start`)."""
    sim = simulate(plan, model)
    ctx = _Context(plan, model, model.world, sim, _road_region(model.world))
    violations = tuple(v for check in _CHECKS for v in check(ctx))
    if start is not None:
        violations += tuple(_check_start(ctx, start))
    return VerificationReport(
        ok=not violations,
        violations=violations,
        min_energy_j=sim.min_energy_j,
        mission_time_s=sim.mission_time_s,
        coverage_time_s=sim.coverage_time_s,
        visit_times=dict(sim.visit_times),
    )


def _road_region(world: World) -> BaseGeometry:
    # The buffer's arcs are chords of the true circle; widening by 1/cos(pi / (4 q))
    # makes the polygon contain the exact tolerance region (plan-format rule 2).
    tol = world.road_tolerance_m / math.cos(math.pi / (4 * _QUAD_SEGS)) + 1e-6
    return world.roads.geometry.buffer(tol, quad_segs=_QUAD_SEGS)


# Vehicles and batteries ------------------------------------------------------


def _check_vehicles(ctx: _Context) -> Iterator[Violation]:
    fleet = {a.id: a for a in ctx.model.agents}
    for vp in ctx.plan.vehicles:
        agent = fleet.get(vp.id)
        if agent is None:
            yield Violation(ViolationKind.VEHICLES, vp.id, None, "not in the fleet")
        elif agent.type != vp.type:
            msg = f"is a {agent.type} in the fleet, a {vp.type} in the plan"
            yield Violation(ViolationKind.VEHICLES, vp.id, None, msg)
    planned = {vp.id for vp in ctx.plan.vehicles}
    for vid in fleet:
        if vid not in planned:
            msg = "fleet vehicle missing from the plan"
            yield Violation(ViolationKind.VEHICLES, vid, None, msg)


def _capacity(ctx: _Context, vid: str) -> float:
    specs = ctx.sim.uav_specs | ctx.sim.ugv_specs
    return specs[vid].capacity_j


def _check_capacity(ctx: _Context) -> Iterator[Violation]:
    for vid in ctx.sim.vehicles:
        e0, cap = ctx.plan.vehicle(vid).initial_energy_j, _capacity(ctx, vid)
        if not 0.0 <= e0 <= cap + BELIEF_ABS_J:
            msg = f"initial energy {e0:.0f} J outside [0, {cap:.0f}] J"
            yield Violation(ViolationKind.CAPACITY, vid, 0.0, msg)


def _check_energy(ctx: _Context) -> Iterator[Violation]:
    """Plan-format rule 1: energy never below the reserve, at any time."""
    for vid in ctx.sim.vehicles:
        reserve = ctx.model.agent(vid).reserve_j
        low = ctx.sim.min_energy_j[vid]
        if low < reserve - 1e-6:
            t = _first_below(ctx.sim, vid, reserve)
            msg = f"energy falls to {low:.0f} J, below the reserve {reserve:.0f} J"
            yield Violation(ViolationKind.ENERGY, vid, t, msg)


def _first_below(sim: Simulation, vid: str, level: float) -> float:
    """When the energy first drops below `level`: inside an interval, or at a lump cost."""
    below = level - 1e-6
    for k, t in enumerate(sim.events):
        left, right = sim.energy_limits(vid, t)
        if left < below:
            return t if k == 0 else _bisect(sim, vid, level, sim.events[k - 1], t)
        if right < below:
            return t
    return sim.events[-1]


def _bisect(sim: Simulation, vid: str, level: float, lo: float, hi: float) -> float:
    """The crossing inside one interval: energy is monotone there."""
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if sim.energy_at(vid, mid) < level - 1e-6:
            hi = mid
        else:
            lo = mid
    return hi


def _check_beliefs(ctx: _Context) -> Iterator[Violation]:
    """Plan-format: a belief `energy_j` may not exceed the re-simulated energy by > 1 % (+1 J)."""
    for vid in ctx.sim.vehicles:
        for i, bp in enumerate(ctx.plan.vehicle(vid).timeline):
            if bp.energy_j is None:
                continue
            actual = max(ctx.sim.energy_limits(vid, bp.t))  # either side of a lump cost
            if bp.energy_j > actual + BELIEF_REL * abs(actual) + BELIEF_ABS_J:
                msg = f"breakpoint {i} believes {bp.energy_j:.0f} J, simulated {actual:.0f} J"
                yield Violation(ViolationKind.BELIEF, vid, bp.t, msg)


# Motion ----------------------------------------------------------------------


def _all_segments(ctx: _Context) -> Iterator[Segment]:
    for vid in ctx.sim.vehicles:
        yield from ctx.sim.segments(vid)


def _max_speed(ctx: _Context, vid: str) -> float:
    specs = ctx.sim.uav_specs | ctx.sim.ugv_specs
    return specs[vid].max_speed_mps


def _check_speed(ctx: _Context) -> Iterator[Violation]:
    for s in _all_segments(ctx):
        vmax = _max_speed(ctx, s.vehicle)
        if s.mode == "move" and s.distance > vmax * s.duration + SPEED_TOL_M:
            msg = f"segment {s.index} at {s.speed:.2f} m/s, max {vmax:.2f} m/s"
            yield Violation(ViolationKind.SPEED, s.vehicle, s.t0, msg)


def _must_stand_still(ctx: _Context, s: Segment) -> bool:
    if s.mode in ("hover", "landed", "wait"):
        return True
    return s.mode == "dock" and ctx.sim.host_kind(s.host) != "ugv"


def _check_stationary(ctx: _Context) -> Iterator[Violation]:
    for s in _all_segments(ctx):
        if _must_stand_still(ctx, s) and s.distance > STATIONARY_TOL_M:
            msg = f"{s.mode} segment {s.index} moves {s.distance:.1f} m"
            yield Violation(ViolationKind.STATIONARY, s.vehicle, s.t0, msg)


def _check_off_road(ctx: _Context) -> Iterator[Violation]:
    """Plan-format rule 2: every point of a UGV segment stays within the road tolerance."""
    for vid in ctx.sim.ugv_specs:
        for s in ctx.sim.segments(vid):
            geom = Point(s.p0) if s.distance == 0.0 else LineString([s.p0, s.p1])
            if not geom.difference(ctx.road).is_empty:
                far = max(ctx.world.roads.distance_to_road(*p) for p in (s.p0, s.p1))
                msg = f"segment {s.index} leaves the road (endpoint up to {far:.1f} m off)"
                yield Violation(ViolationKind.OFF_ROAD, vid, s.t0, msg)


def _check_map(ctx: _Context) -> Iterator[Violation]:
    """Every vehicle moves in G; the map is a box, so checking breakpoints suffices."""
    x0, y0, x1, y1 = ctx.world.bounds
    for vid in ctx.sim.vehicles:
        for i, bp in enumerate(ctx.plan.vehicle(vid).timeline):
            if not (x0 <= bp.x <= x1 and y0 <= bp.y <= y1):
                msg = f"breakpoint {i} at ({bp.x:.0f}, {bp.y:.0f}) is off the map"
                yield Violation(ViolationKind.OUT_OF_MAP, vid, bp.t, msg)


# Docking ---------------------------------------------------------------------


def _docks(ctx: _Context) -> Iterator[Segment]:
    for vid in ctx.sim.uav_specs:
        yield from (s for s in ctx.sim.segments(vid) if s.mode == "dock")


def _check_hosts(ctx: _Context) -> Iterator[Violation]:
    for s in _docks(ctx):
        kind = ctx.sim.host_kind(s.host)
        if kind == "unknown":
            msg = f"segment {s.index} docks on {s.host!r}, neither a UGV nor a depot"
            yield Violation(ViolationKind.UNKNOWN_HOST, s.vehicle, s.t0, msg)


def _check_dock_positions(ctx: _Context) -> Iterator[Violation]:
    """Plan-format rule 3: a dock starts at its depot, or coincides with its UGV."""
    r = ctx.world.dock_radius_m
    for s in _docks(ctx):
        kind, host = ctx.sim.host_kind(s.host), str(s.host)
        if kind == "depot":
            d = ctx.world.depot(host)
            gap = math.dist(s.p0, (d.x, d.y))
            if gap > r:
                msg = f"docks on depot {host} {gap:.0f} m away"
                yield Violation(ViolationKind.DOCK_POSITION, s.vehicle, s.t0, msg)
        elif kind == "ugv":
            for t, p in ((s.t0, s.p0), (s.t1, s.p1)):
                gap = math.dist(p, ctx.sim.position_at(host, t))
                if gap > r:
                    msg = f"docked on {host} but {gap:.0f} m from it"
                    yield Violation(ViolationKind.DOCK_POSITION, s.vehicle, t, msg)


def _pads(ctx: _Context, host: str) -> int | None:
    if host in ctx.sim.ugv_specs:
        return ctx.sim.ugv_specs[host].pads
    return ctx.world.depot(host).uav_pads if ctx.sim.host_kind(host) == "depot" else None


def _check_pads(ctx: _Context) -> Iterator[Violation]:
    """Plan-format rule 3: at most `pads` UAVs on a host at once (one report per host)."""
    first: dict[str, float] = {}
    most: Counter[str] = Counter()
    ev = ctx.sim.events
    for a, b in itertools.pairwise(ev):
        on = Counter(h for u in ctx.sim.uav_specs if (h := ctx.sim.host_at(u, 0.5 * (a + b))))
        for host, n in on.items():
            pads = _pads(ctx, host)
            if pads is not None and n > pads:
                first.setdefault(host, a)
                most[host] = max(most[host], n)
    for host, t in first.items():
        msg = f"{most[host]} UAVs docked on {host}, which has {_pads(ctx, host)} pads"
        yield Violation(ViolationKind.PAD_CAPACITY, host, t, msg)


# Ground rules ----------------------------------------------------------------


def _check_off_pad(ctx: _Context) -> Iterator[Violation]:
    if ctx.sim.rules.off_pad_landing:
        return
    for vid in ctx.sim.uav_specs:
        for s in ctx.sim.segments(vid):
            if s.mode == "landed":
                msg = f"segment {s.index} lands off-pad, which the scenario forbids"
                yield Violation(ViolationKind.LANDING, vid, s.t0, msg)


def _check_ground_time(ctx: _Context) -> Iterator[Violation]:
    for vid in ctx.sim.uav_specs:
        for ph in ctx.sim.ground_phases(vid):
            s = ph.segment
            stay = ph.run[1] - ph.run[0]
            if stay < ph.required_s - 1e-9:
                need = ph.required_s
                msg = f"{s.mode} of {stay:.1f} s, landing + take-off need {need:.1f} s"
                yield Violation(ViolationKind.LANDING, vid, s.t0, msg)


def _windows_by_host(ctx: _Context) -> dict[str, list[tuple[float, float, str]]]:
    out: dict[str, list[tuple[float, float, str]]] = {}
    for vid in ctx.sim.uav_specs:
        for ph in ctx.sim.ground_phases(vid):
            if ph.segment.mode == "dock" and ph.segment.host is not None:
                for lo, hi in ph.windows:
                    out.setdefault(ph.segment.host, []).append((lo, hi, vid))
    return out


def _check_single_pad(ctx: _Context) -> Iterator[Violation]:
    """ARL rule: one UAV lands or takes off at a time on each host."""
    if not ctx.sim.rules.single_pad_operations:
        return
    for host, windows in _windows_by_host(ctx).items():
        windows.sort()
        for i, (lo, hi, vid) in enumerate(windows):
            for lo2, _, vid2 in windows[i + 1 :]:
                # A UAV's own overlapping windows are a too-short ground segment instead.
                if lo2 < hi and lo < hi and vid2 != vid:
                    msg = f"landing/take-off on {host} overlaps {vid}'s"
                    yield Violation(ViolationKind.LANDING, vid2, lo2, msg)


def _check_start(ctx: _Context, start: SystemState) -> Iterator[Violation]:
    """A UAV on the ground at the start takes off through its window, not in the air at t = 0."""
    rules = ctx.sim.rules
    if rules.takeoff_time_s <= 0.0 and rules.takeoff_energy_j <= 0.0:
        return
    grounded = {v.id for v in start.vehicles if v.type == "uav" and not v.airborne}
    for vid in ctx.sim.uav_specs:
        segs = ctx.sim.segments(vid)
        if vid in grounded and segs and segs[0].mode in AIRBORNE_MODES:
            msg = (
                f"on the ground at the start, but {segs[0].mode} from t = 0: a take-off "
                f"stands {rules.takeoff_time_s:g} s and {rules.takeoff_energy_j:g} J on the pad"
            )
            yield Violation(ViolationKind.LANDING, vid, 0.0, msg)


def _check_docking_speed(ctx: _Context) -> Iterator[Violation]:
    """ARL rule: the host UGV is slow while a UAV lands on it or takes off from it."""
    limit = ctx.sim.rules.ugv_max_speed_docking_mps
    if limit is None:
        return
    for host, windows in _windows_by_host(ctx).items():
        if host not in ctx.sim.ugv_specs:
            continue
        for lo, hi, vid in windows:
            v = ctx.sim.max_speed_between(host, lo, hi)
            if v > limit + 1e-9:
                msg = f"{host} moves at {v:.2f} m/s during a landing/take-off, max {limit:.2f}"
                yield Violation(ViolationKind.LANDING, vid, lo, msg)


def _check_rides(ctx: _Context) -> Iterator[Violation]:
    """Without `ugv_carries_uavs`, a UGV stands still while a UAV is docked on it.

    ArduPilot SITL cannot carry a copter: one that landed on a rover stays on the ground
    where it landed when the rover drives on. A docked span (a run of dock segments on
    one UGV, or the rest on it after the UAV's end) in which the UGV travels more than
    `RIDE_TOL_M` is a ride.
    """
    if ctx.sim.rules.ugv_carries_uavs:
        return
    for vid in ctx.sim.uav_specs:
        for host, t0, t1 in ctx.sim.dock_spans(vid):
            moved = ctx.sim.distance_between(host, t0, t1)
            if moved > RIDE_TOL_M:
                drives = (s for s in ctx.sim.segments(host) if s.t0 < t1 and s.t1 > t0)
                start = next((max(t0, s.t0) for s in drives if s.distance > 0.0), t0)
                msg = f"docked on {host} from t={t0:.1f}s while it drives {moved:.1f} m"
                yield Violation(ViolationKind.RIDE, vid, start, msg)


# Task and end ----------------------------------------------------------------


def _check_sites(ctx: _Context) -> Iterator[Violation]:
    """Plan-format rule 4: every task site of the plan is visited."""
    r = ctx.world.visit_radius_m
    for site in ctx.plan.task_sites:
        if site.id not in ctx.sim.visit_times:
            msg = f"task site {site.id} ({site.x:.0f}, {site.y:.0f}) never within {r:.0f} m"
            yield Violation(ViolationKind.SITE_MISSED, None, None, msg)


def _check_end_states(ctx: _Context) -> Iterator[Violation]:
    """Plan-format "end": a UAV ends landed at a depot or on a UGV."""
    r = ctx.world.dock_radius_m
    for vid in ctx.sim.uav_specs:
        end = ctx.plan.vehicle(vid).timeline[-1]
        at_depot = ctx.world.depot_at(end.x, end.y) is not None
        on_ugv = any(
            math.dist((end.x, end.y), ctx.sim.position_at(g, end.t)) <= r for g in ctx.sim.ugv_specs
        )
        if not (at_depot or on_ugv):
            msg = f"ends at ({end.x:.0f}, {end.y:.0f}), not at a depot or on a UGV"
            yield Violation(ViolationKind.END_STATE, vid, end.t, msg)


def _check_times(ctx: _Context) -> Iterator[Violation]:
    """Plan-format rule 5: the stated mission and coverage times are the simulated ones."""
    sim, plan = ctx.sim, ctx.plan
    if abs(plan.mission_time_s - sim.mission_time_s) > TIME_TOL_S:
        msg = f"mission_time_s {plan.mission_time_s:.1f}, last end at {sim.mission_time_s:.1f}"
        yield Violation(ViolationKind.TIMES, None, None, msg)
    stated, actual = plan.coverage_time_s, sim.coverage_time_s
    if stated is None or actual is None:
        same = stated is None and actual is None
    else:
        same = abs(stated - actual) <= TIME_TOL_S
    if not same:
        msg = f"coverage_time_s {stated}, simulated {actual}"
        yield Violation(ViolationKind.TIMES, None, None, msg)


_CHECKS: tuple[Check, ...] = (
    _check_vehicles,
    _check_capacity,
    _check_energy,
    _check_beliefs,
    _check_speed,
    _check_stationary,
    _check_off_road,
    _check_map,
    _check_hosts,
    _check_dock_positions,
    _check_pads,
    _check_off_pad,
    _check_ground_time,
    _check_single_pad,
    _check_docking_speed,
    _check_rides,
    _check_sites,
    _check_end_states,
    _check_times,
)
