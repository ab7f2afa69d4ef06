"""SitlFleet against real ArduPilot SITL: ready, who it is, where it is, its parameters, its
clock, and no process left behind, also when start-up fails halfway."""

from __future__ import annotations

import asyncio
import math
import os
import signal
import socket
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import pytest_asyncio
from pymavlink.dialects.v20 import ardupilotmega as M

from gcs_bridge.sitl import SitlExited, SitlFleet, vehicle_params, wait_ready
from tests.gcs_bridge.sitl.conftest import (
    DEPOT_B,
    READY_TIMEOUT_S,
    SPEEDUP,
    alive,
    mav_client,
    read_param,
    recv,
    request_message,
    trimmed_fleet,
)
from vehicle_models.geo import LocalFrame

pytestmark = [pytest.mark.asyncio(loop_scope="module"), pytest.mark.timeout(120)]

PAIR_PORTS = {"uav1": 5860, "ugv1": 5870}  # instances 10 and 11
UAV_START_FRACTION = 0.8
EXPECTED = {  # vehicle -> (system id, HEARTBEAT type)
    "uav1": (1, M.MAV_TYPE_QUADROTOR),
    "ugv1": (3, M.MAV_TYPE_GROUND_ROVER),
}


@dataclass
class Started:
    sitl: SitlFleet
    ready_after_s: float


@pytest_asyncio.fixture(scope="module", loop_scope="module")
async def pair(ardupilot: Path, tmp_path_factory: pytest.TempPathFactory) -> AsyncIterator[Started]:
    """uav1 (starting at 80 %) and ugv1 of the SITL fleet file, at speedup 8."""
    fleet = trimmed_fleet(PAIR_PORTS, uav1={"initial_energy_j": UAV_START_FRACTION * 287_700})
    t0 = time.monotonic()
    async with SitlFleet(
        fleet,
        ardupilot,
        speedup=SPEEDUP,
        workdir=tmp_path_factory.mktemp("sitl-pair"),
        ready_timeout_s=READY_TIMEOUT_S,
    ) as sitl:
        yield Started(sitl, time.monotonic() - t0)


def instance(pair: Started, vehicle_id: str):
    return next(i for i in pair.sitl.instances if i.spec.vehicle_id == vehicle_id)


async def test_both_ready_within_the_bound(pair: Started):
    """Both instances are up within the ready timeout and still ready to arm afterwards."""
    assert pair.ready_after_s < READY_TIMEOUT_S
    assert [i.spec.vehicle_id for i in pair.sitl.instances] == ["uav1", "ugv1"]
    for inst in pair.sitl.instances:
        assert alive(inst.pid) and inst.log_path.exists()
        await wait_ready(inst.spec.probe_address, inst.spec.system_id, name="x", timeout_s=20)


@pytest.mark.parametrize("vehicle_id", ["uav1", "ugv1"])
async def test_serial0_heartbeat_names_the_vehicle(pair: Started, vehicle_id: str):
    """A pymavlink client on SERIAL0 sees ArduPilot heartbeats of the right sysid and type."""
    sysid, mav_type = EXPECTED[vehicle_id]

    def heartbeat():
        conn = mav_client(pair.sitl.connections[vehicle_id])
        try:
            return recv(conn, "HEARTBEAT", sysid)
        finally:
            conn.close()

    hb = await asyncio.to_thread(heartbeat)
    assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.type == mav_type


@pytest.mark.parametrize("vehicle_id", ["uav1", "ugv1"])
async def test_position_and_home_are_depot_b(pair: Started, vehicle_id: str):
    """GLOBAL_POSITION_INT and HOME_POSITION are within 5 m of depot B."""
    sysid = EXPECTED[vehicle_id][0]
    fleet = pair.sitl.fleet
    frame = LocalFrame(fleet.origin.lat, fleet.origin.lon, fleet.origin.alt)

    def fixes():
        conn = mav_client(pair.sitl.connections[vehicle_id])
        try:
            out = []
            for name, msg_id in (
                ("GLOBAL_POSITION_INT", M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT),
                ("HOME_POSITION", M.MAVLINK_MSG_ID_HOME_POSITION),
            ):
                request_message(conn, sysid, msg_id)
                msg = recv(conn, name, sysid)
                out.append(
                    (msg.latitude, msg.longitude) if name == "HOME_POSITION" else (msg.lat, msg.lon)
                )
            return out
        finally:
            conn.close()

    for lat_e7, lon_e7 in await asyncio.to_thread(fixes):
        x, y, _ = frame.to_local(lat_e7 / 1e7, lon_e7 / 1e7)
        assert math.dist((x, y), DEPOT_B) < 5.0


@pytest.mark.parametrize("vehicle_id", ["uav1", "ugv1"])
async def test_generated_parameters_read_back(pair: Started, vehicle_id: str):
    """BATT_CAPACITY (and every other generated parameter) reads back as generated."""
    sysid = EXPECTED[vehicle_id][0]
    wanted = vehicle_params(pair.sitl.fleet, pair.sitl.fleet.vehicle(vehicle_id))

    def params():
        conn = mav_client(pair.sitl.connections[vehicle_id])
        try:
            return {name: read_param(conn, sysid, name) for name in wanted}
        finally:
            conn.close()

    got = await asyncio.to_thread(params)
    assert got["BATT_CAPACITY"] == wanted["BATT_CAPACITY"]
    assert got == pytest.approx(wanted, rel=1e-6)  # PARAM_VALUE is float32


async def test_initial_energy_is_set(pair: Started):
    """uav1 starts at 80 %: BATTERY_STATUS says so, and energy_consumed is the other 20 %."""
    sysid = EXPECTED["uav1"][0]

    def battery():
        conn = mav_client(pair.sitl.connections["uav1"])
        try:
            request_message(conn, sysid, M.MAVLINK_MSG_ID_BATTERY_STATUS)
            return recv(conn, "BATTERY_STATUS", sysid)
        finally:
            conn.close()

    status = await asyncio.to_thread(battery)
    assert status.battery_remaining == 80
    consumed_hj = (1 - UAV_START_FRACTION) * 287_700 / 100
    assert status.energy_consumed == pytest.approx(consumed_hj, abs=2)


@pytest.mark.parametrize("vehicle_id", ["uav1", "ugv1"])
async def test_clock_runs_at_the_speedup(pair: Started, vehicle_id: str):
    """SYSTEM_TIME against the wall clock gives about the speedup (a load-dependent measure)."""
    rate = await pair.sitl.measure_speedup(vehicle_id, window_s=3.0)
    assert 0.5 * SPEEDUP < rate < 1.5 * SPEEDUP


async def test_exit_stops_every_instance(ardupilot: Path):
    """After the context no instance runs, and a temporary folder is gone."""
    fleet = trimmed_fleet({"ugv1": 5880})
    async with SitlFleet(
        fleet, ardupilot, speedup=SPEEDUP, ready_timeout_s=READY_TIMEOUT_S
    ) as sitl:
        pids = [i.pid for i in sitl.instances]
        base = sitl.base_dir
        assert base is not None and all(alive(p) for p in pids)
    assert not any(alive(p) for p in pids)
    assert not base.exists()


async def test_watch_reports_an_instance_that_dies(ardupilot: Path):
    """watch() raises SitlExited naming the instance whose process ended, with its code."""
    fleet = trimmed_fleet({"ugv1": 5880})
    async with SitlFleet(
        fleet, ardupilot, speedup=SPEEDUP, ready_timeout_s=READY_TIMEOUT_S
    ) as sitl:
        os.kill(sitl.instances[0].pid, signal.SIGKILL)
        with pytest.raises(SitlExited) as err:
            async with asyncio.timeout(20):
                await sitl.watch()
    assert err.value.vehicle_id == "ugv1" and err.value.returncode == -signal.SIGKILL


async def test_failed_start_leaves_no_process(ardupilot: Path, tmp_path: Path):
    """An instance that cannot bind its port: SitlExited with its log, the other one stopped."""
    fleet = trimmed_fleet({"uav1": 5890, "ugv1": 5900})
    sitl = SitlFleet(
        fleet, ardupilot, speedup=SPEEDUP, workdir=tmp_path, ready_timeout_s=READY_TIMEOUT_S
    )
    with socket.create_server(("0.0.0.0", 5900)), pytest.raises(SitlExited) as err:
        async with sitl:
            pytest.fail("started although ugv1's port was taken")
    assert err.value.vehicle_id == "ugv1" and "5900" in err.value.log_tail
    assert len(sitl.instances) == 2 and not any(alive(i.pid) for i in sitl.instances)
    assert all(i.log_path.exists() for i in sitl.instances)  # a given workdir is kept
