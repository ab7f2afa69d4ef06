"""MavlinkLink against the mock fleet and scripted vehicles over real loopback sockets."""

from __future__ import annotations

import asyncio
import itertools
import random
import socket
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

import gcs_bridge.mavlink as mavlink_layer
from gcs_bridge.mavlink import (
    ARDUCOPTER,
    ARDUPLANE,
    ARDUROVER,
    PX4,
    UNKNOWN,
    ConnectionSpec,
    ConnectionStringError,
    HeartbeatTimeout,
    LinkEventKind,
    LinkLost,
    LinkState,
    MavlinkCodec,
    MavlinkLink,
    autopilot_for,
    parse_connection,
)
from gcs_bridge.mavlink.link import Backoff
from gcs_bridge.mavlink.transport import TransportUnavailable, open_transport
from sitl_mock import FaultConfig, MockFleet
from tests.gcs_bridge.mavlink.helpers import FakeVehicle, fake_vehicle, first_message
from vehicle_models import connection
from vehicle_models.fleet import FleetConfig

pytestmark = pytest.mark.timeout(30)

M = mavlink
BOOT_TEXT = b"Init ArduCopter V4.5.0 (deadbeef)\r\nFree RAM: 131072\r\nWaiting for connection\r\n"


async def first_event(link: MavlinkLink, kind: LinkEventKind) -> float:
    async for event in link.events():
        if event.kind is kind:
            return event.at
    raise AssertionError("link closed before the event")


# Connection strings -----------------------------------------------------------------


def test_the_grammar_is_the_fleet_files() -> None:
    """gcs_bridge.mavlink re-exports the one connection grammar; it does not define its own."""
    assert mavlink_layer.parse_connection is connection.parse_connection
    assert mavlink_layer.ConnectionSpec is connection.ConnectionSpec
    assert mavlink_layer.ConnectionStringError is connection.ConnectionStringError


@pytest.mark.parametrize(
    ("text", "spec"),
    [
        ("tcp:127.0.0.1:5760", ConnectionSpec("tcp", "127.0.0.1", 5760)),
        ("udp:127.0.0.1:14550", ConnectionSpec("udpout", "127.0.0.1", 14550)),
        ("udpin:127.0.0.1:0", ConnectionSpec("udpin", "127.0.0.1", 0)),
        ("udpin:[::1]:14550", ConnectionSpec("udpin", "::1", 14550)),
        ("serial:/dev/ttyUSB0:57600", ConnectionSpec("serial", "/dev/ttyUSB0", 57600)),
    ],
)
def test_a_link_takes_the_fleet_files_strings(text: str, spec: ConnectionSpec) -> None:
    """A link parses its connection with the grammar; udpin may ask for a free port."""
    assert MavlinkLink(text).spec == spec


@pytest.mark.parametrize(
    "text",
    ["", "tcp", "tcp:127.0.0.1", "ftp:host:1", "tcp:h:port", "tcp:h:0", "udpout:h:0", "udp:h:0"],
)
def test_bad_connection_strings_raise_one_clear_error(text: str) -> None:
    """A bad connection string, or port 0 where the ground station must connect or send, is a
    ConnectionStringError naming it, at construction."""
    with pytest.raises(ConnectionStringError, match="connection"):
        MavlinkLink(text)


async def test_serial_without_pyserial_is_a_clear_error() -> None:
    """serial: needs pyserial; without it, opening says so instead of failing obscurely."""
    try:
        import serial  # noqa: F401
    except ImportError:
        with pytest.raises(TransportUnavailable, match="pyserial"):
            await open_transport(parse_connection("serial:/dev/null:57600"))
    else:
        pytest.skip("pyserial is installed")


# Flavours ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("autopilot", "mav_type", "flavour"),
    [(3, 2, ARDUCOPTER), (3, 13, ARDUCOPTER), (3, 10, ARDUROVER), (12, 2, PX4), (0, 2, UNKNOWN)],
)
def test_flavour_is_keyed_by_heartbeat_autopilot_and_type(
    autopilot: int, mav_type: int, flavour: Any
) -> None:
    """HEARTBEAT (autopilot, type) chooses the flavour, with Unknown as the fallback."""
    assert autopilot_for(autopilot, mav_type) is flavour


def test_flavours_know_home_and_modes() -> None:
    """ArduPilot keeps home at item 0 and numbers modes its own way; PX4 packs main/sub modes."""
    assert ARDUCOPTER.home_is_item_0 and ARDUROVER.home_is_item_0 and not PX4.home_is_item_0
    assert ARDUCOPTER.custom_mode("guided") == 4 and ARDUROVER.custom_mode("GUIDED") == 15
    assert ARDUCOPTER.custom_mode("HOLD") == 5  # Copter holds in LOITER
    assert ARDUROVER.custom_mode("LAND") is None
    assert PX4.set_mode_params("AUTO") == (1.0, 4.0, 4.0)
    assert PX4.mode_name((4 << 16) | (4 << 24)) == "AUTO.MISSION"
    assert ARDUCOPTER.mode_name(99) == "MODE(99)"


def test_ardupilot_mode_numbers_agree_with_mavutil() -> None:
    """The ArduPilot flavours' modes (from ardupilotmega.xml) have mavutil's numbers and names."""
    from pymavlink import mavutil  # here: importing mavutil sets process-wide dialect state

    tables = [
        (ARDUCOPTER, mavutil.mode_mapping_acm),
        (ARDUROVER, mavutil.mode_mapping_rover),
        (ARDUPLANE, mavutil.mode_mapping_apm),
    ]
    for flavour, table in tables:
        assert {table[number]: number for number in flavour.modes.values()} == dict(flavour.modes)


# Against the mock -----------------------------------------------------------------------


async def test_copter_heartbeat_flavour_and_rates(mavlink_fleet: FleetConfig) -> None:
    """Over TCP a copter is ArduCopter, the link ACTIVE, and the requested rates are applied."""
    async with MockFleet(mavlink_fleet, speedup=20, base_port=0) as fleet:
        rates = {"GLOBAL_POSITION_INT": 5.0, "BATTERY_STATUS": 0.5}
        async with MavlinkLink(fleet.connection("uav1"), 1, rates_hz=rates) as link:
            hb = await link.wait_heartbeat(timeout=5)
            assert link.flavour is ARDUCOPTER and link.state is LinkState.ACTIVE
            assert hb.mav_type == M.MAV_TYPE_QUADROTOR and not hb.armed
            scheduler = fleet.endpoints["uav1"].scheduler
            want = {M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.2, M.MAVLINK_MSG_ID_BATTERY_STATUS: 2.0}
            await fleet.wait_until(
                lambda w: all(scheduler.intervals.get(k) == v for k, v in want.items()), timeout=5
            )


async def test_rover_over_udp_is_arduprover(mavlink_fleet: FleetConfig) -> None:
    """A rover listening on UDP is reached with udp:HOST:PORT and detected as ArduRover."""
    conns = {"ugv1": "udpout:127.0.0.1:0"}
    async with MockFleet(mavlink_fleet, speedup=20, base_port=0, connections=conns) as fleet:
        host, port = fleet.address("ugv1")
        async with MavlinkLink(f"udp:{host}:{port}", fleet.system_id("ugv1")) as link:
            await link.wait_heartbeat(timeout=5)
            assert link.flavour is ARDUROVER
            msg = await first_message(link.messages(), "GLOBAL_POSITION_INT")
            assert msg.get_srcSystem() == 3


async def test_udpin_link_hears_a_vehicle_sending_to_it(mavlink_fleet: FleetConfig) -> None:
    """A udpin link binds first; a vehicle sending to that port is heard and answered."""
    async with MavlinkLink("udpin:127.0.0.1:0", 3) as link:
        address = link.local_address
        assert address is not None
        conns = {"ugv1": f"udpin:127.0.0.1:{address[1]}"}
        async with MockFleet(mavlink_fleet, speedup=20, base_port=0, connections=conns) as fleet:
            await link.wait_heartbeat(timeout=5)
            assert link.flavour is ARDUROVER
            endpoint = fleet.endpoints["ugv1"]
            await fleet.wait_until(lambda w: endpoint.received > 0, timeout=5)


def _has_ipv6_loopback() -> bool:
    try:
        with socket.socket(socket.AF_INET6) as s:
            s.bind(("::1", 0))
    except OSError:
        return False
    return True


@pytest.mark.skipif(not _has_ipv6_loopback(), reason="this machine has no IPv6 loopback")
async def test_ipv6_loopback_in_brackets(mavlink_fleet: FleetConfig) -> None:
    """tcp:[::1]:PORT: the mock serves IPv6 loopback, and the string it gives the GCS works."""
    conns = {"uav1": "tcp:[::1]:0"}
    async with MockFleet(mavlink_fleet, speedup=20, base_port=0, connections=conns) as fleet:
        conn = fleet.connection("uav1")
        assert conn.startswith("tcp:[::1]:")
        async with MavlinkLink(conn, 1) as link:
            await link.wait_heartbeat(timeout=5)
            assert link.flavour is ARDUCOPTER


async def test_messages_are_filtered_by_system_id() -> None:
    """Only the target system's messages come through; other systems' are dropped."""
    async with fake_vehicle(system_id=2) as fake:
        fake.prefix = fake.heartbeat(system_id=7) * 3
        async with MavlinkLink(fake.connection, 1, heartbeat_timeout=1.0) as link:
            with pytest.raises(HeartbeatTimeout):
                await link.wait_heartbeat(timeout=0.5)
        async with MavlinkLink(fake.connection, 2) as link:
            await link.wait_heartbeat(timeout=2)
            fake.send_raw(fake.heartbeat(system_id=1) + fake.heartbeat(system_id=7))
            seen = []
            async with asyncio.timeout(5):
                async for msg in link.messages():
                    seen.append(msg.get_srcSystem())
                    if len(seen) == 5:
                        break
            assert set(seen) == {2}


async def test_boot_text_and_garbage_before_mavlink_are_skipped() -> None:
    """Text (and stray start markers) before MAVLink are skipped; the next heartbeat decodes."""
    garbage = BOOT_TEXT + b"\xfe\xfd\x00 noise \xfe\xff\xfd\x09\x00\x00"
    async with (
        fake_vehicle(prefix=garbage, heartbeat_s=None) as fake,
        MavlinkLink(fake.connection, 1) as link,
    ):
        # One heartbeat only: it must decode at once, not after a false frame's length.
        waiter = asyncio.create_task(link.wait_heartbeat(timeout=2))
        await fake.connected.wait()
        fake.send_raw(fake.heartbeat())
        await waiter
        assert link.flavour is ARDUCOPTER
        assert link.codec.skipped_bytes >= len(BOOT_TEXT)


async def test_garbage_before_a_proxied_mock_is_skipped(mavlink_fleet: FleetConfig) -> None:
    """A TCP proxy that prints boot text, then forwards the mock, gives a working link."""
    async with MockFleet(mavlink_fleet, speedup=20, base_port=0) as fleet:
        host, port = fleet.address("uav1")

        async def pipe(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            while data := await reader.read(65536):
                writer.write(data)

        async def client(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            writer.write(BOOT_TEXT * 3)
            up_r, up_w = await asyncio.open_connection(host, port)
            async with asyncio.TaskGroup() as tg:
                tg.create_task(pipe(reader, up_w))
                tg.create_task(pipe(up_r, writer))

        server = await asyncio.start_server(client, "127.0.0.1", 0)
        proxy_port = server.sockets[0].getsockname()[1]
        try:
            async with MavlinkLink(f"tcp:127.0.0.1:{proxy_port}", 1) as link:
                await link.wait_heartbeat(timeout=5)
                assert link.flavour is ARDUCOPTER
                assert link.codec.skipped_bytes >= 3 * len(BOOT_TEXT)
        finally:
            server.close()


async def test_malformed_packet_is_logged_and_survived() -> None:
    """A heartbeat with a broken CRC is dropped; the link keeps decoding what follows."""
    async with fake_vehicle(heartbeat_s=None) as fake:
        bad = bytearray(fake.heartbeat())
        bad[-1] ^= 0xFF
        fake.prefix = bytes(bad) * 2 + fake.heartbeat()
        async with MavlinkLink(fake.connection, 1) as link:
            await link.wait_heartbeat(timeout=2)
            assert link.codec.bad_frames >= 2
            assert link.heartbeats == 1


async def test_link_cut_is_lost_then_restored(mavlink_fleet: FleetConfig) -> None:
    """A cut is LOST `heartbeat_timeout` after the last heartbeat, pending replies fail with
    LinkLost, and the link is RESTORED (over a fresh TCP connection) when the cut ends."""
    speedup, timeout = 20.0, 2.0
    async with (
        MockFleet(mavlink_fleet, speedup=speedup, base_port=0) as fleet,
        MavlinkLink(fleet.connection("uav1"), 1, heartbeat_timeout=timeout) as link,
    ):
        await link.wait_heartbeat(timeout=5)
        t = fleet.world.t
        # Cut from 0.5 s to 0.5 + 2 * timeout wall seconds from now, in simulated seconds.
        cut = (t + 0.5 * speedup, t + (0.5 + 2 * timeout) * speedup)
        fleet.set_faults("uav1", FaultConfig(link_cut=cut))
        lost = asyncio.create_task(first_event(link, LinkEventKind.LOST))
        restored = asyncio.create_task(first_event(link, LinkEventKind.RESTORED))
        with link.replies({M.MAVLINK_MSG_ID_MISSION_ACK}) as pending, pytest.raises(LinkLost):
            await pending.get(timeout=10)
        lost_at = await lost
        assert link.state in (LinkState.LOST, LinkState.ACTIVE)
        assert link.last_heartbeat_at is not None
        silence = lost_at - link.last_heartbeat_at
        assert timeout <= silence < timeout + 0.5
        await asyncio.wait_for(restored, timeout=3 * timeout)
        assert link.state is LinkState.ACTIVE
        assert link.connections >= 2  # the silent TCP socket was re-opened


async def test_link_connects_once_the_vehicle_comes_up() -> None:
    """With nothing listening yet, the link retries with backoff and connects when it can."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    backoff = Backoff(initial_s=0.05, max_s=0.2)
    async with MavlinkLink(f"tcp:127.0.0.1:{port}", 1, backoff=backoff, seed=1) as link:
        assert link.state is LinkState.CONNECTING and link.local_address is None
        fake = FakeVehicle()
        await fake.start(port)
        try:
            await link.wait_heartbeat(timeout=3)
        finally:
            await fake.close()
        assert link.connections == 1


def test_backoff_grows_jittered_and_capped() -> None:
    """Delays double up to the cap, each reduced by at most the jitter fraction."""
    b = Backoff(initial_s=1.0, max_s=8.0, factor=2.0, jitter=0.5)
    rng = random.Random(0)
    for attempt, base in enumerate([1, 2, 4, 8, 8, 8]):
        d = b.delay(attempt, rng)
        assert base * 0.5 <= d <= base


# The codec's framing ---------------------------------------------------------------------


MAX_FRAME = 280  # a signed MAVLink 2 frame with a 255-byte payload


def _packets(n: int) -> list[bytes]:
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    out = []
    for i in range(n):
        msg = (
            M.MAVLink_heartbeat_message(2, 3, 0, i, 3, 3)
            if i % 2 == 0
            else M.MAVLink_global_position_int_message(i, 395000000, -767000000, 0, 0, 0, 0, 0, 0)
        )
        out.append(bytes(msg.pack(mav)))
    return out


@settings(max_examples=200, deadline=None)
@given(
    garbage=st.binary(max_size=300),
    n=st.integers(min_value=1, max_value=5),
    cuts=st.lists(st.integers(min_value=0, max_value=500), max_size=6),
)
def test_codec_decodes_every_packet_after_any_garbage(
    garbage: bytes, n: int, cuts: list[int]
) -> None:
    """Whatever bytes come first, and however the stream is chunked, the packets after them
    all decode, in order, once the longest frame's worth of bytes has followed them.

    A stray start marker in the garbage can announce a frame longer than what has come yet;
    like any streaming MAVLink parser, the codec waits for its CRC before it resynchronises,
    so the packets behind it decode when at most `MAX_FRAME` more bytes have arrived (at
    1 Hz heartbeats, within a few packets).
    """
    packets = _packets(n)
    trailer = b"".join(_packets(2 * (MAX_FRAME // 21 + 1)))  # 21-byte heartbeats and more
    stream = garbage + b"".join(packets) + trailer
    codec = MavlinkCodec()
    out = []
    bounds = sorted({c % (len(stream) + 1) for c in cuts} | {0, len(stream)})
    for a, b in itertools.pairwise(bounds):
        out.extend(codec.feed(stream[a:b]))
    decoded = [bytes(m.get_msgbuf()) for m in out]
    start = len(decoded) - n - len(_packets(2 * (MAX_FRAME // 21 + 1)))
    assert start >= 0 and decoded[start : start + n] == packets
