"""Helpers of the MAVLink-layer tests: a scripted fake vehicle and a small mission.

`FakeVehicle` is a TCP server on loopback speaking MAVLink with its own
pymavlink codec: it can print text before MAVLink (as ArduPilot SITL does on
its first port), send heartbeats of any autopilot flavour, and answer (or not
answer) what the bridge sends through a handler, so tests can script the
quirks the mock autopilot does not have.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_bridge.mavlink import MissionItem, StatusText, Vehicle
from vehicle_models.fleet import FleetConfig
from vehicle_models.geo import LocalFrame

M = mavlink
TAKEOFF, WAYPOINT, LAND = M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LAND
CHANGE_SPEED, DELAY, LOITER = (
    M.MAV_CMD_DO_CHANGE_SPEED,
    M.MAV_CMD_NAV_DELAY,
    M.MAV_CMD_NAV_LOITER_UNLIM,
)

Handler = Callable[["FakeVehicle", Any], None]


def square(config: FleetConfig, start: tuple[float, float], alt: float = 20.0) -> list[MissionItem]:
    """Take off, two waypoints 150 m away, land: the real items, without a home."""
    frame = LocalFrame(config.origin.lat, config.origin.lon, config.origin.alt)
    x, y = start
    a = frame.to_geodetic(x + 150.0, y)
    b = frame.to_geodetic(x + 150.0, y + 150.0)
    return [
        MissionItem(TAKEOFF, alt=alt),
        MissionItem(WAYPOINT, lat=a[0], lon=a[1], alt=alt, p1=1.0),
        MissionItem(WAYPOINT, lat=b[0], lon=b[1], alt=alt + 5.0),
        MissionItem(LAND, lat=b[0], lon=b[1]),
    ]


def regression_mission(lat: float, lon: float, alt: float = 20.0) -> list[MissionItem]:
    """The mission that ArduPilot's storage broke verification on: take off, DO_CHANGE_SPEED
    15.952 (not a float32), a waypoint ~110 m north, NAV_DELAY, loiter, land; the commands
    without a location are sent in MAV_FRAME_MISSION, as gcs_bridge.missions writes them."""
    north = lat + 0.001
    return [
        MissionItem(TAKEOFF, alt=alt),
        MissionItem(CHANGE_SPEED, M.MAV_FRAME_MISSION, p1=1.0, p2=15.952, p3=-1.0),
        MissionItem(WAYPOINT, lat=north, lon=lon, alt=alt, p1=1.5),
        MissionItem(DELAY, M.MAV_FRAME_MISSION, p1=2.0, p2=-1.0, p3=-1.0, p4=-1.0),
        MissionItem(LOITER, lat=north, lon=lon + 0.001, alt=alt),
        MissionItem(LAND, lat=north, lon=lon + 0.001),
    ]


class FakeVehicle:
    """A scripted MAVLink vehicle behind a loopback TCP server (one client at a time)."""

    def __init__(
        self,
        *,
        system_id: int = 1,
        autopilot: int = M.MAV_AUTOPILOT_ARDUPILOTMEGA,
        mav_type: int = M.MAV_TYPE_QUADROTOR,
        prefix: bytes = b"",
        heartbeat_s: float | None = 0.1,
        handler: Handler | None = None,
    ) -> None:
        self.mav = M.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self.mav.robust_parsing = True
        self.autopilot = autopilot
        self.mav_type = mav_type
        self.prefix = prefix
        self.heartbeat_s = heartbeat_s
        self.handler = handler
        self.heartbeats_on = True
        self.received: list[Any] = []
        self.writer: asyncio.StreamWriter | None = None
        self.connected = asyncio.Event()
        self._server: asyncio.Server | None = None
        self._tasks: set[asyncio.Task[None]] = set()
        self.port = 0

    @property
    def connection(self) -> str:
        return f"tcp:127.0.0.1:{self.port}"

    def heartbeat(self, system_id: int | None = None) -> bytes:
        msg = M.MAVLink_heartbeat_message(self.mav_type, self.autopilot, 0, 0, 3, 3)
        if system_id is None:
            return bytes(msg.pack(self.mav))
        other = M.MAVLink(None, srcSystem=system_id, srcComponent=1)
        return bytes(msg.pack(other))

    def send(self, msg: Any) -> None:
        if self.writer is not None and not self.writer.is_closing():
            self.writer.write(bytes(msg.pack(self.mav)))

    def send_raw(self, data: bytes) -> None:
        if self.writer is not None and not self.writer.is_closing():
            self.writer.write(data)

    def of_type(self, msg_type: str) -> list[Any]:
        return [m for m in self.received if m.get_type() == msg_type]

    async def start(self, port: int = 0) -> FakeVehicle:
        self._server = await asyncio.start_server(self._client, "127.0.0.1", port)
        self.port = self._server.sockets[0].getsockname()[1]
        return self

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.writer = writer
        writer.write(self.prefix)
        self.connected.set()
        beat = asyncio.create_task(self._beat())
        self._tasks.add(beat)
        try:
            while data := await reader.read(65536):
                for msg in self.mav.parse_buffer(data) or []:
                    if msg.get_type() == "BAD_DATA":
                        continue
                    self.received.append(msg)
                    if self.handler is not None and msg.get_type() != "HEARTBEAT":
                        self.handler(self, msg)
        except ConnectionError:
            pass
        finally:
            beat.cancel()
            self._tasks.discard(beat)
            writer.close()

    async def _beat(self) -> None:
        while self.heartbeat_s is not None:
            if self.heartbeats_on:
                self.send_raw(self.heartbeat())
            await asyncio.sleep(self.heartbeat_s)

    async def close(self) -> None:
        for task in list(self._tasks):
            task.cancel()
        if self.writer is not None:
            self.writer.close()
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()


async def first_message(source: AsyncIterator[Any], msg_type: str, timeout: float = 5.0) -> Any:
    """The first message of `msg_type` from a link's `messages()`; TimeoutError if none comes."""
    async with asyncio.timeout(timeout):
        async for msg in source:
            if msg.get_type() == msg_type:
                return msg
    raise AssertionError(f"the stream ended before a {msg_type}")


@contextlib.asynccontextmanager
async def fake_vehicle(**kw: Any) -> AsyncIterator[FakeVehicle]:
    fake = FakeVehicle(**kw)
    await fake.start()
    try:
        yield fake
    finally:
        await fake.close()


def storing_server(store: Callable[[Any], Any]) -> Handler:
    """A vehicle that asks for upload items with MISSION_REQUEST, keeps `store(item)` of each
    (a MISSION_ITEM_INT it may change) and serves them back on download."""
    stored: dict[int, Any] = {}
    count = {"n": 0}

    def handler(fake: FakeVehicle, msg: Any) -> None:
        ts, tc = msg.get_srcSystem(), msg.get_srcComponent()
        kind = msg.get_type()
        if kind == "MISSION_COUNT":
            count["n"] = msg.count
            stored.clear()
            fake.send(M.MAVLink_mission_request_message(ts, tc, 0, 0))
        elif kind in ("MISSION_ITEM", "MISSION_ITEM_INT"):
            stored[msg.seq] = store(msg)
            if len(stored) < count["n"]:
                fake.send(M.MAVLink_mission_request_message(ts, tc, len(stored), 0))
            else:
                fake.send(M.MAVLink_mission_ack_message(ts, tc, 0, 0))
        elif kind == "MISSION_REQUEST_LIST":
            fake.send(M.MAVLink_mission_count_message(ts, tc, len(stored), 0))
        elif kind == "MISSION_REQUEST_INT":
            it = stored[msg.seq]
            fake.send(M.MAVLink_mission_item_int_message(
                ts, tc, it.seq, it.frame, it.command, 0, 1, it.param1, it.param2, it.param3,
                it.param4, it.x, it.y, it.z, 0,
            ))  # fmt: skip

    return handler


async def upload_and_listen(
    uav: Vehicle, items: list[MissionItem]
) -> tuple[list[MissionItem], dict[int, Any], list[StatusText]]:
    """Upload (verified) and download `items`: what was stored, the MISSION_ITEM_INTs of the
    download by seq, and every STATUSTEXT the vehicle sent meanwhile."""
    texts: list[StatusText] = []
    wire: dict[int, Any] = {}

    async def listen() -> None:
        async for text in uav.status_texts():
            texts.append(text)

    async def watch() -> None:
        async for msg in uav.link.messages():
            if msg.get_msgId() == M.MAVLINK_MSG_ID_MISSION_ITEM_INT:
                wire[msg.seq] = msg

    tasks = [asyncio.create_task(listen()), asyncio.create_task(watch())]
    await asyncio.sleep(0)
    try:
        await uav.upload_mission(items)
        stored = await uav.download_mission()
        await asyncio.sleep(0.5)  # a warning would follow the transfer's last packet
    finally:
        for task in tasks:
            task.cancel()
    return stored, wire, texts
