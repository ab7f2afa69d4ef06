"""The live run's shared state: latest telemetry, mission clock, visited sites, the active plan.

Executors and the replanning loop never poll: they `await hub.until(predicate)`,
which re-checks the predicate whenever a telemetry snapshot arrives or the
shared state changes (`poke`). Timeouts are given in vehicle seconds and
turned into wall seconds with the speedup, so a wait means the same at any
time acceleration.

Events go to one place (`event`): the MQTT publisher, the log, the operator
view's recent-events list and the run's counters.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from gcs_bridge.executed import ExecutedRecorder
from gcs_bridge.livestate import (
    MissionClock,
    Placement,
    SiteTracker,
    is_airborne,
    mode_hint,
    place_of,
)
from gcs_bridge.mavlink import LandedState, Telemetry
from gcs_bridge.missions import Hold, VehicleMissions
from gcs_bridge.mqtt import Publisher
from planner.model.plan import Plan
from planner.model.problem import PlanningModel
from planner.model.world import World
from vehicle_models.fleet import FleetConfig
from vehicle_models.geo import LocalFrame

__all__ = ["ActivePlan", "Counters", "Hub"]

log = logging.getLogger(__name__)

SAMPLE_EVERY_S = 0.5  # executed-record samples at most this often (BATTERY_STATUS is 1 Hz)
MIN_WALL_TIMEOUT_S = 3.0
# Under single-pad rules a host's landings and take-offs are kept apart by this much more
# than their windows: the record, sampled at ~1 Hz, places a take-off up to a sample late
# and a landing up to a sample early (gcs_bridge/timeline.py).
PAD_SLOP_S = 1.5
DESCENT_RADIUS_M = 60.0  # a UAV coming down this close to a host is landing on it


@dataclass(frozen=True)
class ActivePlan:
    """The plan being flown: plan time 0 is mission time `t0`; missions chosen per vehicle."""

    plan: Plan
    t0: float
    missions: Mapping[str, VehicleMissions]
    version: int
    changed: frozenset[str]  # vehicles whose missions differ from the previous plan's

    def mission_time(self, plan_t: float) -> float:
        return self.t0 + plan_t


@dataclass
class Counters:
    """What summary.json reports besides the record itself."""

    replans: int = 0
    adopted: int = 0
    uploads: int = 0
    retries: int = 0
    link_losses: int = 0


@dataclass
class _VehicleView:
    phase: str = "ground"
    leg: str = "-"


@dataclass
class Hub:
    """Shared state of one live run (one event loop; no locks needed)."""

    fleet: FleetConfig
    world: World
    frame: LocalFrame
    speedup: float
    publisher: Publisher
    latest: dict[str, Telemetry] = field(default_factory=dict)
    clock: MissionClock = field(default_factory=MissionClock)
    active: ActivePlan | None = None
    hosts: dict[str, str | None] = field(default_factory=dict)  # UAV on the ground -> its pad
    parked: dict[str, Hold | str | None] = field(default_factory=dict)  # UGV -> hold / "end"
    released_holds: dict[str, set[int]] = field(default_factory=dict)  # UGV -> hold seqs passed
    lost: set[str] = field(default_factory=set)
    lost_since: dict[str, float] = field(default_factory=dict)
    counters: Counters = field(default_factory=Counters)
    events: collections.deque[str] = field(default_factory=lambda: collections.deque(maxlen=10))
    planner_status: str = "starting"
    replan_requested: bool = False

    def __post_init__(self) -> None:
        self.model = PlanningModel.from_fleet(self.fleet, self.world)  # the file's reserve
        self.types = {v.id: v.type for v in self.fleet.vehicles}
        self.sites = SiteTracker(self.world.task_sites, self.fleet.rules.visit_radius_m)
        self.recorder = ExecutedRecorder(self.fleet, self.frame)
        self.views = {v.id: _VehicleView() for v in self.fleet.vehicles}
        self._wake = asyncio.Event()
        self._last_sample: dict[str, tuple[float, str, str | None]] = {}
        self._last_battery: dict[str, object] = {}
        self._closing: set[str] = set()  # vehicles whose next battery report closes the record
        self._pad_busy: dict[str, float] = {}  # host -> mission time its pads are free again
        self._landed_at: dict[str, float] = {}  # UAV -> mission time of its last touch-down

    async def final_samples(self, timeout_s: float) -> None:
        """One more record sample of every linked vehicle, paired with a battery report sent
        after now: the executed record then reaches the telemetry that ended the mission (the
        last site can be reached between two 1-Hz samples). Gives up after `timeout_s`
        vehicle seconds."""
        self._closing = {v.id for v in self.fleet.vehicles if v.id not in self.lost}
        try:
            await self.until(lambda: not self._closing, timeout_s)
        except TimeoutError:
            log.warning("no closing sample from %s", ", ".join(sorted(self._closing)))
        self._closing = set()

    # Waiting -------------------------------------------------------------------

    def poke(self) -> None:
        """Wake every waiter to re-check its predicate."""
        wake, self._wake = self._wake, asyncio.Event()
        wake.set()

    async def until(self, predicate: Callable[[], bool], timeout_s: float | None = None) -> None:
        """Return once `predicate()` holds; TimeoutError after `timeout_s` vehicle seconds."""
        async with asyncio.timeout(None if timeout_s is None else self.wall(timeout_s)):
            while not predicate():
                await self._wake.wait()

    def wall(self, vehicle_s: float) -> float:
        """A wall-clock timeout for a wait of `vehicle_s` vehicle seconds (with slack)."""
        return max(MIN_WALL_TIMEOUT_S, 2.0 * vehicle_s / self.speedup)

    # Telemetry -----------------------------------------------------------------

    def now(self) -> float:
        return self.clock.now(self.latest)

    def placement(self, vehicle_id: str) -> Placement:
        """In the air, or on the pad decided at touchdown (`settle`), or by proximity."""
        tel = self.latest[vehicle_id]
        if is_airborne(tel):
            return Placement(True, None, None)
        if vehicle_id in self.hosts:
            host = self.hosts[vehicle_id]
            kind = None if host is None else ("ugv" if self.types.get(host) == "ugv" else "depot")
            return Placement(False, host, kind)
        return place_of(self.fleet, tel, self.latest)

    def settle(self, vehicle_id: str, prefer: str | None = None) -> Placement:
        """A UAV touched down (or stands at the start): decide and keep its pad."""
        place = place_of(self.fleet, self.latest[vehicle_id], self.latest, prefer=prefer)
        self.hosts[vehicle_id] = place.host
        return place

    def took_off(self, vehicle_id: str) -> None:
        self.hosts.pop(vehicle_id, None)

    def placements(self) -> dict[str, Placement]:
        return {v.id: self.placement(v.id) for v in self.fleet.uavs}

    def airborne(self, vehicle_id: str) -> bool:
        return is_airborne(self.latest[vehicle_id])

    def energy_j(self, vehicle_id: str) -> float:
        e = self.latest[vehicle_id].battery.energy_j
        return -math.inf if e is None else e

    def update(self, vehicle_id: str, tel: Telemetry) -> None:
        """A new snapshot: record it, track visits, publish it, wake the waiters."""
        self.latest[vehicle_id] = tel
        t = self.clock.of_position(tel)  # the record pairs a position with when it was true
        if t is not None and t >= 0.0 and tel.x is not None and tel.y is not None:
            self._track(vehicle_id, t, tel.x, tel.y, tel)
        self.poke()

    def _track(self, vid: str, t: float, x: float, y: float, tel: Telemetry) -> None:
        for site in self.sites.update(vid, t, x, y):
            self.event("site_visited", site=site, vehicle=vid, mission_time_s=round(t, 1))
        place = None if self.types[vid] == "ugv" else self.placement(vid)
        hint, host = mode_hint(self.types[vid], tel, place)
        # A sample is taken when a battery report arrives: its energy is then at least as
        # fresh as the position and time it is paired with, so the record never believes
        # in more energy than the battery had (the verifier's belief check, plan format).
        fresh = tel.battery is not self._last_battery.get(vid)
        self._last_battery[vid] = tel.battery
        last = self._last_sample.get(vid)
        energy = tel.battery.energy_j
        due = last is None or t - last[0] >= SAMPLE_EVERY_S or (hint, host) != last[1:]
        due = due or vid in self._closing
        if fresh and due and energy is not None:
            self.recorder.add(vid, t, x, y, energy, hint, host)  # type: ignore[arg-type]
            self._last_sample[vid] = (t, hint, host)
            self._closing.discard(vid)
        if due:
            self.publisher.telemetry(vid, self.telemetry_json(vid, t, tel, place))

    def telemetry_json(
        self, vid: str, t: float, tel: Telemetry, place: Placement | None
    ) -> dict[str, Any]:
        view = self.views[vid]
        return {
            "mission_time_s": round(t, 2),
            "x": tel.x,
            "y": tel.y,
            "lat": tel.lat,
            "lon": tel.lon,
            "alt": tel.relative_alt,
            "energy_j": tel.battery.energy_j,
            "charge_state": tel.battery.charge_state.name,
            "mode": tel.mode,
            "armed": tel.armed,
            "landed_state": tel.landed_state.name,
            "ground_speed_mps": tel.ground_speed_mps,
            "mission_current": tel.mission_current,
            "host": None if place is None else place.host,
            "phase": view.phase,
            "leg": view.leg,
        }

    # Link ------------------------------------------------------------------------

    def link_lost(self, vehicle_id: str, reason: str) -> None:
        self.lost.add(vehicle_id)
        self.lost_since[vehicle_id] = self.now()
        self.counters.link_losses += 1
        self.event("link_lost", vehicle=vehicle_id, reason=reason)
        self.poke()

    def link_restored(self, vehicle_id: str) -> None:
        self.lost.discard(vehicle_id)
        self.lost_since.pop(vehicle_id, None)
        self.replan_requested = True  # the state moved on without us: plan from it at once
        self.event("link_restored", vehicle=vehicle_id)
        self.poke()

    # Plans and coordination ------------------------------------------------------

    def adopt(self, active: ActivePlan) -> None:
        self.active = active
        self.poke()

    def set_phase(self, vehicle_id: str, phase: str, leg: str | None = None) -> None:
        view = self.views[vehicle_id]
        view.phase = phase
        if leg is not None:
            view.leg = leg
        self.poke()

    def phase(self, vehicle_id: str) -> str:
        return self.views[vehicle_id].phase

    def ugv_parked_for(self, ugv: str, uav: str) -> bool:
        """The UGV stands still at a hold that lets `uav` take off (or at its mission's end)."""
        parked = self.parked.get(ugv)
        tel = self.latest.get(ugv)
        still = tel is not None and (tel.ground_speed_mps or 0.0) < 0.3
        if parked == "end":
            return still
        return isinstance(parked, Hold) and uav in parked.departing and still

    def ugv_parked_for_landing(self, ugv: str, uav: str) -> bool:
        """The UGV stands still at a hold where `uav` is to land on it (or at its mission's end)."""
        parked = self.parked.get(ugv)
        tel = self.latest.get(ugv)
        still = tel is not None and (tel.ground_speed_mps or 0.0) < 0.3
        if parked == "end":
            return still
        return isinstance(parked, Hold) and uav in parked.landing and still

    # One landing or take-off at a time (ground rules) ---------------------------------

    def pad_free(self, host: str, for_uav: str) -> bool:
        """No landing or take-off of another UAV on `host` is under way (single-pad rules)."""
        if self.now() < self._pad_busy.get(host, -math.inf):
            return False
        hx, hy = self._host_xy(host)
        for v in self.fleet.uavs:
            tel = self.latest.get(v.id)
            if v.id == for_uav or tel is None or tel.x is None or tel.y is None:
                continue
            coming_down = tel.landed_state is LandedState.LANDING
            if coming_down and math.hypot(tel.x - hx, tel.y - hy) <= DESCENT_RADIUS_M:
                return False
        return True

    def touched_down(self, uav: str) -> None:
        """A UAV's touch-down now: its landing window (ground rules) runs from here."""
        self._landed_at[uav] = self.now()

    def landing_under_way(self) -> bool:
        """Some UAV touched down less than the rules' landing time ago."""
        window = self.fleet.rules.landing_time_s
        now = self.now()
        return any(now < t + window for t in self._landed_at.values())

    def pad_busy(self, host: str, until_s: float) -> None:
        """A landing or take-off on `host` keeps its pads busy until mission time `until_s`."""
        self._pad_busy[host] = max(self._pad_busy.get(host, -math.inf), until_s)

    def _host_xy(self, host: str) -> tuple[float, float]:
        tel = self.latest.get(host)
        if tel is not None and tel.x is not None and tel.y is not None:
            return (tel.x, tel.y)
        d = self.world.depot(host)
        return (d.x, d.y)

    # Events ------------------------------------------------------------------------

    def event(self, kind: str, **fields: Any) -> None:
        text = " ".join(f"{k}={v}" for k, v in fields.items())
        t = self.now() if self.clock.started else 0.0
        self.events.append(f"{t / 60:6.1f} min  {kind} {text}")
        log.info("%s %s", kind, text)
        self.publisher.event(kind, **fields)

    # End of mission ----------------------------------------------------------------

    def mission_done(self) -> bool:
        """Every site visited and every UAV on the ground, on a pad unless it has no legs left."""
        if not self.sites.done:
            return False
        for v in self.fleet.uavs:
            if self.airborne(v.id) or self.phase(v.id) not in ("ground", "done"):
                return False
            if self.placement(v.id).host is None and self.phase(v.id) != "done":
                return False
        return True
