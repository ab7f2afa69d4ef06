"""The telemetry rates a link asks its vehicle for, per message and per ArduPilot stream group."""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = ["DATA_STREAM_HZ", "DEFAULT_RATES_HZ", "resolve_rates"]

M = mavlink

# Telemetry the bridge asks for, in Hz of the vehicle's clock (MAV_CMD_SET_MESSAGE_INTERVAL).
DEFAULT_RATES_HZ: Mapping[str | int, float] = MappingProxyType(
    {
        "GLOBAL_POSITION_INT": 4.0,
        "SYS_STATUS": 2.0,
        "EXTENDED_SYS_STATE": 2.0,
        "MISSION_CURRENT": 2.0,
        "BATTERY_STATUS": 1.0,
        "VFR_HUD": 2.0,
        "SYSTEM_TIME": 1.0,
        # Readiness, for the pre-flight report (a fresh SITL port streams neither).
        "GPS_RAW_INT": 1.0,
        "EKF_STATUS_REPORT": 1.0,
    }
)
# REQUEST_DATA_STREAM groups for ArduPilot before 4.0, which ignores SET_MESSAGE_INTERVAL for
# some messages; sent first so the per-message intervals that follow win.
DATA_STREAM_HZ: Mapping[int, int] = MappingProxyType(
    {
        M.MAV_DATA_STREAM_EXTENDED_STATUS: 2,
        M.MAV_DATA_STREAM_POSITION: 4,
        M.MAV_DATA_STREAM_EXTRA1: 4,
        M.MAV_DATA_STREAM_EXTRA2: 2,
        M.MAV_DATA_STREAM_EXTRA3: 1,
    }
)


def resolve_rates(rates: Mapping[str | int, float]) -> dict[int, float]:
    """Message id -> Hz for a `rates_hz` mapping keyed by message name or id."""
    out: dict[int, float] = {}
    for key, hz in rates.items():
        msg_id = key if isinstance(key, int) else getattr(M, f"MAVLINK_MSG_ID_{key.upper()}", None)
        if msg_id is None:
            raise ValueError(f"rates_hz: unknown MAVLink message {key!r}")
        if not hz == hz:  # NaN
            raise ValueError(f"rates_hz.{key}: rate must be a number")
        out[int(msg_id)] = float(hz)
    return out
