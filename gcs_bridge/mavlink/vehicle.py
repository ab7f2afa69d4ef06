"""`Vehicle`: one vehicle's verbs (arm, set_mode, upload_mission...) and its telemetry.

    async with open_vehicle(config, "uav1") as uav:
        await uav.upload_mission(items)
        await uav.set_mode("GUIDED")
        await uav.arm()
        await uav.start_mission()
        async for t in uav.telemetry():
            ...

The façade owns nothing but a task that folds the link's messages into
`Telemetry`; the link (and its reconnects) belongs to whoever opened it.
Mode names are mapped through the vehicle's autopilot flavour, so "HOLD" is
LOITER on ArduCopter, HOLD on ArduRover and AUTO.LOITER on PX4. Every verb
takes `timeout` (per attempt) and `retries`, and raises CommandRejected,
CommandTimeout or LinkLost.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import AsyncIterator, Callable, Sequence
from types import TracebackType
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_bridge.mavlink.autopilot import Autopilot
from gcs_bridge.mavlink.commands import CommandAck, CommandClient, MavFrame
from gcs_bridge.mavlink.errors import ModeNotSupported
from gcs_bridge.mavlink.link import LinkState, MavlinkLink
from gcs_bridge.mavlink.mission import MissionClient, MissionItem
from gcs_bridge.mavlink.streams import Feed
from gcs_bridge.mavlink.telemetry import Telemetry, TelemetryState
from vehicle_models.fleet import FleetConfig
from vehicle_models.geo import LocalFrame

__all__ = ["Vehicle", "open_vehicle"]

log = logging.getLogger(__name__)

M = mavlink
FORCE_ARM_MAGIC = 21196  # COMPONENT_ARM_DISARM param2: skip the pre-arm / in-air checks
NO_CHANGE = -1.0


class Vehicle:
    """Commands, missions and telemetry of the vehicle at the other end of `link`."""

    def __init__(
        self,
        link: MavlinkLink,
        *,
        vehicle_id: str | None = None,
        frame: LocalFrame | None = None,
        battery_j: float | None = None,
    ) -> None:
        self.link = link
        self.id = vehicle_id or f"system{link.target_system}"
        self.commands = CommandClient(link)
        self.missions = MissionClient(link)
        self._state = TelemetryState(self.id, frame=frame, battery_j=battery_j)
        self._feeds: set[Feed[Telemetry]] = set()
        self._changed = asyncio.Event()
        self._task: asyncio.Task[None] | None = None

    @property
    def flavour(self) -> Autopilot:
        return self.link.flavour

    @property
    def latest(self) -> Telemetry:
        """The telemetry as last reported (fields are None until first reported)."""
        return self._state.current

    # Lifecycle ------------------------------------------------------------------------

    async def __aenter__(self) -> Vehicle:
        self._task = asyncio.create_task(self._fold(), name=f"vehicle-telemetry {self.id}")
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            await asyncio.wait({task})
        for feed in self._feeds:
            feed.end()

    async def _fold(self) -> None:
        async for msg in self.link.messages():
            snapshot = self._state.update(msg)
            if snapshot is None:
                continue
            for feed in self._feeds:
                feed.put(snapshot)
            self._changed.set()

    # Telemetry ------------------------------------------------------------------------

    async def telemetry(self) -> AsyncIterator[Telemetry]:
        """Every new snapshot from when iteration starts; ends when the vehicle closes."""
        feed: Feed[Telemetry] = Feed(1000)
        self._feeds.add(feed)
        try:
            async for snapshot in feed:
                yield snapshot
        finally:
            self._feeds.discard(feed)

    async def wait_for(self, predicate: Callable[[Telemetry], bool], timeout: float) -> Telemetry:
        """The first snapshot (the current one included) satisfying `predicate`.

        TimeoutError after `timeout` s; waiting continues through a lost link.
        """
        async with asyncio.timeout(timeout):
            while not predicate(self.latest):
                self._changed.clear()
                await self._changed.wait()
        return self.latest

    # Commands -------------------------------------------------------------------------

    async def arm(self, *, force: bool = False, timeout: float = 2.0, retries: int = 3) -> None:
        """MAV_CMD_COMPONENT_ARM_DISARM; `force` skips the autopilot's pre-arm checks."""
        params = (1.0, FORCE_ARM_MAGIC if force else 0.0)
        await self._long(M.MAV_CMD_COMPONENT_ARM_DISARM, params, timeout, retries)

    async def disarm(self, *, force: bool = False, timeout: float = 2.0, retries: int = 3) -> None:
        """Disarm; `force` disarms even in the air (the vehicle falls)."""
        params = (0.0, FORCE_ARM_MAGIC if force else 0.0)
        await self._long(M.MAV_CMD_COMPONENT_ARM_DISARM, params, timeout, retries)

    async def set_mode(self, mode: str, *, timeout: float = 2.0, retries: int = 3) -> None:
        """MAV_CMD_DO_SET_MODE with the flavour's number for `mode` (e.g. "GUIDED", "HOLD").

        ModeNotSupported if the autopilot has no such mode.
        """
        await self.link.wait_heartbeat(timeout * (retries + 1))
        params = self.flavour.set_mode_params(mode)
        if params is None:
            raise ModeNotSupported(mode, self.flavour.name)
        await self._long(M.MAV_CMD_DO_SET_MODE, params, timeout, retries)

    async def hold(self, *, timeout: float = 2.0, retries: int = 3) -> None:
        """Stop and hold position in the flavour's hold mode (LOITER, HOLD, AUTO.LOITER)."""
        await self.link.wait_heartbeat(timeout * (retries + 1))
        mode = self.flavour.hold_mode
        if mode is None:
            raise ModeNotSupported("HOLD", self.flavour.name)
        await self.set_mode(mode, timeout=timeout, retries=retries)

    async def start_mission(
        self, first: int | None = None, *, timeout: float = 2.0, retries: int = 3
    ) -> None:
        """MAV_CMD_MISSION_START from item `first` (an index into the uploaded items)."""
        params: tuple[float, ...] = ()
        if first is not None:
            seq = first + 1 if self.flavour.home_is_item_0 else first
            params = (float(seq), 0.0)
        await self._long(M.MAV_CMD_MISSION_START, params, timeout, retries)

    async def takeoff(self, alt: float, *, timeout: float = 2.0, retries: int = 3) -> None:
        """MAV_CMD_NAV_TAKEOFF to `alt` metres above home (ArduCopter: armed, in GUIDED)."""
        params = (0.0, 0.0, 0.0, float("nan"), 0.0, 0.0, float(alt))
        await self._long(M.MAV_CMD_NAV_TAKEOFF, params, timeout, retries)

    async def land_at(
        self, lat: float, lon: float, *, timeout: float = 2.0, retries: int = 3
    ) -> None:
        """MAV_CMD_NAV_LAND at (lat, lon) degrees: fly there, then land."""
        params = (0.0, 0.0, 0.0, float("nan"), lat, lon, 0.0)
        await self._long(M.MAV_CMD_NAV_LAND, params, timeout, retries)

    async def goto(
        self,
        lat: float,
        lon: float,
        alt: float,
        *,
        speed_mps: float = NO_CHANGE,
        timeout: float = 2.0,
        retries: int = 3,
    ) -> None:
        """MAV_CMD_DO_REPOSITION (COMMAND_INT, degE7) to `alt` m above home."""
        params = (speed_mps, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0.0, float("nan"))
        await self.commands.send_int(
            M.MAV_CMD_DO_REPOSITION,
            params,
            frame=MavFrame.GLOBAL_RELATIVE_ALT_INT,
            lat=lat,
            lon=lon,
            alt=alt,
            timeout=timeout,
            retries=retries,
        )

    async def return_to_launch(self, *, timeout: float = 2.0, retries: int = 3) -> None:
        await self._long(M.MAV_CMD_NAV_RETURN_TO_LAUNCH, (), timeout, retries)

    async def change_speed(
        self, speed_mps: float, *, ground: bool = True, timeout: float = 2.0, retries: int = 3
    ) -> None:
        """MAV_CMD_DO_CHANGE_SPEED (ground speed by default; throttle unchanged)."""
        kind = M.SPEED_TYPE_GROUNDSPEED if ground else M.SPEED_TYPE_AIRSPEED
        params = (float(kind), float(speed_mps), NO_CHANGE)
        await self._long(M.MAV_CMD_DO_CHANGE_SPEED, params, timeout, retries)

    async def _long(
        self, command: int, params: Sequence[float], timeout: float, retries: int
    ) -> CommandAck:
        return await self.commands.send_long(command, params, timeout=timeout, retries=retries)

    # Missions -------------------------------------------------------------------------

    async def upload_mission(
        self,
        items: Sequence[MissionItem],
        *,
        item_timeout: float = 1.0,
        retries: int = 5,
        verify: bool = True,
    ) -> None:
        """Replace the mission (without a home item; see `MissionClient.upload`)."""
        await self.missions.upload(items, item_timeout=item_timeout, retries=retries, verify=verify)

    async def download_mission(
        self, *, item_timeout: float = 1.0, retries: int = 5
    ) -> list[MissionItem]:
        return await self.missions.download(item_timeout=item_timeout, retries=retries)

    @property
    def connected(self) -> bool:
        return self.link.state is LinkState.ACTIVE


@contextlib.asynccontextmanager
async def open_vehicle(
    config: FleetConfig,
    vehicle_id: str,
    *,
    connection: str | None = None,
    **link_options: Any,
) -> AsyncIterator[Vehicle]:
    """A link to the fleet file's vehicle and its `Vehicle`, closed together on exit.

    `connection` overrides the fleet file's; `link_options` go to `MavlinkLink`.
    """
    v = config.vehicle(vehicle_id)
    frame = LocalFrame(config.origin.lat, config.origin.lon, config.origin.alt)
    link = MavlinkLink(connection or config.connection(v), config.system_id(v), **link_options)
    async with (
        link,
        Vehicle(link, vehicle_id=v.id, frame=frame, battery_j=v.battery_j) as vehicle,
    ):
        yield vehicle
