"""Typed values decoded at the MAVLink edge: commands, mission items, results and notices.

The endpoint turns pymavlink messages into these; the autopilots and the
mission server never look at raw message type strings.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

__all__ = [
    "Command",
    "ItemReached",
    "MavCmd",
    "MavFrame",
    "MavResult",
    "MissionItem",
    "Notice",
    "Severity",
    "StatusText",
]


class MavResult(enum.IntEnum):
    """MAV_RESULT, the result field of COMMAND_ACK."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class Severity(enum.IntEnum):
    """MAV_SEVERITY of STATUSTEXT."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6


class MavFrame(enum.IntEnum):
    """MAV_FRAME values the mission server accepts."""

    GLOBAL = 0
    MISSION = 2
    GLOBAL_RELATIVE_ALT = 3
    GLOBAL_INT = 5
    GLOBAL_RELATIVE_ALT_INT = 6


class MavCmd(enum.IntEnum):
    """The MAV_CMD values this autopilot understands, in missions or commands."""

    NAV_WAYPOINT = 16
    NAV_LOITER_UNLIM = 17
    NAV_LOITER_TIME = 19
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    NAV_DELAY = 93
    DO_SET_MODE = 176
    DO_CHANGE_SPEED = 178
    DO_REPOSITION = 192
    DO_SET_MISSION_CURRENT = 224
    MISSION_START = 300
    COMPONENT_ARM_DISARM = 400
    GET_HOME_POSITION = 410
    GET_MESSAGE_INTERVAL = 510
    SET_MESSAGE_INTERVAL = 511
    REQUEST_MESSAGE = 512
    REQUEST_AUTOPILOT_CAPABILITIES = 520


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

NAV_COMMANDS: frozenset[int] = frozenset(c for c in MISSION_COMMANDS if c < 100)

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
