"""Readiness: GPS 3D fix, the EKF flags ArduPilot needs to arm in GUIDED/AUTO, pre-arm ok."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from gcs_bridge.sitl.probe import EKF_FORBIDDEN, EKF_REQUIRED, Readiness

GOOD_FLAGS = 0x33F  # what 4.5.7 SITL reports once "EKF3 IMU0 is using GPS"
PREARM = M.MAV_SYS_STATUS_PREARM_CHECK


def sent_by(system_id: int, msg):
    """`msg` as received from `system_id` (packing fills in its header)."""
    msg.pack(M.MAVLink(None, srcSystem=system_id, srcComponent=1))
    return msg


def gps(fix: int):
    return M.MAVLink_gps_raw_int_message(0, fix, 0, 0, 0, 0, 0, 0, 0, 10)


def ekf(flags: int):
    return M.MAVLink_ekf_status_report_message(flags, 0, 0, 0, 0, 0)


def sys_status(present: int, healthy: int):
    return M.MAVLink_sys_status_message(
        present, present, healthy, 0, 12600, 0, 100, 0, 0, 0, 0, 0, 0
    )


def state_after(*msgs, system_id: int = 1) -> Readiness:
    state = Readiness(system_id)
    for msg in msgs:
        state.update(sent_by(1, msg))
    return state


def test_required_flags_are_what_sitl_reports_when_ready():
    """The set from ArduPilot's autotest (wait_ekf_happy) is the 0x33f SITL reaches."""
    assert EKF_REQUIRED == GOOD_FLAGS and not EKF_REQUIRED & EKF_FORBIDDEN


def test_ready_when_every_condition_holds():
    assert state_after(
        gps(M.GPS_FIX_TYPE_3D_FIX), ekf(GOOD_FLAGS), sys_status(PREARM, PREARM)
    ).ready


@pytest.mark.parametrize(
    "msgs",
    [
        (gps(M.GPS_FIX_TYPE_2D_FIX), ekf(GOOD_FLAGS), sys_status(PREARM, PREARM)),
        (gps(6), ekf(GOOD_FLAGS & ~M.EKF_POS_HORIZ_ABS), sys_status(PREARM, PREARM)),
        (gps(6), ekf(GOOD_FLAGS | M.EKF_CONST_POS_MODE), sys_status(PREARM, PREARM)),
        (gps(6), ekf(GOOD_FLAGS | M.EKF_GPS_GLITCHING), sys_status(PREARM, PREARM)),
        (gps(6), ekf(GOOD_FLAGS), sys_status(PREARM, 0)),
        (gps(6), ekf(GOOD_FLAGS)),
        (ekf(GOOD_FLAGS), sys_status(PREARM, PREARM)),
    ],
    ids=[
        "2d-fix",
        "no-abs-pos",
        "const-pos",
        "glitching",
        "prearm-failing",
        "no-sys-status",
        "no-gps",
    ],
)
def test_not_ready_while_one_condition_fails(msgs):
    assert not state_after(*msgs).ready


def test_prearm_not_reported_is_not_required():
    """An autopilot that does not report the pre-arm bit is judged on GPS and EKF."""
    assert state_after(gps(3), ekf(GOOD_FLAGS), sys_status(0, 0)).ready


def test_other_systems_are_ignored():
    state = Readiness(2)
    for msg in (gps(6), ekf(GOOD_FLAGS), sys_status(PREARM, PREARM)):
        state.update(sent_by(1, msg))
    assert not state.ready and state.fix_type is None


def test_describe_names_what_is_wrong():
    """The timeout message names the failing flags and the last STATUSTEXT."""
    text = M.MAVLink_statustext_message(M.MAV_SEVERITY_CRITICAL, b"PreArm: Need Position Estimate")
    hb = M.MAVLink_heartbeat_message(
        M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 3, 3
    )
    state = state_after(hb, gps(6), ekf(0xA7), sys_status(PREARM, 0), text)
    described = state.describe()
    assert "GPS fix_type 6" in described and "POS_HORIZ_ABS" in described
    assert "CONST_POS_MODE" in described and "pre-arm failing" in described
    assert "Need Position Estimate" in described
    assert Readiness(1, connect_error="refused").describe().startswith("no HEARTBEAT")
