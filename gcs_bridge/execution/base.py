"""What both vehicle executors share: the context, retried commands, plan versions.

An executor follows the active plan (`PlanBoard.active`): a newly adopted
version replaces the legs still to fly. Commands that time out or meet a lost
link are retried once the link is back (each retry counted); a vehicle that
keeps rejecting raises `ExecutionError`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from typing import TypeVar

from gcs_bridge.mavlink import (
    CommandNotConfirmed,
    CommandRejected,
    CommandTimeout,
    LinkLost,
    MissionError,
    MissionItem,
    Telemetry,
    Vehicle,
)
from gcs_bridge.missions.items import MAV_CMD_DO_SET_MISSION_CURRENT, VehicleMissions
from gcs_bridge.missions.items import MissionItem as PlannedItem
from gcs_bridge.session import LiveState
from gcs_bridge.state.energy import EnergyWatch
from gcs_bridge.state.events import Activity, Counters, EventLog
from gcs_bridge.state.pads import PadSchedule
from gcs_bridge.state.plans import ActivePlan, PlanBoard
from gcs_bridge.state.rendezvous import RendezvousBoard
from gcs_bridge.state.telemetry import FleetTelemetry
from gcs_bridge.state.waiting import Waiter
from planner.model.problem import PlanningModel
from vehicle_models.fleet import FleetConfig
from vehicle_models.geo import LocalFrame

__all__ = [
    "AT_POINT_M",
    "ExecutionContext",
    "ExecutionError",
    "OnUpload",
    "VehicleExecutor",
    "to_wire",
]

log = logging.getLogger(__name__)

T = TypeVar("T")

STILL_MPS = 0.3
AT_POINT_M = 15.0  # a vehicle this close to a hold / loiter point has arrived
ATTEMPTS = 5

OnUpload = Callable[[str, Sequence[PlannedItem]], None]


@dataclass(frozen=True)
class ExecutionContext:
    """What an executor reads and writes of the live run, one collaborator each."""

    fleet: FleetConfig
    frame: LocalFrame
    model: PlanningModel  # the fleet file's (EnergyWatch corrects it as measured)
    waiter: Waiter  # waits on any change (`until`)
    telemetry: FleetTelemetry  # reads; writes the UAV's pad at touch-down and take-off
    pads: PadSchedule  # single-pad rules: touch-downs and busy pads
    plans: PlanBoard  # follows the active plan; requests a replan when off it
    rendezvous: RendezvousBoard  # UGVs write where they are parked; UAVs read it
    activity: Activity  # what its vehicle is doing
    events: EventLog
    counters: Counters
    energy: EnergyWatch  # tells the speed commanded; reads the corrections

    @staticmethod
    def of(state: LiveState) -> ExecutionContext:
        return ExecutionContext(
            fleet=state.fleet,
            frame=state.frame,
            model=state.model,
            waiter=state.waiter,
            telemetry=state.telemetry,
            pads=state.pads,
            plans=state.plans,
            rendezvous=state.rendezvous,
            activity=state.activity,
            events=state.events,
            counters=state.counters,
            energy=state.energy,
        )


class ExecutionError(RuntimeError):
    """A vehicle refused what the plan needs of it (after retries): the run cannot go on."""


def to_wire(items: Sequence[PlannedItem]) -> list[MissionItem]:
    """Planned mission items -> the MAVLink layer's MissionItem (same fields, same meaning)."""
    return [
        MissionItem(i.command, i.frame, i.p1, i.p2, i.p3, i.p4, i.lat, i.lon, i.alt, i.autocontinue)
        for i in items
    ]


class VehicleExecutor:
    """What both executors share: the vehicle, the context, retried commands, plan versions."""

    def __init__(self, ctx: ExecutionContext, vehicle: Vehicle, on_upload: OnUpload) -> None:
        self.ctx = ctx
        self.telemetry = ctx.telemetry
        self.until = ctx.waiter.until  # return once a predicate holds (vehicle-time timeout)
        self.vehicle = vehicle
        self.id = vehicle.id
        self.on_upload = on_upload
        self.version = -1
        self.t0 = 0.0

    @property
    def tel(self) -> Telemetry:
        return self.telemetry.latest[self.id]

    def _new_plan(self) -> ActivePlan | None:
        active = self.ctx.plans.active
        if active is None or active.version == self.version:
            return None
        return active

    def _take_new_plan(self) -> tuple[ActivePlan, VehicleMissions | None] | None:
        """Follow a newly adopted plan: its version and start; this vehicle's missions in it."""
        active = self._new_plan()
        if active is None:
            return None
        self.version, self.t0 = active.version, active.t0
        return active, active.missions.get(self.id)

    async def _retrying(self, what: str, call: Callable[[], Awaitable[T]]) -> T:
        """Run a command; on a timeout or lost link wait for the link and try again."""
        for attempt in range(1, ATTEMPTS + 1):
            try:
                return await call()
            except (
                CommandTimeout,
                CommandNotConfirmed,
                LinkLost,
                MissionError,
                CommandRejected,
            ) as exc:
                if attempt == ATTEMPTS:
                    raise ExecutionError(f"{self.id}: {what} failed: {exc}") from exc
                self.ctx.counters.retries += 1
                log.warning("%s: %s failed (%s), retrying", self.id, what, exc)
                await self.until(lambda: self.vehicle.connected)
        raise ExecutionError(f"{self.id}: {what} failed")  # not reached

    async def _upload(self, items: Sequence[PlannedItem], leg: str) -> None:
        await self._retrying("mission upload", lambda: self.vehicle.upload_mission(to_wire(items)))
        self.ctx.counters.uploads += 1
        self.on_upload(self.id, items)
        self.ctx.events.event("upload", vehicle=self.id, leg=leg, items=len(items))

    async def _set_current(self, index: int) -> None:
        """MAV_CMD_DO_SET_MISSION_CURRENT to `index` of the uploaded items (home hidden)."""
        seq = index + 1 if self.vehicle.flavour.home_is_item_0 else index
        await self._retrying(
            "set current item",
            lambda: self.vehicle.commands.send_long(MAV_CMD_DO_SET_MISSION_CURRENT, (float(seq),)),
        )

    def _dist(self, x: float, y: float) -> float:
        tel = self.tel
        if tel.x is None or tel.y is None:
            return math.inf
        return math.dist((tel.x, tel.y), (x, y))

    def _still(self, vehicle_id: str | None = None) -> bool:
        tel = self.telemetry.latest[vehicle_id or self.id]
        return (tel.ground_speed_mps or 0.0) < STILL_MPS
