"""Connection strings, read as the GCS reads them, and the mock taking the other end."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Iterator
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

import sitl_mock
from sitl_mock import (
    ConnectionSpec,
    MockFleet,
    TransportError,
    parse_connection,
    servable,
    vehicle_listens,
)
from tests.sitl_mock.helpers import fleet_config
from vehicle_models import connection

pytestmark = pytest.mark.timeout(30)

REQUEST_MESSAGE = mavlink.MAV_CMD_REQUEST_MESSAGE
AUTOPILOT_VERSION = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION


def test_the_grammar_is_the_fleet_files() -> None:
    """sitl_mock re-exports the one connection grammar; it does not define its own."""
    assert sitl_mock.parse_connection is connection.parse_connection
    assert sitl_mock.ConnectionSpec is connection.ConnectionSpec
    assert issubclass(TransportError, connection.ConnectionStringError)


@pytest.mark.parametrize(
    ("text", "spec"),
    [
        ("tcp:127.0.0.1:5760", ConnectionSpec("tcp", "127.0.0.1", 5760)),
        ("tcp://127.0.0.1:0", ConnectionSpec("tcp", "127.0.0.1", 0)),
        ("udpin:localhost:14551", ConnectionSpec("udpin", "127.0.0.1", 14551)),
        ("udpout:127.0.0.2:14552", ConnectionSpec("udpout", "127.0.0.2", 14552)),
        ("udp:127.0.0.1:14550", ConnectionSpec("udpout", "127.0.0.1", 14550)),
        ("udpout:127.0.0.1:0", ConnectionSpec("udpout", "127.0.0.1", 0)),
        ("tcp:[::1]:0", ConnectionSpec("tcp", "::1", 0)),
    ],
)
def test_loopback_connections_are_servable(text: str, spec: ConnectionSpec) -> None:
    """The fleet file's strings keep the GCS's view (udp: is udpout, as in gcs-bridge); the
    mock serves loopback hosts, localhost as 127.0.0.1."""
    assert servable(text) == spec


@pytest.mark.parametrize(
    ("text", "vehicle_listens_there"),
    [("tcp:127.0.0.1:5760", True), ("udpout:127.0.0.1:1", True), ("udpin:127.0.0.1:1", False)],
)
def test_the_vehicle_listens_where_the_gcs_does_not(text: str, vehicle_listens_there: bool) -> None:
    """tcp/udpout: the GCS reaches out, so the vehicle binds; udpin: the GCS binds."""
    assert vehicle_listens(parse_connection(text)) is vehicle_listens_there


@pytest.mark.parametrize(
    "text",
    [
        "tcp:0.0.0.0:5760",
        "udpin:192.168.1.5:14550",
        "udpin:[2001:db8::1]:14550",
        "tcp:example.com:1",
        "serial:/dev/ttyUSB0:57600",
        "udpin:127.0.0.1:0",
    ],
)
def test_unservable_connections_are_refused(text: str) -> None:
    """Non-loopback hosts, serial ports and a udpin with no port to send to: TransportError."""
    with pytest.raises(TransportError, match="connection"):
        servable(text)


@pytest.mark.parametrize(
    "text", ["serial:/dev/x", "tcpin:127.0.0.1:5760", "udpout:127.0.0.1:70000", "tcp:h:port"]
)
def test_strings_outside_the_grammar_are_refused(text: str) -> None:
    """A string the grammar refuses is its ConnectionStringError, naming the connection."""
    with pytest.raises(connection.ConnectionStringError, match="connection"):
        servable(text)


class _Gcs(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.inbox: asyncio.Queue[Any] = asyncio.Queue()

    def datagram_received(self, data: bytes, addr: Any) -> None:
        for msg in self.mav.parse_buffer(data) or []:
            self.inbox.put_nowait(msg)


async def test_udpout_vehicle_replies_to_the_last_sender() -> None:
    """A udpout vehicle listens; it streams to whoever sent it a packet, and answers commands."""
    cfg = fleet_config()
    async with MockFleet(cfg, speedup=5, connections={"uav1": "udpout:127.0.0.1:0"}) as fleet:
        loop = asyncio.get_running_loop()
        transport, gcs = await loop.create_datagram_endpoint(
            _Gcs, remote_addr=fleet.address("uav1")
        )
        try:
            hb = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
            transport.sendto(hb.pack(gcs.mav))
            cmd = mavlink.MAVLink_command_long_message(
                1, 1, REQUEST_MESSAGE, 0, AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0
            )
            transport.sendto(cmd.pack(gcs.mav))
            async with asyncio.timeout(10):
                types: set[str] = set()
                while not {"HEARTBEAT", "COMMAND_ACK", "AUTOPILOT_VERSION"} <= types:
                    types.add((await gcs.inbox.get()).get_type())
        finally:
            transport.close()


# pymavlink's mavutil as the GCS, given the very string of the fleet file -------------


@pytest.fixture
def gcs_mavutil(monkeypatch: pytest.MonkeyPatch) -> Iterator[Any]:
    """mavutil speaking MAVLink 2 from its first packet; its process-wide dialect restored.

    Without MAVLINK20 mavutil starts on v1 and, on the first v2 packet, switches by
    rewriting os.environ itself; setting it here keeps that inside monkeypatch.
    """
    saved = (mavutil.mavlink, mavutil.current_dialect)
    monkeypatch.setenv("MAVLINK20", "1")
    mavutil.set_dialect("ardupilotmega")
    yield mavutil
    mavutil.mavlink, mavutil.current_dialect = saved


async def receive(conn: Any, wanted: dict[str, Any], timeout: float = 10.0) -> dict[str, Any]:
    """The first message of each wanted type passing its check, on a blocking mavutil
    link read off the event loop (in any order); TimeoutError if one does not come."""

    def wait() -> dict[str, Any]:
        got: dict[str, Any] = {}
        deadline = time.monotonic() + timeout
        while len(got) < len(wanted) and (left := deadline - time.monotonic()) > 0:
            msg = conn.recv_match(type=list(wanted), blocking=True, timeout=left)
            if msg is not None and msg.get_type() not in got and wanted[msg.get_type()](msg):
                got[msg.get_type()] = msg
        if len(got) < len(wanted):
            raise TimeoutError(f"no {sorted(set(wanted) - set(got))} within {timeout} s")
        return got

    return await asyncio.to_thread(wait)


def request_autopilot_version(conn: Any, sysid: int) -> None:
    conn.mav.command_long_send(sysid, 1, REQUEST_MESSAGE, 0, AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)


def acked(msg: Any) -> bool:
    return bool(msg.command == REQUEST_MESSAGE and msg.result == mavlink.MAV_RESULT_ACCEPTED)


def from_(sysid: int) -> Any:
    return lambda msg: msg.get_srcSystem() == sysid


async def test_udpin_gcs_hears_a_vehicle_sending_to_it(gcs_mavutil: Any) -> None:
    """udpin:HOST:PORT: the GCS listens there and the vehicle sends there, like SITL's --out."""
    gcs = gcs_mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255)
    try:
        port = gcs.port.getsockname()[1]  # the GCS bound first: a free port, no race
        conn = f"udpin:127.0.0.1:{port}"
        async with MockFleet(fleet_config(), speedup=5, connections={"uav1": conn}) as fleet:
            assert fleet.connection("uav1") == conn
            sysid = fleet.system_id("uav1")
            got = await receive(gcs, {"HEARTBEAT": from_(sysid)})
            assert got["HEARTBEAT"].type == mavlink.MAV_TYPE_QUADROTOR
            request_autopilot_version(gcs, sysid)  # goes to the heartbeat's sender
            await receive(gcs, {"COMMAND_ACK": acked, "AUTOPILOT_VERSION": from_(sysid)})
    finally:
        gcs.close()


@pytest.mark.parametrize("prefix", ["udpout", "udp"])
async def test_udpout_gcs_speaks_first_and_is_answered(gcs_mavutil: Any, prefix: str) -> None:
    """udpout:/udp:HOST:PORT: the vehicle listens there; the GCS sends first, then hears it."""
    conns = {"uav1": f"{prefix}:127.0.0.1:0"}
    async with MockFleet(fleet_config(), speedup=5, connections=conns) as fleet:
        host, port = fleet.address("uav1")
        assert fleet.connection("uav1") == f"udpout:{host}:{port}"
        gcs = gcs_mavutil.mavlink_connection(fleet.connection("uav1"), source_system=255)
        try:
            sysid = fleet.system_id("uav1")
            gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            request_autopilot_version(gcs, sysid)
            answers = {"COMMAND_ACK": acked, "AUTOPILOT_VERSION": from_(sysid)}
            await receive(gcs, {"HEARTBEAT": from_(sysid), **answers})
        finally:
            gcs.close()


async def test_a_udpout_vehicle_cannot_share_the_gcs_port() -> None:
    """Both ends listening on one port is refused at start with a typed error."""
    listener = mavutil.mavudp("127.0.0.1:0", input=True)  # plain socket: no dialect switch
    try:
        port = listener.port.getsockname()[1]
        fleet = MockFleet(fleet_config(), connections={"uav1": f"udpout:127.0.0.1:{port}"})
        with pytest.raises(TransportError, match="cannot open"):
            async with fleet:
                pass
    finally:
        listener.close()
