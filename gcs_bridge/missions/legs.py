"""Plan -> autopilot missions: one mission per UAV leg between ground phases, one per UGV.

ArduCopter and PX4 disarm after landing, so a UAV cannot fly a whole plan as
one mission: its plan is split into *legs*, each a take-off, waypoints at the
planned speeds and a landing. Between legs the bridge owns the vehicle (it
watches it charge, waits for the planned departure or energy, uploads the next
leg, arms and starts it). A GCS cannot guide a landing on a moving target, so
every landing on (and take-off from) a UGV happens with the UGV *parked*: the
UGV's mission holds at the rendezvous with NAV_LOITER_UNLIM, the UAV's leg
ends hovering over it with NAV_LOITER_UNLIM, and the bridge commands the
landing once both are there and then advances the UGV with MISSION_SET_CURRENT.

The items, legs and holds themselves are `gcs_bridge.missions.items`.

Semantics chosen where the issue is silent:

* A *ground phase* is a maximal run of `dock` / `landed` segments. Inside one,
  a change of place (landed off-pad -> docked on a UGV, a UGV -> the ground)
  is a transfer the discrete model makes without flying; it becomes a *hop*
  leg (take-off, landing at the new place) departing at the change.
* A leg departs at the start of the planned take-off window (the ground
  segment's end minus the fleet's `takeoff_time_s`); `depart_energy_j` is the
  re-simulated energy just before it.
* `move` segments shorter than 1 m and `hover` segments become
  NAV_LOITER_TIME (whole seconds); DO_CHANGE_SPEED is emitted when the planned
  speed changes by more than 0.05 m/s, clamped to [0.5 m/s, 99.7 % of max speed].
* Coordinates are rounded to what MISSION_ITEM_INT carries (1e-7 degree) and
  parameters to 1e-3, so re-deriving the missions of an unchanged plan gives
  equal items and `missions_changed` sees no change.
* `from_t`: legs that landed before it are dropped, a leg flying at `from_t`
  is cut there and starts in the air (no take-off), the UGV's mission starts
  from its planned position at `from_t`.
* A UGV rendezvous at the UGV's final breakpoint gets no hold: its mission is
  complete and it is parked there. A hold that would be the mission's last
  item is followed by a waypoint at the final position, so releasing it
  completes the mission.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

from gcs_bridge.missions.items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_DELAY,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_MISSION,
    Hold,
    Leg,
    MissionItem,
    Rendezvous,
    VehicleMissions,
    round_param,
)
from planner.continuous.implementation import Simulation, simulate
from planner.continuous.segments import AIRBORNE_MODES, Segment
from planner.model.plan import Plan, VehiclePlan
from planner.model.problem import PlanningModel
from planner.model.world import World
from vehicle_models.fleet import FleetConfig, Vehicle
from vehicle_models.geo import LocalFrame

__all__ = ["hop_mission", "plan_to_missions"]

SPEED_TYPE_GROUND = 1.0  # DO_CHANGE_SPEED param1
MIN_SPEED_MPS = 0.5  # autopilots treat tiny speeds as "no change"; arriving early is safe
SPEED_MARGIN = 0.003  # commanded speeds stay this fraction under the vehicle's limit
SPEED_STEP_MPS = 0.05
STILL_M = 1.0  # a move shorter than this is a hover
TIME_TOL_S = 1.0  # rendezvous closer in time than this are one UGV hold
XY = tuple[float, float]


def plan_to_missions(
    plan: Plan,
    fleet: FleetConfig,
    frame: LocalFrame,
    *,
    from_t: float = 0.0,
    world: World | None = None,
) -> dict[str, VehicleMissions]:
    """Every planned vehicle's missions from plan time `from_t` on (see the module docstring)."""
    sim = simulate(plan, PlanningModel.from_fleet(fleet, world))
    ctx = _Context(plan, fleet, frame, sim)
    specs = {v.id: _uav_leg_specs(ctx, v) for v in plan.vehicles if v.id in sim.uav_specs}
    out: dict[str, VehicleMissions] = {}
    for vp in plan.vehicles:
        if vp.id in sim.uav_specs:
            todo = [s for s in specs[vp.id] if s.t1 > from_t or s.t0 >= from_t]
            legs = tuple(_uav_leg(ctx, vp.id, s, from_t) for s in todo)
            out[vp.id] = VehicleMissions(vp.id, "uav", legs)
        elif vp.id in sim.ugv_specs:
            out[vp.id] = _ugv_missions(ctx, vp, _rendezvous_events(specs, vp.id, from_t), from_t)
    return out


# Shared helpers ----------------------------------------------------------------


@dataclass(frozen=True)
class _Context:
    plan: Plan
    fleet: FleetConfig
    frame: LocalFrame
    sim: Simulation

    def vehicle(self, vid: str) -> Vehicle:
        return self.fleet.vehicle(vid)

    def latlon(self, p: XY) -> tuple[float, float]:
        lat, lon, _ = self.frame.to_geodetic(p[0], p[1])
        return (round(lat, 7), round(lon, 7))

    def speed(self, vid: str, v: float) -> float:
        # Command a hair under the limit: an autopilot tracking exactly the limit shows up in
        # telemetry (1 cm, 1 ms resolution) as just over it, and the executed record is checked.
        top = self.vehicle(vid).max_speed_mps * (1.0 - SPEED_MARGIN)
        return round(min(top, max(MIN_SPEED_MPS, v)), 3)


def _item(
    ctx: _Context,
    command: int,
    p: XY | None = None,
    alt: float = 0.0,
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
) -> MissionItem:
    """A navigation item at local point `p` (relative alt), or a DO item (`p` None)."""
    p1, p2, p3, p4 = (round_param(x) for x in params)
    if p is None:
        return MissionItem(command, MAV_FRAME_MISSION, p1, p2, p3, p4, 0.0, 0.0, 0.0)
    lat, lon = ctx.latlon(p)
    return MissionItem(
        command, MAV_FRAME_GLOBAL_RELATIVE_ALT, p1, p2, p3, p4, lat, lon, round_param(alt)
    )


def _change_speed(ctx: _Context, speed: float) -> MissionItem:
    # DO_CHANGE_SPEED: p1 speed type (1 = ground speed), p2 m/s, p3 throttle (-1 = no change).
    return _item(ctx, MAV_CMD_DO_CHANGE_SPEED, params=(SPEED_TYPE_GROUND, speed, -1.0, 0.0))


# UAV legs ------------------------------------------------------------------------


@dataclass(frozen=True)
class _Place:
    """Where a UAV stands: a depot pad, a UGV's pad or the ground off-pad."""

    kind: Literal["depot", "ugv", "ground"]
    host: str | None
    xy: XY

    def same_as(self, other: _Place, radius: float) -> bool:
        if self.kind == "ugv" or other.kind == "ugv":
            return self.kind == other.kind and self.host == other.host
        return math.dist(self.xy, other.xy) <= radius


@dataclass(frozen=True)
class _LegSpec:
    """A leg before it becomes items: take-off place/time, flight, landing place/time."""

    index: int
    t0: float  # take-off (start of the take-off window)
    t1: float  # landing (start of the ground segment, the rendezvous time)
    start: _Place
    flight: tuple[Segment, ...]
    end: _Place


def _uav_leg_specs(ctx: _Context, vp: VehiclePlan) -> list[_LegSpec]:
    """Walk the segments: every flight, and every change of place on the ground, is a leg."""
    sim, radius = ctx.sim, ctx.fleet.rules.dock_radius_m
    segs = sim.segments(vp.id)
    # A UAV starting on the ground starts where its first ground segment says (on a UGV's pad).
    starts_flying = not segs or segs[0].mode in AIRBORNE_MODES
    place = _start_place(ctx, vp) if starts_flying else None
    flight: list[Segment] | None = [] if starts_flying else None
    depart = 0.0
    specs: list[_LegSpec] = []
    for seg in segs:
        if seg.mode in AIRBORNE_MODES:
            if flight is None:
                depart, flight = _departure(ctx, vp.id, seg.t0), []
            flight.append(seg)
            continue
        here = _ground_place(ctx, seg)
        place = place or here
        if flight is not None or not here.same_as(place, radius):
            t_dep = seg.t0 if flight is None else depart
            specs.append(_LegSpec(len(specs), t_dep, seg.t0, place, tuple(flight or ()), here))
        place, flight = here, None
    if flight is not None and place is not None:  # ends in the air: `end` is the landing
        end = vp.timeline[-1]
        specs.append(_LegSpec(len(specs), depart, end.t, place, tuple(flight), _end_place(ctx, vp)))
    return specs


def _departure(ctx: _Context, vid: str, t_takeoff_end: float) -> float:
    """The start of the take-off window of the ground segment that ends at t_takeoff_end."""
    for phase in ctx.sim.ground_phases(vid):
        if phase.segment.t1 == t_takeoff_end and phase.takeoff is not None:
            return phase.takeoff[0]
    return t_takeoff_end


def _ground_place(ctx: _Context, seg: Segment) -> _Place:
    if seg.mode == "dock" and seg.host is not None:
        kind = ctx.sim.host_kind(seg.host)
        if kind == "ugv":
            return _Place("ugv", seg.host, ctx.sim.position_at(seg.host, seg.t0))
        if kind == "depot":
            d = ctx.sim.world.depot(seg.host)
            return _Place("depot", d.id, (d.x, d.y))
    return _Place("ground", None, seg.p0)


def _start_place(ctx: _Context, vp: VehiclePlan) -> _Place:
    first = vp.timeline[0]
    depot = ctx.sim.world.depot_at(first.x, first.y)
    if depot is not None:
        return _Place("depot", depot.id, (depot.x, depot.y))
    return _Place("ground", None, (first.x, first.y))


def _end_place(ctx: _Context, vp: VehiclePlan) -> _Place:
    """Where a UAV ending in the air lands (the verifier's rest-host rules)."""
    end, sim = vp.timeline[-1], ctx.sim
    if end.host is not None and sim.host_kind(end.host) == "ugv":
        return _Place("ugv", end.host, sim.position_at(end.host, end.t))
    depot = sim.world.depot_at(end.x, end.y)
    if end.host is not None and sim.host_kind(end.host) == "depot":
        depot = sim.world.depot(end.host)
    if depot is not None:
        return _Place("depot", depot.id, (depot.x, depot.y))
    for ugv in sim.ugv_specs:
        if math.dist(sim.position_at(ugv, end.t), (end.x, end.y)) <= ctx.fleet.rules.dock_radius_m:
            return _Place("ugv", ugv, sim.position_at(ugv, end.t))
    return _Place("ground", None, (end.x, end.y))


def _cut(spec: _LegSpec, from_t: float) -> tuple[tuple[Segment, ...], bool]:
    """The flight from `from_t` on, and whether the leg is already airborne then."""
    if not spec.flight or from_t <= spec.flight[0].t0:
        return spec.flight, False
    out = []
    for s in spec.flight:
        if s.t1 <= from_t:
            continue
        if s.t0 < from_t:
            s = replace(s, t0=from_t, p0=s.point_at(from_t))
        out.append(s)
    return tuple(out), True


def _uav_leg(ctx: _Context, vid: str, spec: _LegSpec, from_t: float) -> Leg:
    flight, airborne = _cut(spec, from_t)
    depart = from_t if airborne else spec.t0
    alt = ctx.fleet.cruise_alt_m(ctx.vehicle(vid))
    start, end = spec.start, spec.end
    takeoff = _rendezvous(ctx, start, depart) if start.kind == "ugv" and not airborne else None
    items: list[MissionItem] = []
    if not airborne:
        xy = start.xy if takeoff is None else (takeoff.x, takeoff.y)
        items.append(_item(ctx, MAV_CMD_NAV_TAKEOFF, xy, alt))
    items += _flight_items(ctx, vid, flight, alt)
    _land(ctx, items, end, alt)
    return Leg(
        index=spec.index,
        depart_after_s=depart,
        depart_energy_j=ctx.sim.energy_limits(vid, depart)[0],
        items=tuple(items),
        lands_on=end.host,
        rendezvous=_rendezvous(ctx, end, spec.t1) if end.kind == "ugv" else None,
        takes_off_from=None if airborne else start.host,
        takeoff=takeoff,
        arrive_s=spec.t1,
        airborne=airborne,
    )


def _rendezvous(ctx: _Context, place: _Place, t: float) -> Rendezvous:
    host = str(place.host)
    xy = ctx.sim.position_at(host, t)
    lat, lon = ctx.latlon(xy)
    return Rendezvous(host, xy[0], xy[1], lat, lon, t)


def _flight_items(
    ctx: _Context, vid: str, flight: Sequence[Segment], alt: float
) -> list[MissionItem]:
    items: list[MissionItem] = []
    speed: float | None = None
    for s in flight:
        if s.mode == "hover" or s.distance < STILL_M:
            seconds = round(s.duration)
            if seconds >= 1:
                # NAV_LOITER_TIME: p1 seconds at the point (ArduPilot stores whole seconds).
                items.append(_item(ctx, MAV_CMD_NAV_LOITER_TIME, s.p0, alt, (seconds, 0, 0, 0)))
            continue
        v = ctx.speed(vid, s.speed)
        if speed is None or abs(v - speed) > SPEED_STEP_MPS:
            items.append(_change_speed(ctx, v))
            speed = v
        items.append(_item(ctx, MAV_CMD_NAV_WAYPOINT, s.p1, alt))
    return items


def _land(ctx: _Context, items: list[MissionItem], end: _Place, alt: float) -> None:
    """Close a leg: NAV_LAND on a depot or the ground; over a UGV, WAYPOINT + LOITER_UNLIM."""
    last = items[-1] if items else None
    radius = ctx.fleet.rules.dock_radius_m
    if last is not None and last.command == MAV_CMD_NAV_WAYPOINT and _near(last, end, ctx, radius):
        items.pop()  # the closing items fly there themselves, at the speed in force
    if end.kind == "ugv":
        items.append(_item(ctx, MAV_CMD_NAV_WAYPOINT, end.xy, alt))
        items.append(_item(ctx, MAV_CMD_NAV_LOITER_UNLIM, end.xy, alt))
    else:
        items.append(_item(ctx, MAV_CMD_NAV_LAND, end.xy, 0.0))


def hop_mission(
    start: tuple[float, float], pad: tuple[float, float], alt_m: float
) -> tuple[MissionItem, ...]:
    """A short hop from the ground onto a parked UGV: NAV_TAKEOFF where the UAV stands (`start`,
    lat/lon) to `alt_m`, then NAV_LAND on the UGV (`pad`, lat/lon), which flies over it first."""
    lat0, lon0 = (round(v, 7) for v in start)
    lat1, lon1 = (round(v, 7) for v in pad)
    frame = MAV_FRAME_GLOBAL_RELATIVE_ALT
    return (
        MissionItem(MAV_CMD_NAV_TAKEOFF, frame, 0.0, 0.0, 0.0, 0.0, lat0, lon0, round_param(alt_m)),
        MissionItem(MAV_CMD_NAV_LAND, frame, 0.0, 0.0, 0.0, 0.0, lat1, lon1, 0.0),
    )


def _near(item: MissionItem, place: _Place, ctx: _Context, radius: float) -> bool:
    x, y, _ = ctx.frame.to_local(item.lat, item.lon)
    return math.dist((x, y), place.xy) <= radius


# UGV mission ---------------------------------------------------------------------


@dataclass
class _Event:
    t: float
    landing: list[str] = field(default_factory=list)
    departing: list[str] = field(default_factory=list)


def _rendezvous_events(
    specs: Mapping[str, list[_LegSpec]], ugv: str, from_t: float
) -> list[_Event]:
    """Every landing on / take-off from `ugv` at or after `from_t`, clustered in time."""
    raw: list[tuple[float, str, bool]] = []
    for uav, legs in specs.items():
        for s in legs:
            if s.end.kind == "ugv" and s.end.host == ugv and s.t1 >= from_t:
                raw.append((s.t1, uav, True))
            if s.start.kind == "ugv" and s.start.host == ugv and s.t0 >= from_t:
                raw.append((s.t0, uav, False))
    events: list[_Event] = []
    for t, uav, lands in sorted(raw):
        if not events or t - events[-1].t > TIME_TOL_S:
            events.append(_Event(t))
        (events[-1].landing if lands else events[-1].departing).append(uav)
    return events


def _ugv_missions(
    ctx: _Context, vp: VehiclePlan, events: list[_Event], from_t: float
) -> VehicleMissions:
    sim, end_t = ctx.sim, vp.end_time
    holds_at = {e.t: e for e in events if e.t < end_t}
    cuts = sorted({from_t, *holds_at, *(bp.t for bp in vp.timeline if from_t < bp.t <= end_t)})
    items: list[MissionItem] = []
    holds: list[Hold] = []
    held: set[float] = set()
    speed: float | None = None
    k = 0
    while k + 1 < len(cuts):
        t, p = cuts[k], sim.position_at(vp.id, cuts[k])
        m = _still_until(sim, vp.id, cuts, k, holds_at)
        if t in holds_at and t not in held:
            held.add(t)
            e = holds_at[t]
            items += [_item(ctx, MAV_CMD_NAV_WAYPOINT, p), _item(ctx, MAV_CMD_NAV_LOITER_UNLIM, p)]
            holds.append(Hold(len(items) - 1, p[0], p[1], t, cuts[m], tuple(e.landing),
                              tuple(e.departing)))  # fmt: skip
            k = m
        elif m > k:
            # NAV_DELAY: p1 seconds (p2-p4 -1: no time of day) after reaching the point.
            wait = (cuts[m] - t, -1.0, -1.0, -1.0)
            items += [
                _item(ctx, MAV_CMD_NAV_WAYPOINT, p),
                _item(ctx, MAV_CMD_NAV_DELAY, params=wait),
            ]
            k = m
        else:
            q = sim.position_at(vp.id, cuts[k + 1])
            v = ctx.speed(vp.id, math.dist(p, q) / (cuts[k + 1] - t))
            if speed is None or abs(v - speed) > SPEED_STEP_MPS:
                items.append(_change_speed(ctx, v))
                speed = v
            items.append(_item(ctx, MAV_CMD_NAV_WAYPOINT, q))
            k += 1
    if holds and holds[-1].seq == len(items) - 1:
        # A final waypoint lets the release of a last hold complete the mission.
        items.append(_item(ctx, MAV_CMD_NAV_WAYPOINT, sim.position_at(vp.id, end_t)))
    leg = Leg(0, from_t, sim.energy_limits(vp.id, from_t)[0], tuple(items), None, None,
              arrive_s=end_t)  # fmt: skip
    return VehicleMissions(vp.id, "ugv", (leg,), tuple(holds))


def _still_until(
    sim: Simulation, vid: str, cuts: Sequence[float], k: int, holds_at: Mapping[float, _Event]
) -> int:
    """The last cut index m >= k such that the UGV stands still from cuts[k] to cuts[m].

    A stationary run stops at the next hold, which must be its own item.
    """
    m = k
    while m + 1 < len(cuts) and (m == k or cuts[m] not in holds_at):
        a, b = cuts[m], cuts[m + 1]
        seg = sim.segment_at(vid, 0.5 * (a + b))
        moving = seg is not None and seg.mode == "move" and seg.distance >= STILL_M
        if moving:
            break
        m += 1
    return m
