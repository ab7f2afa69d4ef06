"""tlogs: what a link records reads back with pymavlink, both directions, timestamped."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_bridge.mavlink import MavlinkLink, TlogWriter
from sitl_mock import MockFleet
from tests.gcs_bridge.mavlink.helpers import first_message
from vehicle_models.fleet import FleetConfig

pytestmark = pytest.mark.timeout(30)

M = mavlink


def read_tlog(path: Path) -> list[mavlink.MAVLink_message]:
    log = mavutil.mavlink_connection(str(path))
    try:
        out = []
        while (msg := log.recv_msg()) is not None:
            out.append(msg)
        return out
    finally:
        log.close()


def test_writer_stamps_packets_with_the_injected_clock(tmp_path: Path) -> None:
    """Each packet is preceded by its big-endian microsecond UNIX time; pymavlink reads both."""
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    times = iter([1_700_000_000.25, 1_700_000_001.5])
    path = tmp_path / "t.tlog"
    with TlogWriter(path, clock=lambda: next(times)) as tlog:
        tlog.write(bytes(M.MAVLink_heartbeat_message(2, 3, 0, 0, 3, 3).pack(mav)))
        tlog.write(bytes(M.MAVLink_system_time_message(5, 6).pack(mav)))
    assert path.read_bytes()[:8] == int(1_700_000_000.25 * 1e6).to_bytes(8, "big")
    msgs = read_tlog(path)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "SYSTEM_TIME"]
    assert [m._timestamp for m in msgs] == pytest.approx([1_700_000_000.25, 1_700_000_001.5])


async def test_link_records_both_directions(tmp_path: Path, mavlink_fleet: FleetConfig) -> None:
    """A link's tlog holds the vehicle's packets and ours, in time order, inside the run."""
    path = tmp_path / "records" / "uav1.tlog"
    began = time.time()
    async with (
        MockFleet(mavlink_fleet, speedup=20, base_port=0) as fleet,
        MavlinkLink(fleet.connection("uav1"), 1, tlog=path) as link,
    ):
        await link.wait_heartbeat(5)
        await first_message(link.messages(), "BATTERY_STATUS")
    ended = time.time()
    msgs = read_tlog(path)
    sources = {m.get_srcSystem() for m in msgs}
    assert sources == {1, 255}
    ours = [m for m in msgs if m.get_srcSystem() == 255]
    assert {m.get_type() for m in ours} >= {"HEARTBEAT", "COMMAND_LONG"}  # + rate requests
    theirs = {m.get_type() for m in msgs if m.get_srcSystem() == 1}
    assert {"HEARTBEAT", "BATTERY_STATUS"} <= theirs
    stamps = [m._timestamp for m in msgs]
    assert stamps == sorted(stamps) and began - 1 <= stamps[0] and stamps[-1] <= ended + 1
