"""Autopilot flavours: what differs between ArduCopter, ArduRover, PX4... behind one interface.

A flavour is chosen from a vehicle's HEARTBEAT (`autopilot` and `type`) by
`autopilot_for`, with a generic ArduPilot and an unknown fallback, as in
Skybrush's autopilot registry. It knows the flight mode numbers, how
DO_SET_MODE spells a mode, whether mission item 0 is home, and whether the
old REQUEST_DATA_STREAM groups are understood; the rest of the bridge asks
the flavour instead of testing for a vendor.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TypeVar

__all__ = [
    "ARDUCOPTER",
    "ARDUPILOT",
    "ARDUPLANE",
    "ARDUROVER",
    "PX4",
    "UNKNOWN",
    "Autopilot",
    "autopilot_for",
]

# MAV_AUTOPILOT
MAV_AUTOPILOT_GENERIC = 0
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_PX4 = 12
# MAV_TYPE groups
COPTER_TYPES = frozenset({2, 3, 4, 13, 14, 15, 29, 35, 43})  # quad, coax, heli, hexa, ...
ROVER_TYPES = frozenset({10, 11})  # ground rover, surface boat
PLANE_TYPES = frozenset({1, 16, 19, 20, 21, 22, 23, 24, 25})  # fixed wing and VTOLs
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
T = TypeVar("T")


def _frozen(mapping: dict[str, T]) -> Mapping[str, T]:
    return MappingProxyType(mapping)


@dataclass(frozen=True)
class Autopilot:
    """A flavour of autopilot; the default methods are ArduPilot's custom_mode numbering."""

    name: str
    modes: Mapping[str, int] = field(default_factory=dict)
    aliases: Mapping[str, str] = field(default_factory=dict)
    home_is_item_0: bool = False
    hold_mode: str | None = None
    data_streams: bool = False  # understands REQUEST_DATA_STREAM (ArduPilot's stream groups)

    def canonical(self, mode: str) -> str:
        upper = mode.strip().upper()
        return self.aliases.get(upper, upper)

    def custom_mode(self, mode: str) -> int | None:
        """The HEARTBEAT custom_mode of `mode` (aliases allowed), None if there is none."""
        return self.modes.get(self.canonical(mode))

    def set_mode_params(self, mode: str) -> tuple[float, float, float] | None:
        """MAV_CMD_DO_SET_MODE params 1-3 for `mode`, None if this autopilot has no such mode."""
        number = self.custom_mode(mode)
        if number is None:
            return None
        return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(number), 0.0)

    def mode_name(self, custom_mode: int) -> str:
        """The name of a HEARTBEAT custom_mode; `MODE(n)` for numbers this flavour does not know."""
        for name, number in self.modes.items():
            if number == custom_mode:
                return name
        return f"MODE({custom_mode})"


@dataclass(frozen=True)
class Px4Autopilot(Autopilot):
    """PX4: custom_mode packs main mode in byte 2 and sub mode in byte 3 (px4_custom_mode.h)."""

    def set_mode_params(self, mode: str) -> tuple[float, float, float] | None:
        number = self.custom_mode(mode)
        if number is None:
            return None
        main, sub = (number >> 16) & 0xFF, (number >> 24) & 0xFF
        return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub))

    def mode_name(self, custom_mode: int) -> str:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        if main != _PX4_AUTO:
            sub = 0  # only AUTO has sub modes; others may carry stale bits
        return super().mode_name(_px4(main, sub))


def _px4(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


_PX4_AUTO = 4

# Mode::Number of ArduCopter (ArduCopter/mode.h).
_COPTER_MODES = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5,
    "RTL": 6, "CIRCLE": 7, "LAND": 9, "DRIFT": 11, "SPORT": 13, "FLIP": 14,
    "AUTOTUNE": 15, "POSHOLD": 16, "BRAKE": 17, "THROW": 18, "AVOID_ADSB": 19,
    "GUIDED_NOGPS": 20, "SMART_RTL": 21, "FLOWHOLD": 22, "FOLLOW": 23, "ZIGZAG": 24,
    "SYSTEMID": 25, "AUTOROTATE": 26, "AUTO_RTL": 27,
}  # fmt: skip
ARDUCOPTER = Autopilot(
    "ArduCopter",
    _frozen(_COPTER_MODES),
    _frozen({"HOLD": "LOITER"}),
    home_is_item_0=True,
    hold_mode="LOITER",
    data_streams=True,
)
# Mode::Number of ArduRover (Rover/mode.h).
_ROVER_MODES = {
    "MANUAL": 0, "ACRO": 1, "STEERING": 3, "HOLD": 4, "LOITER": 5, "FOLLOW": 6,
    "SIMPLE": 7, "DOCK": 8, "CIRCLE": 9, "AUTO": 10, "RTL": 11, "SMART_RTL": 12,
    "GUIDED": 15, "INITIALISING": 16,
}  # fmt: skip
ARDUROVER = Autopilot(
    "ArduRover",
    _frozen(_ROVER_MODES),
    home_is_item_0=True,
    hold_mode="HOLD",
    data_streams=True,
)
# Mode::Number of ArduPlane (ArduPlane/mode.h).
_PLANE_MODES = {
    "MANUAL": 0, "CIRCLE": 1, "STABILIZE": 2, "TRAINING": 3, "ACRO": 4, "FBWA": 5,
    "FBWB": 6, "CRUISE": 7, "AUTOTUNE": 8, "AUTO": 10, "RTL": 11, "LOITER": 12,
    "TAKEOFF": 13, "AVOID_ADSB": 14, "GUIDED": 15, "QSTABILIZE": 17, "QHOVER": 18,
    "QLOITER": 19, "QLAND": 20, "QRTL": 21, "QAUTOTUNE": 22, "QACRO": 23,
    "THERMAL": 24,
}  # fmt: skip
ARDUPLANE = Autopilot(
    "ArduPlane",
    _frozen(_PLANE_MODES),
    _frozen({"HOLD": "LOITER", "LAND": "QLAND"}),
    home_is_item_0=True,
    hold_mode="LOITER",
    data_streams=True,
)
# Another ArduPilot vehicle (Sub, Blimp, a tracker...): its modes are not ours to guess.
ARDUPILOT = Autopilot("ArduPilot", home_is_item_0=True, data_streams=True)
_PX4_ALIASES = {
    "AUTO": "AUTO.MISSION", "MISSION": "AUTO.MISSION", "HOLD": "AUTO.LOITER",
    "LOITER": "AUTO.LOITER", "GUIDED": "AUTO.LOITER", "RTL": "AUTO.RTL",
    "LAND": "AUTO.LAND", "TAKEOFF": "AUTO.TAKEOFF",
}  # fmt: skip
# PX4_CUSTOM_MAIN_MODE_* and PX4_CUSTOM_SUB_MODE_AUTO_* (src/modules/commander/px4_custom_mode.h).
_PX4_MODES = {
    "MANUAL": _px4(1), "ALTCTL": _px4(2), "POSCTL": _px4(3),
    "AUTO.READY": _px4(4, 1), "AUTO.TAKEOFF": _px4(4, 2), "AUTO.LOITER": _px4(4, 3),
    "AUTO.MISSION": _px4(4, 4), "AUTO.RTL": _px4(4, 5), "AUTO.LAND": _px4(4, 6),
    "AUTO.FOLLOW_TARGET": _px4(4, 8), "AUTO.PRECLAND": _px4(4, 9), "ACRO": _px4(5),
    "OFFBOARD": _px4(6), "STABILIZED": _px4(7),
}  # fmt: skip
PX4 = Px4Autopilot(
    "PX4",
    _frozen(_PX4_MODES),
    # PX4 flies DO_REPOSITION in Hold, so the bridge's GUIDED is AUTO.LOITER there.
    _frozen(_PX4_ALIASES),
    home_is_item_0=False,
    hold_mode="AUTO.LOITER",
)
UNKNOWN = Autopilot("Unknown")


def autopilot_for(autopilot: int, mav_type: int) -> Autopilot:
    """The flavour of a vehicle that sends HEARTBEAT.autopilot = `autopilot`, .type = `mav_type`."""
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        if mav_type in COPTER_TYPES:
            return ARDUCOPTER
        if mav_type in ROVER_TYPES:
            return ARDUROVER
        if mav_type in PLANE_TYPES:
            return ARDUPLANE
        return ARDUPILOT
    if autopilot == MAV_AUTOPILOT_PX4:
        return PX4
    return UNKNOWN
