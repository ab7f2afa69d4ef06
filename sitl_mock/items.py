"""Typed values at the MAVLink edge: commands, mission items, results, notices, landed state.

Every number is pymavlink's (its generated ardupilotmega dialect), never typed in here.

The endpoint turns pymavlink messages into these; the autopilots and the
mission server never look at raw message type strings.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = [
    "Command",
    "ItemReached",
    "LandedState",
    "MavCmd",
    "MavFrame",
    "MavResult",
    "MissionItem",
    "Notice",
    "Severity",
    "StatusText",
    "command_name",
    "has_location",
]

M = mavlink


class MavResult(enum.IntEnum):
    """MAV_RESULT, the result field of COMMAND_ACK."""

    ACCEPTED = M.MAV_RESULT_ACCEPTED
    TEMPORARILY_REJECTED = M.MAV_RESULT_TEMPORARILY_REJECTED
    DENIED = M.MAV_RESULT_DENIED
    UNSUPPORTED = M.MAV_RESULT_UNSUPPORTED
    FAILED = M.MAV_RESULT_FAILED


class Severity(enum.IntEnum):
    """MAV_SEVERITY of STATUSTEXT."""

    EMERGENCY = M.MAV_SEVERITY_EMERGENCY
    ALERT = M.MAV_SEVERITY_ALERT
    CRITICAL = M.MAV_SEVERITY_CRITICAL
    ERROR = M.MAV_SEVERITY_ERROR
    WARNING = M.MAV_SEVERITY_WARNING
    NOTICE = M.MAV_SEVERITY_NOTICE
    INFO = M.MAV_SEVERITY_INFO


class LandedState(enum.IntEnum):
    """MAV_LANDED_STATE, as EXTENDED_SYS_STATE reports it; the world keeps one per vehicle."""

    ON_GROUND = M.MAV_LANDED_STATE_ON_GROUND
    IN_AIR = M.MAV_LANDED_STATE_IN_AIR
    TAKEOFF = M.MAV_LANDED_STATE_TAKEOFF
    LANDING = M.MAV_LANDED_STATE_LANDING


class MavFrame(enum.IntEnum):
    """MAV_FRAME values the mission server accepts."""

    GLOBAL = M.MAV_FRAME_GLOBAL
    MISSION = M.MAV_FRAME_MISSION
    GLOBAL_RELATIVE_ALT = M.MAV_FRAME_GLOBAL_RELATIVE_ALT
    GLOBAL_INT = M.MAV_FRAME_GLOBAL_INT
    GLOBAL_RELATIVE_ALT_INT = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


class MavCmd(enum.IntEnum):
    """The MAV_CMD values this autopilot understands, in missions or commands."""

    NAV_WAYPOINT = M.MAV_CMD_NAV_WAYPOINT
    NAV_LOITER_UNLIM = M.MAV_CMD_NAV_LOITER_UNLIM
    NAV_LOITER_TIME = M.MAV_CMD_NAV_LOITER_TIME
    NAV_RETURN_TO_LAUNCH = M.MAV_CMD_NAV_RETURN_TO_LAUNCH
    NAV_LAND = M.MAV_CMD_NAV_LAND
    NAV_TAKEOFF = M.MAV_CMD_NAV_TAKEOFF
    NAV_DELAY = M.MAV_CMD_NAV_DELAY
    DO_SET_MODE = M.MAV_CMD_DO_SET_MODE
    DO_CHANGE_SPEED = M.MAV_CMD_DO_CHANGE_SPEED
    DO_REPOSITION = M.MAV_CMD_DO_REPOSITION
    DO_SET_MISSION_CURRENT = M.MAV_CMD_DO_SET_MISSION_CURRENT
    MISSION_START = M.MAV_CMD_MISSION_START
    COMPONENT_ARM_DISARM = M.MAV_CMD_COMPONENT_ARM_DISARM
    GET_HOME_POSITION = M.MAV_CMD_GET_HOME_POSITION
    GET_MESSAGE_INTERVAL = M.MAV_CMD_GET_MESSAGE_INTERVAL
    SET_MESSAGE_INTERVAL = M.MAV_CMD_SET_MESSAGE_INTERVAL
    REQUEST_MESSAGE = M.MAV_CMD_REQUEST_MESSAGE
    REQUEST_AUTOPILOT_CAPABILITIES = M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
    BATTERY_RESET = M.MAV_CMD_BATTERY_RESET


def command_name(command: int) -> str:
    """A MAV_CMD by its MAVLink name, e.g. "MAV_CMD_NAV_LAND (21)"; "MAV_CMD 31999" if unknown."""
    entry = M.enums["MAV_CMD"].get(int(command))
    if entry is None or entry.name.endswith("_ENUM_END"):
        return f"MAV_CMD {int(command)}"
    return f"{entry.name} ({int(command)})"


def has_location(command: int) -> bool:
    """Whether MAV_CMD `command` carries a location (common.xml's hasLocation): ArduPilot
    stores a command without one with frame 0 and no coordinates."""
    return bool(getattr(M.enums["MAV_CMD"].get(int(command)), "has_location", False))


MISSION_COMMANDS: frozenset[int] = frozenset(
    {
        MavCmd.NAV_WAYPOINT,
        MavCmd.NAV_LOITER_UNLIM,
        MavCmd.NAV_LOITER_TIME,
        MavCmd.NAV_RETURN_TO_LAUNCH,
        MavCmd.NAV_LAND,
        MavCmd.NAV_TAKEOFF,
        MavCmd.NAV_DELAY,
        MavCmd.DO_CHANGE_SPEED,
    }
)

# NAV commands move the vehicle; MAVLink numbers them up to MAV_CMD_NAV_LAST (95).
NAV_COMMANDS: frozenset[int] = frozenset(c for c in MISSION_COMMANDS if c <= M.MAV_CMD_NAV_LAST)

RELATIVE_FRAMES: frozenset[int] = frozenset(
    {MavFrame.GLOBAL_RELATIVE_ALT, MavFrame.GLOBAL_RELATIVE_ALT_INT}
)
AMSL_FRAMES: frozenset[int] = frozenset({MavFrame.GLOBAL, MavFrame.GLOBAL_INT})


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One MISSION_ITEM_INT (legacy MISSION_ITEM is converted: lat/lon in degE7)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int  # latitude, degE7
    y: int  # longitude, degE7
    z: float  # altitude, metres in `frame`

    @property
    def has_position(self) -> bool:
        return self.x != 0 or self.y != 0


@dataclass(frozen=True, slots=True)
class Command:
    """A COMMAND_LONG or COMMAND_INT, with the position of COMMAND_INT as degrees."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    is_int: bool = False
    frame: int = MavFrame.GLOBAL_RELATIVE_ALT_INT

    def param(self, n: int) -> float:
        """The 1-based parameter, as MAVLink numbers them."""
        return self.params[n - 1]

    @property
    def lat_lon(self) -> tuple[float, float] | None:
        """Latitude and longitude in degrees from params 5 and 6, or None if both are zero."""
        lat, lon = self.params[4], self.params[5]
        if lat == 0.0 and lon == 0.0:
            return None
        if self.is_int:
            return (lat / 1e7, lon / 1e7)
        return (lat, lon)


@dataclass(frozen=True, slots=True)
class StatusText:
    severity: Severity
    text: str


@dataclass(frozen=True, slots=True)
class ItemReached:
    """MISSION_ITEM_REACHED of mission item `seq`."""

    seq: int


Notice = StatusText | ItemReached
