"""Connection strings and the UDP transport over real loopback sockets."""

from __future__ import annotations

import asyncio
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock import ConnectionSpec, MockFleet, TransportError, parse_connection
from tests.sitl_mock.conftest import fleet_config

pytestmark = pytest.mark.timeout(30)


@pytest.mark.parametrize(
    ("text", "spec"),
    [
        ("tcp:127.0.0.1:5760", ConnectionSpec("tcp", "127.0.0.1", 5760)),
        ("udp:127.0.0.1:14550", ConnectionSpec("udpin", "127.0.0.1", 14550)),
        ("udpin:localhost:14551", ConnectionSpec("udpin", "127.0.0.1", 14551)),
        ("udpout:127.0.0.2:14552", ConnectionSpec("udpout", "127.0.0.2", 14552)),
    ],
)
def test_connection_strings_parse(text: str, spec: ConnectionSpec) -> None:
    """The fleet file's connection strings map to a kind, a loopback host and a port."""
    assert parse_connection(text) == spec


@pytest.mark.parametrize(
    "text", ["tcp:0.0.0.0:5760", "udpin:192.168.1.5:14550", "tcp:example.com:1", "serial:/dev/x"]
)
def test_non_loopback_or_malformed_connections_are_refused(text: str) -> None:
    """Anything but a loopback address is refused with a typed error."""
    with pytest.raises(TransportError):
        parse_connection(text)


class _Gcs(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.inbox: asyncio.Queue[Any] = asyncio.Queue()

    def datagram_received(self, data: bytes, addr: Any) -> None:
        for msg in self.mav.parse_buffer(data) or []:
            self.inbox.put_nowait(msg)


async def test_udpin_replies_to_the_last_sender() -> None:
    """A udpin vehicle starts streaming to whoever sent it a packet, and answers commands."""
    cfg = fleet_config()
    async with MockFleet(cfg, speedup=5, connections={"uav1": "udpin:127.0.0.1:0"}) as fleet:
        loop = asyncio.get_running_loop()
        transport, gcs = await loop.create_datagram_endpoint(
            _Gcs, remote_addr=fleet.address("uav1")
        )
        try:
            hb = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
            transport.sendto(hb.pack(gcs.mav))
            cmd = mavlink.MAVLink_command_long_message(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
            transport.sendto(cmd.pack(gcs.mav))
            async with asyncio.timeout(10):
                types: set[str] = set()
                while not {"HEARTBEAT", "COMMAND_ACK", "AUTOPILOT_VERSION"} <= types:
                    types.add((await gcs.inbox.get()).get_type())
        finally:
            transport.close()
