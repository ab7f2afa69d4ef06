"""Where the mock follows ArduPilot 4.5.7 SITL: readiness after boot, failsafes, battery
reset, parameters. pymavlink is the GCS, over real TCP."""

from __future__ import annotations

import math
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock import Failsafe, FaultConfig, MockFleet
from sitl_mock.cli import _faults, build_parser
from sitl_mock.world import UAV_BATTERY
from tests.sitl_mock.helpers import MavClient, fleet_config, mav_client, uav, ugv

pytestmark = pytest.mark.timeout(60)

M = mavlink
GUIDED, RTL, LAND = 4, 6, 9
ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED
PREARM = M.MAV_SYS_STATUS_PREARM_CHECK
GPS_EKF_SYS = (M.MAVLINK_MSG_ID_GPS_RAW_INT, M.MAVLINK_MSG_ID_EKF_STATUS_REPORT)


async def streams(c: MavClient) -> None:
    for msg_id in (*GPS_EKF_SYS, M.MAVLINK_MSG_ID_SYS_STATUS):
        assert (await c.command(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 200_000)).result == 0


async def test_before_its_position_estimate_it_refuses_to_arm() -> None:
    """With ekf_ready_s: no fix, EKF flags 0xa7, pre-arm failing, arming FAILED with
    "Arm: Need Position Estimate"; then 3D fix, 0x33f, "EKF3 IMU0 is using GPS", armable."""
    faults = FaultConfig(ekf_ready_s=15.0)
    async with (
        MockFleet(fleet_config(), speedup=10, base_port=0, faults=faults) as fleet,
        mav_client(fleet.address("uav1")) as c,
    ):
        await streams(c)
        gps = await c.expect("GPS_RAW_INT")
        ekf = await c.expect("EKF_STATUS_REPORT")
        sys = await c.expect("SYS_STATUS")
        assert (gps.fix_type, gps.satellites_visible, ekf.flags) == (1, 0, 0xA7)
        assert sys.onboard_control_sensors_present & PREARM
        assert not sys.onboard_control_sensors_health & PREARM
        assert (await c.command(1, M.MAV_CMD_DO_SET_MODE, 1, GUIDED)).result == 0
        assert (await c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)).result == 4  # FAILED
        text = await c.expect("STATUSTEXT")
        assert (text.severity, text.text) == (
            M.MAV_SEVERITY_CRITICAL,
            "Arm: Need Position Estimate",
        )
        await c.expect("STATUSTEXT", lambda m: m.text == "EKF3 IMU0 is using GPS", timeout=10)
        await c.expect("EKF_STATUS_REPORT", lambda m: m.flags == 0x33F)
        await c.expect("GPS_RAW_INT", lambda m: m.fix_type == 3 and m.satellites_visible == 10)
        await c.expect("SYS_STATUS", lambda m: m.onboard_control_sensors_health & PREARM)
        assert (await c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)).result == 0


async def takeoff(c: MavClient, alt: float) -> None:
    assert (await c.command(1, M.MAV_CMD_DO_SET_MODE, 1, GUIDED)).result == 0
    assert (await c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)).result == 0
    assert (await c.command(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt)).result == 0
    await c.expect("EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_IN_AIR, 20)


@pytest.mark.parametrize(("mode", "number"), [("RTL", RTL), ("LAND", LAND)])
async def test_a_failsafe_switches_mode_and_says_so(mode: str, number: int) -> None:
    """In flight the failsafe knob switches to RTL or LAND by itself, saying "GCS Failsafe"
    (WARNING) as ArduCopter's announce_failsafe does."""
    async with (
        MockFleet(fleet_config(), speedup=20, base_port=0) as fleet,
        mav_client(fleet.address("uav1")) as c,
    ):
        await takeoff(c, 20.0)
        lat, lon, _ = fleet.frame.to_geodetic(1100.0, 1000.0)  # 100 m east of home
        c.send(M.MAVLink_command_int_message(1, 1, 6, M.MAV_CMD_DO_REPOSITION, 0, 0, -1, 0, 0, 0,
                                             round(lat * 1e7), round(lon * 1e7), 20.0))  # fmt: skip
        await fleet.wait_until(lambda w: w.vehicles["uav1"].x > 1099.9, 10)
        fleet.set_faults("uav1", FaultConfig(failsafes=(Failsafe(fleet.world.t + 2.0, mode),)))
        text = await c.expect("STATUSTEXT", lambda m: "Failsafe" in m.text, timeout=10)
        assert (text.severity, text.text) == (M.MAV_SEVERITY_WARNING, "GCS Failsafe")
        await c.expect("HEARTBEAT", lambda m: m.custom_mode == number and m.base_mode & ARMED)
        await c.expect("HEARTBEAT", lambda m: not m.base_mode & ARMED, timeout=30)
    v = fleet.world.vehicles["uav1"]
    landed_at = (1000.0, 1000.0) if mode == "RTL" else (1100.0, 1000.0)  # home, or where it was
    assert v.on_ground and math.dist((v.x, v.y), landed_at) < 0.5


async def test_a_failsafe_on_the_ground_disarms_or_only_speaks() -> None:
    """Disarmed it only says "GCS Failsafe"; armed on the ground it disarms, as ArduCopter."""
    async with (
        MockFleet(fleet_config(), speedup=20, base_port=0) as fleet,
        mav_client(fleet.address("uav1")) as c,
    ):
        fleet.set_faults("uav1", FaultConfig(failsafes=(Failsafe(fleet.world.t + 1.0, "RTL"),)))
        await c.expect("STATUSTEXT", lambda m: m.text == "GCS Failsafe", timeout=10)
        assert fleet.autopilots["uav1"].mode_name == "STABILIZE"
        assert (await c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)).result == 0
        fleet.set_faults("uav1", FaultConfig(failsafes=(Failsafe(fleet.world.t + 1.0, "RTL"),)))
        await c.expect("STATUSTEXT", lambda m: m.text == "GCS Failsafe - Disarming", timeout=10)
        await c.expect("HEARTBEAT", lambda m: not m.base_mode & ARMED)


async def battery(c: MavClient, where: Any = lambda m: True) -> Any:
    return await c.expect("BATTERY_STATUS", where, timeout=10)


@pytest.mark.parametrize(("mask", "changes"), [(1, True), (0xFF, True), (0, False), (2, False)])
async def test_battery_reset_sets_the_pack_as_sitl_does(mask: int, changes: bool) -> None:
    """MAV_CMD_BATTERY_RESET: masks 1 and 0xFF set the pack (remaining %, energy_consumed =
    (1 - p) * capacity); 0 and 2 are ACCEPTED and change nothing, as on 4.5.7 SITL."""
    cfg = fleet_config(vehicles=[uav("uav1", start={"x": 5000, "y": 5000})])
    async with (
        MockFleet(cfg, speedup=10, base_port=0) as fleet,
        mav_client(fleet.address("uav1")) as c,
    ):
        ack = await c.command(1, M.MAV_CMD_BATTERY_RESET, mask, 30)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        await c.expect("SYSTEM_TIME")  # a tick later
        b = await battery(c)
    if changes:
        assert (b.battery_remaining, b.energy_consumed) == (30, round(0.7 * 287_700 / 100))
        full_to_30 = UAV_BATTERY.charge_c(287_700, 1.0, 0.3) / 3.6
        assert b.current_consumed == pytest.approx(full_to_30, abs=1)
    else:
        assert (b.battery_remaining, b.energy_consumed) == (100, 0)


async def read(c: MavClient, name: str, sysid: int = 1) -> Any:
    c.send(M.MAVLink_param_request_read_message(sysid, 1, name.encode(), -1))
    return await c.expect("PARAM_VALUE", lambda m: m.param_id == name)


async def test_parameters_have_ardupilot_names_and_the_mocks_values() -> None:
    """PARAM_REQUEST_READ by name: index 65535 and ArduPilot's types; values from the fleet
    (WPNAV_SPEED the UAV's 16 m/s; the rover's WP_SPEED 4.5) and the world's kinematics."""
    cfg = fleet_config(vehicles=[uav("uav1"), ugv("ugv1")])
    async with MockFleet(cfg, speedup=10, base_port=0) as fleet:
        async with mav_client(fleet.address("uav1")) as c:
            speed = await read(c, "WPNAV_SPEED")
            up = await read(c, "WPNAV_SPEED_UP")
            capacity = await read(c, "BATT_CAPACITY")
            fs = await read(c, "BATT_FS_LOW_ACT")
        async with mav_client(fleet.address("ugv1")) as c:
            wp = await read(c, "WP_SPEED", sysid=2)
    assert (speed.param_value, speed.param_type, speed.param_index) == (1600.0, 9, 65535)
    assert up.param_value == 250.0 and fs.param_value == 0.0 and fs.param_type == 2
    # 287.7 kJ with the voltage falling 25.2 -> 19.8 V: 3569 mAh, ~22.4 V on average.
    assert capacity.param_value == 3569.0 and capacity.param_type == M.MAV_PARAM_TYPE_INT32
    assert wp.param_value == pytest.approx(4.5)


async def test_unknown_names_are_silent_and_set_is_echoed() -> None:
    """A name the vehicle lacks gets no answer (as ArduPilot); PARAM_SET of a known one is
    stored and echoed; the list has them all with their indices."""
    async with (
        MockFleet(fleet_config(), speedup=10, base_port=0) as fleet,
        mav_client(fleet.address("uav1")) as c,
    ):
        c.send(M.MAVLink_param_request_read_message(1, 1, b"NO_SUCH_PARAM", -1))
        c.send(M.MAVLink_param_set_message(1, 1, b"FS_GCS_ENABLE", 1.0, 2))
        echoed = await c.expect("PARAM_VALUE")
        assert (echoed.param_id, echoed.param_value) == ("FS_GCS_ENABLE", 1.0)
        c.send(M.MAVLink_param_request_list_message(1, 1))
        listed = [await c.expect("PARAM_VALUE") for _ in range(echoed.param_count)]
    assert [m.param_index for m in listed] == list(range(echoed.param_count))
    assert "NO_SUCH_PARAM" not in {m.param_id for m in listed}
    assert {m.param_id: m.param_value for m in listed}["FS_GCS_ENABLE"] == 1.0


def test_the_cli_sets_the_new_knobs() -> None:
    """--ekf-ready and --failsafe VEHICLE:T_S:MODE[:REASON] reach the vehicle's FaultConfig."""
    args = build_parser().parse_args(
        ["--fleet", "f.yaml", "--ekf-ready", "12", "--failsafe", "uav1:30:rtl:Battery"]
    )
    faults = _faults(args, ["uav1", "uav2"])
    assert faults["uav1"].failsafes == (Failsafe(30.0, "RTL", "Battery"),)
    assert faults["uav2"].failsafes == () and faults["uav2"].ekf_ready_s == 12.0
