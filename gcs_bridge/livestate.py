"""Telemetry -> the paper's state x = [p_x, p_y, e, f per vehicle, gamma], live.

`MissionClock` turns each vehicle's own clock (`time_boot_s`) into mission
time, zero when the first plan is made: the mock (and SITL with a speedup)
stamps every message with simulated time, so the mission runs on vehicle
time, never on the wall clock. `Placement` decides where a UAV stands (a
depot pad, a UGV's pad, or the ground off-pad), which is the status flag f of
Table I. `SiteTracker` marks a task site visited when some vehicle's reported
position comes within the visit radius (plan-format rule 4), from telemetry
only, never from the plan.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from gcs_bridge.mavlink import LandedState, Telemetry
from planner.model.plan import TaskSitePoint
from planner.model.transition import SystemState, VehicleState
from vehicle_models.fleet import FleetConfig

__all__ = [
    "MissionClock",
    "Placement",
    "SiteTracker",
    "is_airborne",
    "mode_hint",
    "place_of",
    "system_state",
]

AIRBORNE_ALT_M = 1.0  # relative altitude above which a UAV without EXTENDED_SYS_STATE flies
MOVING_MPS = 0.3  # ground speed under which a vehicle counts as standing still
TIE_M = 1.0  # hosts whose distances differ by less are a tie (landed-on pad, then depot)


@dataclass
class MissionClock:
    """Mission time of every vehicle: its `time_boot_s` minus its clock at mission start."""

    offsets: dict[str, float] = field(default_factory=dict)

    @property
    def started(self) -> bool:
        return bool(self.offsets)

    def start(self, latest: Mapping[str, Telemetry]) -> None:
        """Zero the clock now; ValueError if a vehicle has not reported its time yet."""
        missing = [vid for vid, t in latest.items() if t.time_boot_s is None]
        if missing:
            raise ValueError(f"no clock from {', '.join(missing)} yet")
        self.offsets = {vid: float(t.time_boot_s or 0.0) for vid, t in latest.items()}

    def of(self, tel: Telemetry) -> float | None:
        """The mission time of a snapshot (None before the start or without a clock)."""
        offset = self.offsets.get(tel.vehicle_id)
        if offset is None or tel.time_boot_s is None:
            return None
        return tel.time_boot_s - offset

    def of_position(self, tel: Telemetry) -> float | None:
        """The mission time its position was measured at: a lost GLOBAL_POSITION_INT leaves
        a position older than the clock that SYSTEM_TIME has moved on."""
        offset = self.offsets.get(tel.vehicle_id)
        boot = tel.position_time_s if tel.position_time_s is not None else tel.time_boot_s
        if offset is None or boot is None:
            return None
        return boot - offset

    def now(self, latest: Mapping[str, Telemetry]) -> float:
        """The latest mission time any vehicle reported (a silent link lags behind)."""
        times = [t for t in (self.of(tel) for tel in latest.values()) if t is not None]
        return max(times, default=0.0)


def is_airborne(tel: Telemetry) -> bool:
    """EXTENDED_SYS_STATE's landed state; relative altitude when the vehicle does not send it."""
    if tel.landed_state in (LandedState.IN_AIR, LandedState.TAKEOFF, LandedState.LANDING):
        return True
    if tel.landed_state is LandedState.ON_GROUND:
        return False
    return (tel.relative_alt or 0.0) > AIRBORNE_ALT_M


@dataclass(frozen=True, slots=True)
class Placement:
    """Where a UAV is: in the air, on a depot pad or a UGV (`host`), or on the ground off-pad."""

    airborne: bool
    host: str | None
    host_kind: str | None  # "depot", "ugv" or None


def place_of(
    fleet: FleetConfig,
    tel: Telemetry,
    latest: Mapping[str, Telemetry],
    *,
    prefer: str | None = None,
) -> Placement:
    """A UAV's placement from its telemetry and the UGVs' positions, by proximity.

    On the ground its host is what the mock's world (and a deck) seats it on: the
    nearest depot (charging or not) or UGV within the dock radius, and no UGV that
    drives faster than the rules' docking speed limit. Hosts within `TIE_M` of the
    nearest are a tie (telemetry rounds positions to 1 cm, GPS is noisier): `prefer`
    (the pad the bridge landed it on) wins a tie, then a depot, so a UAV standing on a
    depot where a UGV also stands is on the depot's pad, as the mock seats it at the
    start. Only meaningful at a touchdown or at the start: a UAV on the ground does not
    change host when a UGV drives past (`Hub` keeps the host decided at touchdown).
    """
    if is_airborne(tel) or tel.x is None or tel.y is None:
        return Placement(True, None, None)
    rules = fleet.rules
    here = (tel.x, tel.y)
    near: list[tuple[float, int, str, str]] = []  # (distance, depot first on a tie, id, kind)
    for d in fleet.depots:
        dist = math.dist(here, (d.x, d.y))
        if dist <= rules.dock_radius_m:  # a depot that does not charge still has pads
            near.append((dist, 0, d.id, "depot"))
    for ugv in fleet.ugvs:
        u = latest.get(ugv.id)
        if u is None or u.x is None or u.y is None:
            continue
        limit = rules.ugv_max_speed_docking_mps
        if limit is not None and (u.ground_speed_mps or 0.0) > limit:
            continue
        dist = math.dist(here, (u.x, u.y))
        if dist <= rules.dock_radius_m:
            near.append((dist, 1, ugv.id, "ugv"))
    if not near:
        return Placement(False, None, None)
    nearest = min(near)[0]
    tied = [c for c in near if c[0] <= nearest + TIE_M]
    _, _, host, kind = min(tied, key=lambda c: (c[2] != prefer, c[1], c[0]))
    return Placement(False, host, kind)


def mode_hint(vtype: str, tel: Telemetry, place: Placement | None) -> tuple[str, str | None]:
    """The executed record's segment kind for a sample: (mode hint, host)."""
    moving = (tel.ground_speed_mps or 0.0) > MOVING_MPS
    if vtype == "ugv":
        return ("move" if moving else "wait", None)
    if place is None or place.airborne:
        return ("move" if moving else "hover", None)
    if place.host is not None:
        return ("dock", place.host)
    return ("landed", None)


def system_state(
    fleet: FleetConfig,
    latest: Mapping[str, Telemetry],
    places: Mapping[str, Placement],
) -> SystemState:
    """x = [x_1, ..., x_J, gamma] from the latest telemetry and the UAVs' placements.

    Re-based to gamma = 0. A UAV on a UGV stands where the UGV is (plan-format
    rule 3); a UGV's flag f is the number of UAVs on it (Table I). Energies are
    clamped to [0, capacity].
    """
    states = []
    for v in fleet.vehicles:
        tel = latest[v.id]
        if tel.x is None or tel.y is None:
            raise ValueError(f"{v.id}: no position reported yet")
        energy = min(v.battery_j, max(0.0, tel.battery.energy_j or 0.0))
        x, y = tel.x, tel.y
        if v.type == "ugv":
            docked = sum(1 for p in places.values() if p.host == v.id)
            states.append(VehicleState(v.id, "ugv", x, y, energy, docked=docked))
            continue
        p = places[v.id]
        if p.host_kind == "ugv" and p.host is not None:
            host = latest[p.host]
            x, y = host.x or x, host.y or y
        states.append(VehicleState(v.id, "uav", x, y, energy, host=p.host, airborne=p.airborne))
    return SystemState(tuple(states), 0.0)


class SiteTracker:
    """Which task sites some vehicle has been reported within the visit radius of."""

    def __init__(self, sites: Iterable[TaskSitePoint], radius_m: float) -> None:
        self.sites = tuple(sites)
        self.radius_m = radius_m
        self.visited: dict[str, tuple[float, str]] = {}  # site -> (mission time, vehicle)

    def update(self, vehicle_id: str, t: float, x: float, y: float) -> list[str]:
        """Record a position; the ids of the sites it visits for the first time."""
        new = []
        for s in self.sites:
            if s.id not in self.visited and math.dist((x, y), (s.x, s.y)) <= self.radius_m:
                self.visited[s.id] = (t, vehicle_id)
                new.append(s.id)
        return new

    def left(self) -> tuple[TaskSitePoint, ...]:
        return tuple(s for s in self.sites if s.id not in self.visited)

    @property
    def done(self) -> bool:
        return len(self.visited) == len(self.sites)
