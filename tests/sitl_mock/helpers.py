"""Helpers of the mock's tests: small fleet files, and a pymavlink GCS over real sockets.

`MavClient` is a ground station independent of the bridge (pymavlink's codec, an
inbox and `expect` with timeouts); `upload` drives the mission protocol with it.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock import MockFleet
from vehicle_models.fleet import FleetConfig, parse_fleet

M = mavlink
ITEM_INT = M.MAVLink_mission_item_int_message
GCS_SYSID = 255
GCS_COMPID = 190
REQUESTS = ("MISSION_REQUEST", "MISSION_REQUEST_INT")


def fleet_config(
    vehicles: list[dict[str, Any]] | None = None,
    depots: list[dict[str, Any]] | None = None,
    rules: dict[str, Any] | None = None,
) -> FleetConfig:
    """A 20 km map at the ARL origin with one road; vehicles default to one paper UAV."""
    doc: dict[str, Any] = {
        "scenario": "test",
        "origin": {"lat": 39.5, "lon": -76.7, "alt": 100.0},
        "map": {"x_max": 20000, "y_max": 20000},
        "roads": [{"id": "R", "points": [[0, 0], [20000, 0]]}],
        "depots": depots if depots is not None else [{"id": "D", "x": 1000, "y": 1000}],
        "vehicles": vehicles
        or [{"id": "uav1", "type": "uav", "start": "D", "battery_j": 287700, "max_speed_mps": 16}],
    }
    if rules:
        doc["rules"] = rules
    return parse_fleet(doc)


def uav(vid: str, start: str | dict[str, float] = "D", **kw: Any) -> dict[str, Any]:
    return {
        "id": vid,
        "type": "uav",
        "start": start,
        "battery_j": 287700,
        "max_speed_mps": 16,
        **kw,
    }


def ugv(vid: str, start: str | dict[str, float] = "D", **kw: Any) -> dict[str, Any]:
    base = {"battery_j": 25010000, "max_speed_mps": 4.5, "pads": 2}
    return {"id": vid, "type": "ugv", "start": start, **base, **kw}


class MavClient:
    """A GCS over a real TCP socket: pymavlink codec, an inbox and `expect` with timeouts."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader = reader
        self.writer = writer
        self.mav = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self.mav.robust_parsing = True
        self.inbox: asyncio.Queue[mavlink.MAVLink_message] = asyncio.Queue()
        self._task = asyncio.create_task(self._read())

    async def _read(self) -> None:
        while data := await self.reader.read(65536):
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() != "BAD_DATA":
                    self.inbox.put_nowait(msg)

    def send(self, msg: mavlink.MAVLink_message) -> None:
        self.writer.write(msg.pack(self.mav))

    def send_raw(self, data: bytes) -> None:
        self.writer.write(data)

    async def expect(
        self,
        msg_type: str,
        where: Callable[[Any], bool] = lambda m: True,
        timeout: float = 5.0,
    ) -> Any:
        """The next message of `msg_type` satisfying `where`; TimeoutError if none comes."""
        async with asyncio.timeout(timeout):
            while True:
                msg = await self.inbox.get()
                if msg.get_type() == msg_type and where(msg):
                    return msg

    async def expect_any(self, msg_types: tuple[str, ...], timeout: float = 5.0) -> Any:
        async with asyncio.timeout(timeout):
            while True:
                msg = await self.inbox.get()
                if msg.get_type() in msg_types:
                    return msg

    async def until(self, msg_type: str, timeout: float = 5.0) -> list[Any]:
        """Every message received up to and including the next `msg_type`."""
        seen = []
        async with asyncio.timeout(timeout):
            while True:
                msg = await self.inbox.get()
                seen.append(msg)
                if msg.get_type() == msg_type:
                    return seen

    async def collect(self, msg_type: str, n: int, timeout: float = 10.0) -> list[Any]:
        return [await self.expect(msg_type, timeout=timeout) for _ in range(n)]

    async def command(self, sysid: int, command: int, *params: float, timeout: float = 5.0) -> Any:
        """COMMAND_LONG to `sysid`; returns the matching COMMAND_ACK."""
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        self.send(mavlink.MAVLink_command_long_message(sysid, 1, command, 0, *p))
        return await self.expect(
            "COMMAND_ACK",
            lambda m: m.command == command and m.target_system in (0, GCS_SYSID),
            timeout,
        )

    async def close(self) -> None:
        self._task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self._task
        self.writer.close()
        with contextlib.suppress(ConnectionError):
            await self.writer.wait_closed()


@contextlib.asynccontextmanager
async def mav_client(address: tuple[str, int]) -> AsyncIterator[MavClient]:
    reader, writer = await asyncio.open_connection(*address)
    client = MavClient(reader, writer)
    try:
        yield client
    finally:
        await client.close()


def items_for(fleet: MockFleet) -> list[tuple[int, int, float, float, float]]:
    """(command, frame, lat, lon, alt): home, takeoff, two waypoints, land."""
    la, lo, _ = fleet.frame.to_geodetic(1200.0, 1000.0)
    lb, lob, _ = fleet.frame.to_geodetic(1200.0, 1200.0)
    return [
        (16, 0, 0.0, 0.0, 0.0),
        (22, 6, 0.0, 0.0, 20.0),
        (16, 6, la, lo, 20.0),
        (16, 6, lb, lob, 25.0),
        (21, 6, lb, lob, 0.0),
    ]


def item_msg(seq: int, spec: tuple[int, int, float, float, float], target: int = 1) -> Any:
    cmd, frame, lat, lon, alt = spec
    return ITEM_INT(
        target, 1, seq, frame, cmd, 0, 1, 0, 0, 0, 0, round(lat * 1e7), round(lon * 1e7), alt, 0
    )


async def upload(
    c: MavClient, specs: list[tuple[int, int, float, float, float]], *, resend_s: float = 5.0
) -> Any:
    """A GCS upload that answers every request (MISSION_REQUEST, as ArduPilot 4.5 asks, or
    _INT) with MISSION_ITEM_INT and, hearing nothing, repeats its last packet."""
    last: Any = M.MAVLink_mission_count_message(1, 1, len(specs), 0)
    c.send(last)
    async with asyncio.timeout(40):
        while True:
            try:
                msg = await c.expect_any((*REQUESTS, "MISSION_ACK"), timeout=resend_s)
            except TimeoutError:
                c.send(last)  # our packet or the answer was lost
                continue
            if msg.get_type() == "MISSION_ACK":
                return msg
            last = item_msg(msg.seq, specs[msg.seq])
            c.send(last)
