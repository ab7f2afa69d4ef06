"""TelemetryState: decoding rules on built messages, and energy against the mock's world."""

from __future__ import annotations

import asyncio
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_bridge.mavlink import ChargeState, LandedState, TelemetryState, open_vehicle
from sitl_mock import BatteryDrop, FaultConfig, MockFleet
from vehicle_models.fleet import FleetConfig
from vehicle_models.geo import LocalFrame

pytestmark = pytest.mark.timeout(30)

M = mavlink
FRAME = LocalFrame(39.5, -76.7, 0.0)
CAPACITY = 287_700.0


def decoded(msg: Any, system: int = 1) -> Any:
    """`msg` as the link delivers it: packed by a vehicle, decoded by a ground station."""
    data = msg.pack(M.MAVLink(None, srcSystem=system, srcComponent=1))
    return M.MAVLink(None, 255, 190).decode(bytearray(data))


def position(lat: float, lon: float, rel_alt_m: float = 10.0, hdg: int = 9000) -> Any:
    lat_e7, lon_e7 = round(lat * 1e7), round(lon * 1e7)
    alt_mm, rel_mm = round((100 + rel_alt_m) * 1e3), round(rel_alt_m * 1e3)
    return decoded(
        M.MAVLink_global_position_int_message(
            12_500, lat_e7, lon_e7, alt_mm, rel_mm, 300, 400, 0, hdg
        )
    )


def battery(consumed_hj: int, pct: int, charge: int = 1) -> Any:
    cells = [12_000, 12_100] + [65535] * 8
    return decoded(
        M.MAVLink_battery_status_message(
            0, 0, 0, 32767, cells, 1234, -1, consumed_hj, pct, 0, charge, (0, 0, 0, 0), 0, 0
        )
    )


def heartbeat(
    autopilot: int = 3, mav_type: int = 2, custom_mode: int = 4, armed: bool = True
) -> Any:
    base = 1 | (128 if armed else 0)
    return decoded(M.MAVLink_heartbeat_message(mav_type, autopilot, base, custom_mode, 4, 3))


def test_position_decodes_to_geodetic_local_and_speed() -> None:
    """GLOBAL_POSITION_INT gives lat/lon/alt, local x/y through the frame, speed and heading."""
    state = TelemetryState("uav1", frame=FRAME)
    lat, lon, _ = FRAME.to_geodetic(1000.0, -500.0)
    t = state.update(position(lat, lon))
    assert t is not None
    assert t.x == pytest.approx(1000.0, abs=0.02) and t.y == pytest.approx(-500.0, abs=0.02)
    assert t.alt == pytest.approx(110.0) and t.relative_alt == pytest.approx(10.0)
    assert t.ground_speed_mps == pytest.approx(5.0) and t.heading_deg == pytest.approx(90.0)
    assert t.time_boot_s == pytest.approx(12.5)


@pytest.mark.parametrize(("lat", "lon"), [(0.0, 0.0), (91.0, 0.0), (10.0, -181.0)])
def test_invalid_positions_are_rejected_and_leave_the_state(lat: float, lon: float) -> None:
    """No-fix (0, 0) and out-of-range positions return None and change nothing."""
    state = TelemetryState("uav1", frame=FRAME)
    good = state.update(position(39.5, -76.7))
    assert state.update(position(lat, lon)) is None
    assert state.current == good and state.rejected == 1


def test_energy_from_energy_consumed_in_hj() -> None:
    """E = battery_j - 100 * energy_consumed; voltage is the sum of the reported cells."""
    state = TelemetryState("uav1", battery_j=CAPACITY)
    t = state.update(battery(consumed_hj=877, pct=10, charge=7))
    assert t is not None
    assert t.battery.energy_j == pytest.approx(CAPACITY - 87_700.0)
    assert t.battery.charge_state is ChargeState.CHARGING
    assert t.battery.voltage_v == pytest.approx(24.1) and t.battery.current_a == pytest.approx(
        12.34
    )


def test_energy_falls_back_to_remaining_percent() -> None:
    """Without energy_consumed (-1), energy is battery_remaining % of the capacity."""
    state = TelemetryState("uav1", battery_j=CAPACITY)
    t = state.update(battery(consumed_hj=-1, pct=40))
    assert t is not None and t.battery.energy_j == pytest.approx(0.4 * CAPACITY)
    assert TelemetryState("uav1").update(battery(100, 40)).battery.energy_j is None  # type: ignore[union-attr]


@pytest.mark.parametrize(
    ("autopilot", "index_of_seq_3", "index_of_seq_0"), [(3, 2, None), (12, 3, 0)]
)
def test_mission_indices_hide_ardupilots_home(
    autopilot: int, index_of_seq_3: int, index_of_seq_0: int | None
) -> None:
    """MISSION_CURRENT / ITEM_REACHED are indices into the uploaded items (ArduPilot: seq - 1)."""
    state = TelemetryState("uav1")
    state.update(heartbeat(autopilot=autopilot))
    t = state.update(decoded(M.MAVLink_mission_current_message(3, 5, 3, 1)))
    assert t is not None and t.mission_current == index_of_seq_3
    t = state.update(decoded(M.MAVLink_mission_item_reached_message(0)))
    assert t is not None and t.mission_item_reached == index_of_seq_0


def test_heartbeat_gives_mode_armed_and_ignores_non_autopilots() -> None:
    """Mode names come from the flavour; a gimbal's or GCS's heartbeat is not the vehicle's."""
    state = TelemetryState("ugv1")
    t = state.update(heartbeat(mav_type=10, custom_mode=10))
    assert t is not None and t.mode == "AUTO" and t.armed and t.autopilot == "ArduRover"
    assert state.update(heartbeat(autopilot=8, mav_type=6, armed=False)) is None
    ext = state.update(decoded(M.MAVLink_extended_sys_state_message(0, 2)))
    assert ext is not None and ext.landed_state is LandedState.IN_AIR


async def test_energy_matches_the_mock_world(mavlink_fleet: FleetConfig) -> None:
    """After a battery drop at the depot, telemetry energy tracks the world's, charging."""
    speedup = 20.0
    drop = FaultConfig(battery_drops=(BatteryDrop(at_s=2.0, fraction=0.3),))
    async with (
        MockFleet(mavlink_fleet, speedup=speedup, base_port=0, faults={"uav1": drop}) as fleet,
        open_vehicle(mavlink_fleet, "uav1", connection=fleet.connection("uav1")) as uav,
    ):
        capacity = mavlink_fleet.vehicle("uav1").battery_j
        async with asyncio.timeout(5):
            async for snapshot in uav.telemetry():
                assert snapshot.vehicle_id == "uav1"
                if snapshot.x is not None and snapshot.autopilot == "ArduCopter":
                    break
        x0, y0 = mavlink_fleet.start_xy(mavlink_fleet.vehicle("uav1"))
        assert snapshot.x == pytest.approx(x0, abs=0.5) and snapshot.y == pytest.approx(y0, abs=0.5)
        full = await uav.wait_for(lambda t: t.battery.energy_j is not None, timeout=5)
        assert full.battery.energy_j == pytest.approx(fleet.world.vehicles["uav1"].energy_j, abs=50)
        t = await uav.wait_for(lambda t: t.battery.charge_state is ChargeState.CHARGING, timeout=5)
        world = fleet.world.vehicles["uav1"].energy_j
        assert t.battery.energy_j is not None and t.battery.energy_j < 0.75 * capacity
        # The message was built up to a tick (and a little network time) earlier, while the
        # battery charged at its curve's rate: allow one simulated second of charging.
        charge_w = fleet.world.vehicles["uav1"].charge_power_w
        assert world - charge_w * 1.0 - 50 <= t.battery.energy_j <= world + 50


def test_readiness_is_decoded_for_the_preflight_report() -> None:
    """GPS_RAW_INT fix and satellites, EKF_STATUS_REPORT flags, SYS_STATUS's pre-arm bit
    (None when not reported); a battery summary no longer hides the pre-arm bit."""
    state = TelemetryState("uav1")
    t = state.update(decoded(M.MAVLink_gps_raw_int_message(0, 6, 0, 0, 0, 0, 0, 0, 0, 10)))
    assert t is not None and (t.gps_fix_type, t.satellites) == (6, 10)
    t = state.update(decoded(M.MAVLink_ekf_status_report_message(0x33F, 0, 0, 0, 0, 0)))
    assert t is not None and t.ekf_flags == 0x33F
    bit = M.MAV_SYS_STATUS_PREARM_CHECK

    def sys_status(present: int, healthy: int) -> Any:
        return decoded(
            M.MAVLink_sys_status_message(
                present, present, healthy, 0, 12600, 0, 100, 0, 0, 0, 0, 0, 0
            )
        )

    t = state.update(sys_status(bit, 0))
    assert t is not None and t.prearm_ok is False
    state.update(battery(consumed_hj=0, pct=100))
    t = state.update(sys_status(bit, bit))
    assert t is not None and t.prearm_ok is True
    assert state.update(sys_status(bit, bit)) is None  # nothing changed
    t = TelemetryState("x").update(sys_status(0, 0))
    assert t is not None and t.prearm_ok is None
