"""Parameters by name, and the pre-flight report: one finding per fact, what it means."""

from __future__ import annotations

import struct
from dataclasses import replace
from types import MappingProxyType
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_bridge.mavlink import (
    BatteryState,
    Level,
    MissionFacts,
    Params,
    Severity,
    StatusText,
    Telemetry,
    build_report,
    open_vehicle,
    preflight_params,
)
from gcs_bridge.mavlink.params import decode_value
from sitl_mock import FaultConfig, MockFleet
from vehicle_models.fleet import FleetConfig

pytestmark = pytest.mark.timeout(30)

M = mavlink
READY = Telemetry(
    "uav1",
    gps_fix_type=6,
    satellites=10,
    ekf_flags=0x33F,
    prearm_ok=True,
    battery=BatteryState(voltage_v=12.6),
)
# ArduCopter 4.5.7 SITL with the harness's parameter file, as read on instance 15.
SITL_COPTER = {
    "BATT_CAPACITY": 6343.0, "BATT_FS_LOW_ACT": 0.0, "BATT_FS_CRT_ACT": 0.0,
    "BATT_LOW_MAH": 0.0, "BATT_CRT_MAH": 0.0, "BATT_LOW_VOLT": 10.5, "BATT_CRT_VOLT": 0.0,
    "FS_GCS_ENABLE": 0.0, "FS_GCS_TIMEOUT": 5.0, "FENCE_ENABLE": 0.0, "FENCE_TYPE": 7.0,
    "FENCE_RADIUS": 150.0, "FENCE_ALT_MAX": 100.0, "FENCE_ACTION": 1.0,
    "WPNAV_SPEED": 1600.0, "WPNAV_SPEED_UP": 250.0, "WPNAV_SPEED_DN": 150.0,
    "LAND_SPEED": 50.0, "LAND_SPEED_HIGH": 0.0,
}  # fmt: skip
COPTER = MissionFacts("uav", battery_j=287_700.0, speed_mps=16.0, reserve_j=14_385.0)


def params(**changes: float) -> Params:
    return Params(MappingProxyType({**SITL_COPTER, **changes}))


def report(telemetry: Telemetry = READY, facts: MissionFacts = COPTER, **changes: float) -> Any:
    return build_report("uav1", telemetry, params(**changes), facts)


def test_sitl_defaults_give_the_reports_known_lines() -> None:
    """SITL's copter: ready, capacity as generated, no battery or GCS failsafe (WARN), no
    fence, speed as planned, and a 30 m landing of ~33 s the plan counts as 0 s."""
    r = report()
    assert [(f.topic, f.level) for f in r.findings] == [
        ("gps", Level.OK),
        ("ekf", Level.OK),
        ("prearm", Level.OK),
        ("battery capacity", Level.OK),
        ("battery failsafe", Level.WARN),
        ("gcs failsafe", Level.WARN),
        ("fence", Level.OK),
        ("speed", Level.OK),
        ("climb", Level.WARN),
        ("landing", Level.WARN),
    ]
    assert r.topic("battery failsafe").text.endswith(
        "a copter at 0 % keeps flying — the bridge's reserve is the only guard"
    )
    assert "6343 mAh" in r.topic("battery capacity").text
    assert "about 33 s" in r.topic("landing").text and r.ok and r.level is Level.WARN
    assert str(r).splitlines()[0] == "uav1: pre-flight WARN"


@pytest.mark.parametrize(
    ("telemetry", "topic", "phrase"),
    [
        (replace(READY, gps_fix_type=1, satellites=0), "gps", "no 3D fix"),
        (replace(READY, ekf_flags=0xA7), "ekf", "lacking POS_HORIZ_REL|POS_HORIZ_ABS"),
        (replace(READY, ekf_flags=0x33F | 0x80), "ekf", "set CONST_POS_MODE"),
        (replace(READY, prearm_ok=False), "prearm", "will refuse to arm"),
    ],
)
def test_not_ready_is_a_fail(telemetry: Telemetry, topic: str, phrase: str) -> None:
    """No 3D fix, an EKF without a position, failing pre-arm checks: FAIL, not ok."""
    r = report(telemetry)
    assert r.topic(topic).level is Level.FAIL and phrase in r.topic(topic).text and not r.ok


def test_a_failing_prearm_names_what_the_autopilot_said() -> None:
    said = [StatusText(Severity.CRITICAL, "PreArm: Need Position Estimate", 1.0)]
    r = build_report("uav1", replace(READY, prearm_ok=False), params(), COPTER, said)
    assert "'PreArm: Need Position Estimate'" in r.topic("prearm").text


@pytest.mark.parametrize(
    ("changes", "topic", "level", "phrase"),
    [
        ({"WPNAV_SPEED": 1000.0}, "speed", Level.WARN,
         "WPNAV_SPEED 10 m/s < the plan's 16 m/s: the vehicle cannot fly the plan's speed"),
        ({"BATT_CAPACITY": 3600.0}, "battery capacity", Level.WARN, "(-43%)"),
        ({"BATT_CAPACITY": 0.0}, "battery capacity", Level.FAIL, "reports no remaining %"),
        ({"BATT_FS_LOW_ACT": 2.0, "BATT_LOW_MAH": 1500.0}, "battery failsafe", Level.WARN,
         "low: RTL at 1500 mAh left or below 10.5 V: it fires above the plan's reserve (5%"),
        ({"BATT_FS_LOW_ACT": 1.0, "BATT_LOW_MAH": 200.0}, "battery failsafe", Level.OK,
         "low: LAND at 200 mAh left"),
        ({"FS_GCS_ENABLE": 1.0}, "gcs failsafe", Level.OK, "after FS_GCS_TIMEOUT 5 s"),
        ({"FENCE_ENABLE": 1.0, "FENCE_ALT_MAX": 20.0}, "fence", Level.FAIL,
         "FENCE_ALT_MAX 20 m < the plan's 30 m cruise altitude"),
    ],
)  # fmt: skip
def test_parameters_that_change_the_mission(
    changes: dict[str, float], topic: str, level: Level, phrase: str
) -> None:
    """Each parameter that makes the vehicle fly otherwise than planned is named with why."""
    finding = report(**changes).topic(topic)
    assert finding.level is level and phrase in finding.text, finding


def test_a_circle_fence_smaller_than_the_plan_fails() -> None:
    facts = replace(COPTER, max_range_m=2_000.0)
    finding = report(facts=facts, FENCE_ENABLE=1.0, FENCE_ALT_MAX=120.0).topic("fence")
    assert finding.level is Level.FAIL and "FENCE_RADIUS 150 m < the plan's 2000 m" in finding.text


def test_a_rover_is_judged_by_its_cruise_speed() -> None:
    rover = MissionFacts("ugv", battery_j=25_010_000.0, speed_mps=4.5)
    ps = Params(MappingProxyType({**SITL_COPTER, "WP_SPEED": 3.0, "CRUISE_SPEED": 5.0}))
    r = build_report("ugv1", replace(READY, vehicle_id="ugv1"), ps, rover)
    assert "WP_SPEED 3 m/s < the plan's 4.5 m/s" in r.topic("speed").text
    assert "a rover at 0 % keeps driving" in r.topic("battery failsafe").text
    assert "WP_SPEED" in preflight_params("ugv") and "WPNAV_SPEED" not in preflight_params("ugv")


def test_px4_integers_are_decoded_from_their_bytes() -> None:
    """PX4 puts an INT32's bytes in param_value (bytewise); ArduPilot sends the value."""
    as_float = struct.unpack("<f", struct.pack("<i", 3600))[0]
    msg = M.MAVLink_param_value_message(b"BAT1_CAPACITY", as_float, M.MAV_PARAM_TYPE_INT32, 1, 0)
    assert decode_value(msg, bytewise=True) == 3600.0
    msg = M.MAVLink_param_value_message(b"BATT_CAPACITY", 6343.0, M.MAV_PARAM_TYPE_INT32, 1, 0)
    assert decode_value(msg, bytewise=False) == 6343.0


async def test_read_params_on_the_mock_reports_the_missing(mavlink_fleet: FleetConfig) -> None:
    """Known names come back as floats; a name the vehicle lacks is missing, not an error."""
    async with (
        MockFleet(mavlink_fleet, speedup=10, base_port=0) as fleet,
        open_vehicle(mavlink_fleet, "uav1", connection=fleet.connection("uav1")) as uav,
    ):
        got = await uav.read_params(["WPNAV_SPEED", "BATT_CAPACITY", "NO_SUCH_PARAM"], timeout=0.3)
    assert got.missing == ("NO_SUCH_PARAM",) and "NO_SUCH_PARAM" not in got
    assert got.values["WPNAV_SPEED"] == 1600.0  # the fleet's 16 m/s, in cm/s
    assert got.values["BATT_CAPACITY"] == pytest.approx(287_700 / 22.2 / 3.6, rel=0.01)


async def test_report_on_the_mock(mavlink_fleet: FleetConfig) -> None:
    """The mock before its position estimate: gps, ekf, prearm FAIL; once ready, OK, with
    the pack's capacity agreeing at its 6S nominal 22.2 V and no battery failsafe (WARN)."""
    facts = MissionFacts.from_fleet(mavlink_fleet, "uav1", pack_voltage_v=22.2)
    faults = {"uav1": FaultConfig(ekf_ready_s=10.0)}
    async with (
        MockFleet(mavlink_fleet, speedup=10, base_port=0, faults=faults) as fleet,
        open_vehicle(mavlink_fleet, "uav1", connection=fleet.connection("uav1")) as uav,
    ):
        early = await uav.preflight(facts)
        await uav.wait_for(lambda t: t.ekf_flags == 0x33F and t.prearm_ok is True, timeout=5)
        late = await uav.preflight(facts)
    assert [early.topic(t).level for t in ("gps", "ekf", "prearm")] == [Level.FAIL] * 3
    assert not early.ok
    assert [late.topic(t).level for t in ("gps", "ekf", "prearm")] == [Level.OK] * 3
    assert late.topic("battery capacity").level is Level.OK
    assert late.topic("battery failsafe").level is Level.WARN
    assert late.topic("speed").level is Level.OK and late.ok
