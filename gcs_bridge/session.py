"""One live run's state, built once: the narrow collaborators the executors and the loop share.

Each collaborator has one writer, or a few named in its module:

- `FleetTelemetry`: latest telemetry, mission clock, the pad each UAV is on, lost links
  (written by the link feeds here, and by the UAV executors at touch-down / take-off);
- `PadSchedule`: one landing or take-off at a time on a host (the UAV executors);
- `PlanBoard`: the active plan and replan requests (the replanning loop adopts; anyone
  who sees the fleet off the plan requests);
- `RendezvousBoard`: where each UGV is parked for its UAVs (the UGV executors);
- `Activity`, `EventLog`, `Counters`: what each vehicle does, what happened, how often;
- `SiteTracker` and `RecordSampler`: the task sites seen and the executed record, from
  telemetry only (written here, in `update`).

Every change wakes the waiters of the one `Waiter` (`until` re-checks its predicate).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from gcs_bridge.mavlink import Telemetry
from gcs_bridge.publishing.mqtt import Publisher
from gcs_bridge.records.executed import ExecutedRecorder
from gcs_bridge.records.sampler import RecordSampler
from gcs_bridge.state.charge import ChargeLedger
from gcs_bridge.state.energy import EnergyWatch
from gcs_bridge.state.events import Activity, Counters, EventLog
from gcs_bridge.state.pads import PadSchedule
from gcs_bridge.state.plans import PlanBoard
from gcs_bridge.state.rendezvous import RendezvousBoard
from gcs_bridge.state.sites import SiteTracker
from gcs_bridge.state.telemetry import FleetTelemetry
from gcs_bridge.state.waiting import Waiter
from planner.model.problem import PlanningModel
from planner.model.world import World
from vehicle_models.fleet import FleetConfig
from vehicle_models.geo import LocalFrame

__all__ = ["LiveState"]

REPEAT_S = 60.0  # wall seconds before the same STATUSTEXT from a vehicle is shown again


@dataclass
class LiveState:
    """The collaborators of one live run (one event loop; no locks needed)."""

    fleet: FleetConfig
    world: World
    frame: LocalFrame
    speedup: float
    publisher: Publisher
    journal: Callable[[dict[str, Any]], None] | None = None  # every event, e.g. events.jsonl
    waiter: Waiter = field(init=False)
    telemetry: FleetTelemetry = field(init=False)
    pads: PadSchedule = field(init=False)
    plans: PlanBoard = field(init=False)
    rendezvous: RendezvousBoard = field(init=False)
    activity: Activity = field(init=False)
    events: EventLog = field(init=False)
    counters: Counters = field(init=False)
    sites: SiteTracker = field(init=False)
    energy: EnergyWatch = field(init=False)
    recorder: ExecutedRecorder = field(init=False)
    sampler: RecordSampler = field(init=False)

    def __post_init__(self) -> None:
        self.model = PlanningModel.from_fleet(self.fleet, self.world)  # the file's reserve
        self.waiter = Waiter(self.speedup)
        bridge_charged = frozenset(v.id for v in self.fleet.uavs if v.charge_source == "bridge")
        self.ledger = ChargeLedger(self.model, bridge_charged)
        self.telemetry = FleetTelemetry(self.model, self.waiter, self.ledger)
        self.pads = PadSchedule(self.telemetry, self.world, self.fleet.rules.landing_time_s)
        self.plans = PlanBoard(self.waiter)
        self.rendezvous = RendezvousBoard(self.telemetry, self.waiter)
        self.activity = Activity([v.id for v in self.fleet.vehicles], self.waiter)
        self.events = EventLog(self.publisher, self._event_time, self.journal)
        self.counters = Counters()
        self.sites = SiteTracker(self.world.task_sites, self.fleet.rules.visit_radius_m)
        self.energy = EnergyWatch(self.model)
        self._texts: dict[tuple[str, str], float] = {}  # (vehicle, text) -> when last shown
        self.recorder = ExecutedRecorder(self.fleet, self.frame)
        self.sampler = RecordSampler(
            self.telemetry, self.recorder, self.activity, self.publisher, self.waiter
        )

    def _event_time(self) -> float | None:
        return self.telemetry.now() if self.telemetry.clock.started else None

    def update(self, vehicle_id: str, tel: Telemetry) -> None:
        """A new snapshot: record it, track visits and energy, publish it, wake the waiters."""
        before = self.telemetry.latest.get(vehicle_id)
        self.telemetry.update(vehicle_id, tel)
        self._watch_energy(vehicle_id, tel, before)
        t = self.telemetry.clock.of_position(tel)  # a position is paired with when it was true
        if t is not None and t >= 0.0 and tel.x is not None and tel.y is not None:
            for site in self.sites.update(vehicle_id, t, tel.x, tel.y):
                self.events.event(
                    "site_visited", site=site, vehicle=vehicle_id, mission_time_s=round(t, 1)
                )
            self.sampler.observe(vehicle_id, t, tel.x, tel.y, tel)
        self.waiter.poke()

    def _watch_energy(self, vid: str, tel: Telemetry, before: Telemetry | None) -> None:
        t = self.telemetry.clock.of(tel)
        if t is None:
            return
        fresh = before is None or tel.battery is not before.battery
        speed = tel.ground_speed_mps or 0.0
        if self.telemetry.types[vid] == "uav":
            moving = self.telemetry.airborne(vid)
        else:  # a UGV's battery also pays a docked UAV's charge (Eq. 22): not its own power
            tm = self.telemetry
            uavs = [u for u in tm.latest if tm.types.get(u) == "uav"]
            moving = not any(tm.placement(u).host == vid for u in uavs)
        battery = tel.battery.energy_j if fresh else None
        self.energy.observe(vid, t, speed, moving, battery)

    def mode_changed(self, vehicle_id: str, old: str, new: str, requested: bool) -> None:
        """HEARTBEAT's mode changed; a failsafe the autopilot chose is reported and planned
        around (the bridge stops commanding the vehicle until it hands it back)."""
        self.events.event("mode_changed", vehicle=vehicle_id, old=old, new=new, requested=requested)
        if self.telemetry.autopilot_mode(vehicle_id, new, requested):
            why = f"{vehicle_id}'s autopilot switched to {new} by itself"
            self.plans.request_replan(why, stale=True)

    def status_text(self, vehicle_id: str, severity: str, text: str) -> None:
        """What the autopilot says (STATUSTEXT): logged, published, shown; a text that repeats
        (ArduRover says "Field Elevation Set: 0m" every second) once per `REPEAT_S` of
        wall time."""
        now = time.monotonic()
        key = (vehicle_id, text)
        if now - self._texts.get(key, -math.inf) < REPEAT_S:
            return
        self._texts[key] = now
        self.events.event("statustext", vehicle=vehicle_id, severity=severity, text=text)

    def link_lost(self, vehicle_id: str, reason: str) -> None:
        self.telemetry.link_lost(vehicle_id)
        self.counters.link_losses += 1
        self.events.event("link_lost", vehicle=vehicle_id, reason=reason)

    def link_restored(self, vehicle_id: str) -> None:
        self.telemetry.link_restored(vehicle_id)
        self.events.event("link_restored", vehicle=vehicle_id)
        self.plans.request_replan(f"{vehicle_id}'s link is back: plan from the state it is in")

    def mission_done(self) -> bool:
        """Every site visited and every UAV on the ground, on a pad unless it has no legs left."""
        if not self.sites.done:
            return False
        tm, act = self.telemetry, self.activity
        for v in self.fleet.uavs:
            if tm.airborne(v.id) or act.phase(v.id) not in ("ground", "done"):
                return False
            if tm.placement(v.id).host is None and act.phase(v.id) != "done":
                return False
        return True
