"""The bridge's `Vehicle` against a real ArduCopter 4.5.7 SITL: what the mock must match.

One copter on instance 13 (tcp:5890, SERIAL1 5892), started by the fixture and
talked to at once, before its EKF has a position: the first arm is refused with
ArduPilot's reason, a retried one goes through once it is ready. Then the same
checks as against the mock: mission verification, parameters and the pre-flight
report, the battery reset, a mode change the bridge did not make, and (slow) a
landing at a point 300 m away.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import pytest_asyncio
from pymavlink.dialects.v20 import ardupilotmega as M

from gcs_bridge.mavlink import (
    Backoff,
    CommandRejected,
    LandedState,
    Level,
    MavResult,
    MissionFacts,
    ModeChange,
    Vehicle,
    has_location,
    open_vehicle,
)
from gcs_bridge.sitl.spec import PARAMS_FILE, plan_instances
from tests.gcs_bridge.mavlink.helpers import (
    CHANGE_SPEED,
    DELAY,
    LAND,
    LOITER,
    TAKEOFF,
    WAYPOINT,
    regression_mission,
    upload_and_listen,
)
from tests.gcs_bridge.sitl.conftest import SPEEDUP, mav_client, recv, trimmed_fleet
from vehicle_models.fleet import FleetConfig

pytestmark = [pytest.mark.asyncio(loop_scope="module"), pytest.mark.timeout(120)]

PORT = 5890  # instance 13
PROBE_PORT = PORT + 2  # SERIAL1
COPTER_LOITER = 5


@dataclass
class Copter:
    fleet: FleetConfig
    uav: Vehicle
    early: CommandRejected | None  # the arm sent right after boot
    attempts: int  # sends of the arm retried until it was accepted
    armed_after_s: float  # wall seconds from the first HEARTBEAT to that arm


@pytest_asyncio.fixture(scope="module", loop_scope="module")
async def copter(
    ardupilot: Path, tmp_path_factory: pytest.TempPathFactory
) -> AsyncIterator[Copter]:
    """uav1 of the SITL fleet file at speedup 8, armed at once, then again until it takes."""
    fleet = trimmed_fleet({"uav1": PORT})
    spec = plan_instances(fleet)[0]
    folder = tmp_path_factory.mktemp("sitl-copter")
    (folder / PARAMS_FILE).write_text(spec.params_text(), encoding="utf-8")
    with (folder / "sitl.log").open("wb") as log:
        proc = await asyncio.create_subprocess_exec(
            *spec.argv(ardupilot, speedup=SPEEDUP, frame="quad"),
            cwd=folder,
            stdin=asyncio.subprocess.DEVNULL,
            stdout=log,
            stderr=asyncio.subprocess.STDOUT,
        )
    try:
        async with open_vehicle(fleet, "uav1", heartbeat_timeout=5.0) as uav:
            await uav.link.wait_heartbeat(30)
            t0 = time.monotonic()
            await uav.set_mode("GUIDED")
            early = None
            try:
                await uav.arm(attempts=1)
            except CommandRejected as exc:
                early = exc
            count = _ArmCounter(uav)
            await uav.arm(attempts=12, backoff=Backoff(initial_s=0.5, max_s=2.0))
            armed_after = time.monotonic() - t0
            count.stop()
            await uav.disarm()
            # ArduCopter may take that arm in STABILIZE (it returns to FLTMODE1 when RC input
            # appears after boot); the other tests want its position estimate.
            await uav.wait_for(lambda t: t.ekf_flags == 0x33F and bool(t.prearm_ok), timeout=60)
            yield Copter(fleet, uav, early, count.n, armed_after)
    finally:
        with contextlib.suppress(ProcessLookupError):
            proc.terminate()
        try:
            async with asyncio.timeout(10):
                await proc.wait()
        except TimeoutError:
            proc.kill()
            await proc.wait()


class _ArmCounter:
    """Counts the COMMAND_ACKs of arming while it runs (one per attempt that was answered)."""

    def __init__(self, uav: Vehicle) -> None:
        self.n = 0
        self._task = asyncio.create_task(self._count(uav))

    async def _count(self, uav: Vehicle) -> None:
        async for msg in uav.link.messages():
            if msg.get_msgId() == M.MAVLINK_MSG_ID_COMMAND_ACK and (
                msg.command == M.MAV_CMD_COMPONENT_ARM_DISARM
            ):
                self.n += 1

    def stop(self) -> None:
        self._task.cancel()


async def test_arming_right_after_boot_is_refused_with_ardupilots_reason(copter: Copter) -> None:
    """Before the EKF has a position ArduCopter refuses, and the error says what it said."""
    err = copter.early
    assert err is not None and err.result == MavResult.FAILED
    assert err.reason is not None and err.reason.startswith("Arm: "), err.reason
    assert str(err).startswith("MAV_CMD_COMPONENT_ARM_DISARM rejected: MAV_RESULT_FAILED (Arm: ")


async def test_a_refused_arm_is_asked_again_until_accepted(copter: Copter) -> None:
    """The retried arm was refused at least once more, then accepted: no exit on a "no"."""
    assert copter.attempts >= 2 and copter.armed_after_s < 30.0


async def test_the_regression_mission_verifies(copter: Copter) -> None:
    """Upload verifies; DO_CHANGE_SPEED and NAV_DELAY come back in frame 0 with float32
    params; the autopilot warns of nothing (MISSION_ITEM_INT answered its MISSION_REQUEST)."""
    uav = copter.uav
    here = await uav.wait_for(lambda t: t.lat is not None, timeout=10)
    assert here.lat is not None and here.lon is not None
    stored, wire, texts = await upload_and_listen(uav, regression_mission(here.lat, here.lon))
    assert [i.command for i in stored] == [TAKEOFF, CHANGE_SPEED, WAYPOINT, DELAY, LOITER, LAND]
    assert [wire[seq].frame for seq in (2, 4)] == [0, 0]  # seq 0 is home
    assert all(wire[seq].x == 0 for seq in (2, 4))
    assert stored[1].p2 == pytest.approx(15.95199966, abs=1e-7) and stored[1].p2 != 15.952
    assert [i.frame for i in stored if has_location(i.command)] == [6] * 4
    assert not [t for t in texts if t.is_warning], texts


async def test_parameters_and_the_preflight_report(copter: Copter) -> None:
    """The generated BATT_CAPACITY agrees with battery_j at SITL's 12.6 V; no battery
    failsafe is a WARN; the copter is ready; an unknown parameter is reported missing."""
    uav = copter.uav
    got = await uav.read_params(["BATT_CAPACITY", "NO_SUCH_PARAM"], timeout=0.5)
    assert got.values == {"BATT_CAPACITY": 6343.0} and got.missing == ("NO_SUCH_PARAM",)
    report = await uav.preflight(MissionFacts.from_fleet(copter.fleet, "uav1"))
    assert report.topic("battery capacity").level is Level.OK, report
    failsafe = report.topic("battery failsafe")
    assert failsafe.level is Level.WARN and "a copter at 0 % keeps flying" in failsafe.text
    assert [report.topic(t).level for t in ("gps", "ekf", "prearm")] == [Level.OK] * 3, report
    assert report.topic("speed").level is Level.OK and report.ok


async def test_battery_reset_is_confirmed_by_battery_status(copter: Copter) -> None:
    """MAV_CMD_BATTERY_RESET to 60 %: BATTERY_STATUS shows 60 % (±1) and energy_consumed
    40 % of the pack; then back to full."""
    uav = copter.uav
    shown = await uav.set_battery_remaining(60.0)
    assert shown.battery.remaining_pct is not None
    assert abs(shown.battery.remaining_pct - 60.0) <= 1.0
    assert shown.battery.energy_j == pytest.approx(0.6 * 287_700, rel=0.01)
    await uav.set_battery_remaining(100.0)


async def test_a_mode_set_by_another_ground_station_is_not_requested(copter: Copter) -> None:
    """GUIDED from the bridge is requested; LOITER set through SERIAL1 by someone else is not."""
    uav = copter.uav
    await uav.set_mode("GUIDED")
    await uav.wait_for(lambda t: t.mode == "GUIDED", timeout=10)
    changes: list[ModeChange] = []

    async def watch() -> None:
        async for change in uav.mode_changes():
            changes.append(change)
            return

    watcher = asyncio.create_task(watch())
    await asyncio.sleep(0)

    def other_gcs() -> None:
        conn = mav_client(f"tcp:127.0.0.1:{PROBE_PORT}")
        try:
            recv(conn, "HEARTBEAT", 1)
            conn.mav.command_long_send(
                1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, COPTER_LOITER, 0, 0, 0, 0, 0
            )
            recv(conn, "COMMAND_ACK", 1)
        finally:
            conn.close()

    await asyncio.to_thread(other_gcs)
    await asyncio.wait_for(watcher, 10)
    assert [(c.old, c.new, c.requested) for c in changes] == [("GUIDED", "LOITER", False)]


async def test_land_at_a_point_300_m_away_lands_there(copter: Copter) -> None:
    """From a 30 m hover, land_at a point 300 m away: ArduCopter lands within 3 m of it
    (NAV_LAND alone would land where it hovers)."""
    uav = copter.uav
    await uav.set_mode("GUIDED")
    await uav.arm(attempts=5)
    await uav.takeoff(30.0)
    start = await uav.wait_for(lambda t: (t.relative_alt or 0.0) > 29.0, timeout=30)
    assert start.lat is not None and start.lon is not None
    north = 300.0 / 6_371_008.8  # radians
    lat, lon = start.lat + math.degrees(north), start.lon
    t0 = time.monotonic()
    await uav.land_at(lat, lon, arrive_timeout=60)
    done = await uav.wait_for(
        lambda t: not t.armed and t.landed_state is LandedState.ON_GROUND, timeout=60
    )
    assert done.lat is not None and done.lon is not None
    dy = math.radians(done.lat - lat) * 6_371_008.8
    dx = math.radians(done.lon - lon) * 6_371_008.8 * math.cos(math.radians(lat))
    print(f"land_at 300 m: landed {math.hypot(dx, dy):.2f} m from the point, "
          f"{time.monotonic() - t0:.1f} s wall at speedup {SPEEDUP:g}")  # fmt: skip
    assert math.hypot(dx, dy) < 3.0 and done.mode == "LAND"
