"""The `sitl-mock` console script as a subprocess: serving, bad fleet files, SIGINT."""

from __future__ import annotations

import asyncio
import re
import shutil
import signal
import socket
import sys
from pathlib import Path

import pytest
import yaml
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.paths import ROOT
from tests.sitl_mock.helpers import GCS_COMPID, GCS_SYSID, mav_client

pytestmark = pytest.mark.timeout(60)

FLEET = ROOT / "configs" / "fleet.yaml"


def command() -> list[str]:
    script = shutil.which("sitl-mock")
    return [script] if script else [sys.executable, "-m", "sitl_mock.cli"]


def free_base_port() -> int:
    """A base port whose +0, +10, +20 are all free right now."""
    for _ in range(50):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            base = s.getsockname()[1]
        if base > 65000:
            continue
        ok = True
        for off in (0, 10, 20):
            with socket.socket() as s:
                try:
                    s.bind(("127.0.0.1", base + off))
                except OSError:
                    ok = False
        if ok:
            return base
    raise RuntimeError("no free port range")


async def start(*args: str) -> asyncio.subprocess.Process:
    return await asyncio.create_subprocess_exec(
        *command(), *args, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE
    )


async def test_serves_the_fleet_with_sysids_and_types_then_stops_on_sigint() -> None:
    """Each vehicle answers on its port with its sysid and type; SIGINT exits cleanly (0)."""
    proc = await start("--fleet", str(FLEET), "--speedup", "5", "--base-port", "0")
    assert proc.stdout is not None
    try:
        ports: dict[str, tuple[int, int, str]] = {}
        async with asyncio.timeout(20):
            while len(ports) < 3:
                line = (await proc.stdout.readline()).decode()
                assert line, "sitl-mock exited early"
                m = re.match(r"sitl-mock: (\w+) sysid (\d+) \((\w+)\) on tcp:127.0.0.1:(\d+)", line)
                if m:
                    ports[m[1]] = (int(m[2]), int(m[4]), m[3])
        assert {k: v[0] for k, v in ports.items()} == {"uav1": 1, "uav2": 2, "ugv1": 3}
        expected_type = {"uav1": mavlink.MAV_TYPE_QUADROTOR, "ugv1": mavlink.MAV_TYPE_GROUND_ROVER}
        for vid, mav_type in expected_type.items():
            sysid, port, _ = ports[vid]
            async with mav_client(("127.0.0.1", port)) as c:
                hb = await c.expect("HEARTBEAT")
            assert (hb.get_srcSystem(), hb.type) == (sysid, mav_type)
            assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    finally:
        if proc.returncode is None:
            proc.send_signal(signal.SIGINT)
        async with asyncio.timeout(15):
            _out, err = await proc.communicate()
    assert proc.returncode == 0, err.decode()
    assert b"Traceback" not in err


async def test_base_port_places_vehicles_ten_apart() -> None:
    """--base-port B serves vehicle i on B + 10 i, like SITL instances."""
    base = free_base_port()
    proc = await start("--fleet", str(FLEET), "--base-port", str(base))
    assert proc.stdout is not None
    try:
        async with asyncio.timeout(20):
            text = ""
            while "serving" not in text:
                line = (await proc.stdout.readline()).decode()
                assert line, "sitl-mock exited early"
                text += line
        assert f"tcp:127.0.0.1:{base + 20}" in text
        async with mav_client(("127.0.0.1", base + 10)) as c:
            assert (await c.expect("HEARTBEAT")).get_srcSystem() == 2
    finally:
        proc.send_signal(signal.SIGINT)
        async with asyncio.timeout(15):
            await proc.communicate()
    assert proc.returncode == 0


@pytest.mark.parametrize(
    ("mutate", "needle"),
    [
        (lambda d: d["vehicles"][0].update(battery_j=-1), "vehicles.0.battery_j"),
        (lambda d: d["vehicles"][0].update(connection="tcp:10.1.2.3:5760"), "loopback"),
    ],
)
async def test_bad_fleet_file_prints_one_line_and_exits_2(
    tmp_path: Path, mutate: object, needle: str
) -> None:
    """A broken fleet file (or a non-loopback connection) is one line on stderr, exit code 2."""
    doc = yaml.safe_load(FLEET.read_text())
    assert callable(mutate)
    mutate(doc)
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(doc))
    proc = await start("--fleet", str(bad))
    async with asyncio.timeout(20):
        _out, err = await proc.communicate()
    assert proc.returncode == 2
    lines = err.decode().strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], lines


async def test_help_documents_the_options() -> None:
    """--help lists the fleet, speed, seed and fault options."""
    proc = await start("--help")
    async with asyncio.timeout(20):
        out, _ = await proc.communicate()
    text = out.decode()
    assert proc.returncode == 0
    for option in ("--fleet", "--speedup", "--seed", "--loss", "--latency-ms", "--reject-uploads"):
        assert option in text


async def test_help_states_the_connection_rule() -> None:
    """--help says a connection is the GCS's view and what the vehicle does for each prefix."""
    proc = await start("--help")
    async with asyncio.timeout(20):
        out, _ = await proc.communicate()
    text = " ".join(out.decode().split())
    assert "ground station's side" in text
    for rule in (
        "tcp:HOST:PORT the GCS connects there -> the vehicle serves TCP there",
        "udpin:HOST:PORT the GCS listens there -> the vehicle sends there",
        "udpout:HOST:PORT the GCS sends there -> the vehicle listens there",
        "udp:HOST:PORT same as udpout",
    ):
        assert rule in text


class _ListeningGcs(asyncio.DatagramProtocol):
    """A GCS bound to a UDP port (udpin), answering whoever sent the last datagram."""

    def __init__(self) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self.inbox: asyncio.Queue[tuple[mavlink.MAVLink_message, object]] = asyncio.Queue()

    def datagram_received(self, data: bytes, addr: object) -> None:
        for msg in self.mav.parse_buffer(data) or []:
            self.inbox.put_nowait((msg, addr))


async def test_a_udpin_vehicle_sends_to_the_listening_gcs(tmp_path: Path) -> None:
    """A fleet file's udpin:127.0.0.1:P makes the mock send to P, where the GCS listens."""
    loop = asyncio.get_running_loop()
    transport, gcs = await loop.create_datagram_endpoint(_ListeningGcs, local_addr=("127.0.0.1", 0))
    port = transport.get_extra_info("sockname")[1]
    doc = yaml.safe_load(FLEET.read_text())
    doc["vehicles"][0]["connection"] = f"udpin:127.0.0.1:{port}"
    fleet = tmp_path / "udpin.yaml"
    fleet.write_text(yaml.safe_dump(doc))
    proc = await start("--fleet", str(fleet), "--speedup", "5", "--base-port", "0")
    assert proc.stdout is not None
    try:
        async with asyncio.timeout(20):
            while "on udpin:" not in (line := (await proc.stdout.readline()).decode()):
                assert line, "sitl-mock exited early"
            assert line.strip().endswith(f"on udpin:127.0.0.1:{port}")
            while True:
                msg, sender = await gcs.inbox.get()
                if msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == 1:
                    break
            ping = mavlink.MAVLink_command_long_message(
                1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0
            )
            transport.sendto(ping.pack(gcs.mav), sender)  # reply to the heartbeat's sender
            while (await gcs.inbox.get())[0].get_type() != "COMMAND_ACK":
                pass
    finally:
        transport.close()
        if proc.returncode is None:
            proc.send_signal(signal.SIGINT)
        async with asyncio.timeout(15):
            await proc.communicate()
    assert proc.returncode == 0
