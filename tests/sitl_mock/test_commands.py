"""Commands, modes, telemetry rates and battery reporting over real TCP with pymavlink."""

from __future__ import annotations

import time
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock import BatteryDrop, FaultConfig, MockFleet
from tests.sitl_mock.helpers import MavClient, fleet_config, mav_client, uav, ugv
from vehicle_models.power import UavPowerCurve

pytestmark = pytest.mark.timeout(60)

M = mavlink
GUIDED, AUTO, LAND, RTL = 4, 3, 9, 6
ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED


@pytest.fixture
async def fleet() -> Any:
    async with MockFleet(fleet_config(), speedup=20, base_port=0) as f:
        yield f


async def takeoff(c: MavClient, alt: float = 20.0) -> None:
    assert (await c.command(1, M.MAV_CMD_DO_SET_MODE, 1, GUIDED)).result == 0
    assert (await c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)).result == 0
    assert (await c.command(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt)).result == 0
    await c.expect("EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_IN_AIR, 20)


async def test_heartbeat_identifies_an_arducopter(fleet: MockFleet) -> None:
    """HEARTBEAT: QUADROTOR, ARDUPILOTMEGA, custom mode enabled, STABILIZE, standby."""
    async with mav_client(fleet.address("uav1")) as c:
        hb = await c.expect("HEARTBEAT")
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & ARMED
    assert (hb.custom_mode, hb.system_status) == (0, M.MAV_STATE_STANDBY)


async def test_arming_is_refused_in_auto_and_accepted_in_guided(fleet: MockFleet) -> None:
    """As ArduCopter: AUTO is not an armable mode; GUIDED is, and HEARTBEAT shows it."""
    async with mav_client(fleet.address("uav1")) as c:
        assert (await c.command(1, M.MAV_CMD_DO_SET_MODE, 1, AUTO)).result == 0
        assert (await c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)).result == M.MAV_RESULT_FAILED
        await c.expect("STATUSTEXT", lambda m: "Mode not armable" in m.text)
        c.send(M.MAVLink_set_mode_message(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED))
        ack = await c.expect("COMMAND_ACK", lambda m: m.command == M.MAVLINK_MSG_ID_SET_MODE)
        assert ack.result == 0
        assert (await c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)).result == 0
        await c.expect("HEARTBEAT", lambda m: m.base_mode & ARMED and m.custom_mode == GUIDED)
        assert (await c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0)).result == 0
        await c.expect("HEARTBEAT", lambda m: not m.base_mode & ARMED)


async def test_unknown_commands_are_unsupported_never_silent(fleet: MockFleet) -> None:
    """Any command the mock does not implement gets MAV_RESULT_UNSUPPORTED."""
    async with mav_client(fleet.address("uav1")) as c:
        for command in (M.MAV_CMD_DO_SET_SERVO, M.MAV_CMD_PREFLIGHT_CALIBRATION, 31337):
            assert (await c.command(1, command)).result == M.MAV_RESULT_UNSUPPORTED


async def test_request_message_is_answered(fleet: MockFleet) -> None:
    """MAV_CMD_REQUEST_MESSAGE: ACK, then the message (AUTOPILOT_VERSION, HOME_POSITION)."""
    async with mav_client(fleet.address("uav1")) as c:
        ack = await c.command(1, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == 0
        version = await c.expect("AUTOPILOT_VERSION")
        assert version.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        assert (
            await c.command(1, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
        ).result == 0
        home = await c.expect("HOME_POSITION")
    lat, lon, alt = fleet.autopilots["uav1"].home
    assert (home.latitude, home.longitude, home.altitude) == (
        round(lat * 1e7),
        round(lon * 1e7),
        round(alt * 1000),
    )


async def message_rate(c: MavClient, msg_type: str, n: int = 25) -> float:
    """Rate of `msg_type` measured on the vehicle's own clock (time_boot_ms)."""
    await c.expect(msg_type)
    msgs = await c.collect(msg_type, n)
    return (n - 1) / ((msgs[-1].time_boot_ms - msgs[0].time_boot_ms) / 1000.0)


async def test_set_message_interval_changes_the_rate_on_the_vehicle_clock() -> None:
    """SET_MESSAGE_INTERVAL 100 ms then 500 ms: GLOBAL_POSITION_INT at 10 Hz, then 2 Hz."""
    async with (
        MockFleet(fleet_config(), speedup=4, base_port=0) as fleet,
        mav_client(fleet.address("uav1")) as c,
    ):
        gpi = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
        assert (await c.command(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, 100_000)).result == 0
        assert await message_rate(c, "GLOBAL_POSITION_INT") == pytest.approx(10.0, rel=0.05)
        assert (await c.command(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, 500_000)).result == 0
        assert await message_rate(c, "GLOBAL_POSITION_INT", 8) == pytest.approx(2.0, rel=0.05)
        c.send(M.MAVLink_request_data_stream_message(1, 1, M.MAV_DATA_STREAM_POSITION, 5, 1))
        assert await message_rate(c, "GLOBAL_POSITION_INT", 12) == pytest.approx(5.0, rel=0.05)


async def test_timestamps_are_simulated_time() -> None:
    """With speedup N, SYSTEM_TIME's time_boot_ms runs about N times faster than the wall."""
    async with (
        MockFleet(fleet_config(), speedup=10, base_port=0) as fleet,
        mav_client(fleet.address("uav1")) as c,
    ):
        first = await c.expect("SYSTEM_TIME")
        wall0 = time.monotonic()
        last = await c.expect(
            "SYSTEM_TIME", lambda m: m.time_boot_ms - first.time_boot_ms >= 10_000
        )
        wall = time.monotonic() - wall0
    sim = (last.time_boot_ms - first.time_boot_ms) / 1000.0
    assert 0.5 * 10 <= sim / wall <= 1.2 * 10
    assert last.time_unix_usec - first.time_unix_usec == pytest.approx(sim * 1e6, abs=2e5)


async def test_guided_takeoff_then_nav_land_lands_in_place_and_disarms(fleet: MockFleet) -> None:
    """GUIDED + NAV_TAKEOFF climbs; COMMAND_LONG NAV_LAND lands where the copter is, whatever
    position it carries (as ArduCopter 4.5.7 does), and disarms."""
    lat, lon, _ = fleet.frame.to_geodetic(1100.0, 1000.0)  # 100 m east of the depot
    async with mav_client(fleet.address("uav1")) as c:
        await takeoff(c, 15.0)
        pos = await c.expect("GLOBAL_POSITION_INT")
        assert pos.relative_alt == pytest.approx(15000, abs=50)
        ack = await c.command(1, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, lat, lon, 0)
        assert ack.result == 0
        await c.expect("HEARTBEAT", lambda m: m.custom_mode == LAND)
        await c.expect("HEARTBEAT", lambda m: not m.base_mode & ARMED, timeout=20)
        pos = await c.expect("GLOBAL_POSITION_INT")
    assert pos.relative_alt == 0
    v = fleet.world.vehicles["uav1"]
    assert (v.x, v.y) == pytest.approx((1000.0, 1000.0), abs=0.01)  # not at the point asked


async def test_rtl_returns_home_and_lands(fleet: MockFleet) -> None:
    """NAV_RETURN_TO_LAUNCH after a reposition flies back home and lands."""
    lat, lon, _ = fleet.frame.to_geodetic(1200.0, 1000.0)
    async with mav_client(fleet.address("uav1")) as c:
        await takeoff(c, 10.0)
        c.send(M.MAVLink_command_int_message(1, 1, 6, M.MAV_CMD_DO_REPOSITION, 0, 0, -1, 0, 0, 0,
                                             round(lat * 1e7), round(lon * 1e7), 10.0))  # fmt: skip
        await c.expect(
            "COMMAND_ACK", lambda m: m.command == M.MAV_CMD_DO_REPOSITION and m.result == 0
        )
        await fleet.wait_until(lambda w: w.vehicles["uav1"].x > 1190.0, 20)
        assert (await c.command(1, M.MAV_CMD_NAV_RETURN_TO_LAUNCH)).result == 0
        await c.expect("HEARTBEAT", lambda m: not m.base_mode & ARMED, timeout=30)
    v = fleet.world.vehicles["uav1"]
    assert (v.x, v.y, v.z) == pytest.approx((1000.0, 1000.0, 0.0), abs=0.01)
    assert v.site == "depot:D"  # back on its charging pad


async def test_change_speed_and_position_target(fleet: MockFleet) -> None:
    """DO_CHANGE_SPEED 8 m/s, then SET_POSITION_TARGET_GLOBAL_INT: ground speed 8 m/s."""
    lat, lon, _ = fleet.frame.to_geodetic(3000.0, 1000.0)
    async with mav_client(fleet.address("uav1")) as c:
        await takeoff(c, 10.0)
        assert (await c.command(1, M.MAV_CMD_DO_CHANGE_SPEED, 1, 8.0, -1)).result == 0
        c.send(M.MAVLink_set_position_target_global_int_message(
            0, 1, 1, 6, 0b110111111000, round(lat * 1e7), round(lon * 1e7), 10.0,
            0, 0, 0, 0, 0, 0, 0, 0))  # fmt: skip
        pos = await c.expect("GLOBAL_POSITION_INT", lambda m: abs(m.vy) > 0)
    assert pos.vy == pytest.approx(800, abs=1) and pos.vx == pytest.approx(0, abs=1)


async def test_rover_skips_takeoff_and_land() -> None:
    """The UGV is a GROUND_ROVER: NAV_TAKEOFF is unsupported, AUTO drives the mission."""
    cfg = fleet_config(vehicles=[ugv("ugv1", {"x": 1000, "y": 1000})])
    async with (
        MockFleet(cfg, speedup=50, base_port=0) as fleet,
        mav_client(fleet.address("ugv1")) as c,
    ):
        hb = await c.expect("HEARTBEAT")
        assert (hb.type, hb.custom_mode) == (M.MAV_TYPE_GROUND_ROVER, 4)
        assert (await c.command(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10)).result == (
            M.MAV_RESULT_UNSUPPORTED
        )
        lat, lon, _ = fleet.frame.to_geodetic(1100.0, 1000.0)
        la, lo = round(lat * 1e7), round(lon * 1e7)
        specs = [(16, 0, 0), (22, 0, 0), (16, la, lo), (21, la, lo)]
        c.send(M.MAVLink_mission_count_message(1, 1, len(specs), 0))
        for _ in specs:
            seq = (await c.expect("MISSION_REQUEST")).seq
            cmd, x, y = specs[seq]
            c.send(
                M.MAVLink_mission_item_int_message(1, 1, seq, 6, cmd, 0, 1, 0, 0, 0, 0, x, y, 0, 0)
            )
        assert (await c.expect("MISSION_ACK")).type == 0
        assert (await c.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)).result == 0
        assert (await c.command(1, M.MAV_CMD_MISSION_START)).result == 0
        await c.expect("MISSION_ITEM_REACHED", lambda m: m.seq == 3, timeout=20)
        hb = await c.expect("HEARTBEAT")
    assert hb.base_mode & ARMED  # the rover holds at the end, still armed
    assert fleet.world.vehicles["ugv1"].x == pytest.approx(1100.0, abs=0.1)  # degE7 rounding


async def test_battery_telemetry_matches_pe_a_16_on_a_long_leg() -> None:
    """Cruising at 16 m/s, BATTERY_STATUS energy_consumed grows at Pe_a(16) within 1 %, V*I = P."""
    cfg = fleet_config(vehicles=[uav("uav1")])
    async with MockFleet(cfg, speedup=50, base_port=0) as fleet:
        lat, lon, _ = fleet.frame.to_geodetic(6000.0, 1000.0)
        async with mav_client(fleet.address("uav1")) as c:
            await takeoff(c, 20.0)
            bat = M.MAVLINK_MSG_ID_BATTERY_STATUS
            assert (await c.command(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, bat, 1_000_000)).result == 0
            c.send(M.MAVLink_command_int_message(
                1, 1, 6, M.MAV_CMD_DO_REPOSITION, 0, 0, 16, 0, 0, 0,
                round(lat * 1e7), round(lon * 1e7), 20.0))  # fmt: skip
            await fleet.wait_until(lambda w: w.vehicles["uav1"].x > 1100, 10)
            a = await c.expect("BATTERY_STATUS")
            t_a = (await c.expect("SYSTEM_TIME")).time_boot_ms
            b = await c.expect(
                "BATTERY_STATUS", lambda m: m.energy_consumed - a.energy_consumed > 500
            )
            t_b = (await c.expect("SYSTEM_TIME")).time_boot_ms
            assert fleet.world.vehicles["uav1"].x < 5999  # still on the leg
    power = 100.0 * (b.energy_consumed - a.energy_consumed) / ((t_b - t_a) / 1000.0)
    assert power == pytest.approx(UavPowerCurve().power_w(16.0), rel=0.01)
    volts = b.voltages[0] / 1000.0
    assert volts * b.current_battery / 100.0 == pytest.approx(
        UavPowerCurve().power_w(16.0), rel=0.01
    )


async def test_charging_on_a_depot_is_reported() -> None:
    """A half-full UAV on a depot pad: charge_state CHARGING, V*I = -310.8 W."""
    cfg = fleet_config(vehicles=[uav("uav1", initial_energy_j=287700 / 2)])
    async with (
        MockFleet(cfg, speedup=10, base_port=0) as fleet,
        mav_client(fleet.address("uav1")) as c,
    ):
        b = await c.expect("BATTERY_STATUS", lambda m: m.battery_remaining > 50)
    assert b.charge_state == M.MAV_BATTERY_CHARGE_STATE_CHARGING
    assert b.voltages[0] / 1000.0 * b.current_battery / 100.0 == pytest.approx(-310.8, rel=0.01)


async def test_battery_drop_forces_a_landing_and_says_so() -> None:
    """A battery fault that empties the pack makes a forced landing reported by STATUSTEXT."""
    faults = {"uav1": FaultConfig(battery_drops=(BatteryDrop(at_s=30.0, fraction=1.0),))}
    async with (
        MockFleet(fleet_config(), speedup=20, base_port=0, faults=faults) as fleet,
        mav_client(fleet.address("uav1")) as c,
    ):
        await takeoff(c, 30.0)
        await c.expect("STATUSTEXT", lambda m: "forced landing" in m.text, timeout=20)
        hb = await c.expect("HEARTBEAT", lambda m: m.system_status == M.MAV_STATE_CRITICAL)
        assert hb.custom_mode == LAND
        b = await c.expect("BATTERY_STATUS")
        assert b.battery_remaining == 0
        await c.expect("HEARTBEAT", lambda m: not m.base_mode & ARMED, timeout=30)
    assert fleet.world.vehicles["uav1"].stranded
