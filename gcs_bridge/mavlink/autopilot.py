"""Autopilot flavours: what differs between ArduCopter, ArduRover, PX4... behind one interface.

A flavour is chosen from a vehicle's HEARTBEAT (`autopilot` and `type`) by
`autopilot_for`, with a generic ArduPilot and an unknown fallback, as in
Skybrush's autopilot registry. It knows the flight mode numbers, how
DO_SET_MODE spells a mode, whether mission item 0 is home, whether the old
REQUEST_DATA_STREAM groups are understood, which mission item message it wants,
what a NAV_LAND with a position does and how PARAM_VALUE carries integers; the
rest of the bridge asks the flavour instead of testing for a vendor.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TypeVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink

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

M = mavlink
MAV_AUTOPILOT_GENERIC: int = M.MAV_AUTOPILOT_GENERIC
MAV_AUTOPILOT_ARDUPILOTMEGA: int = M.MAV_AUTOPILOT_ARDUPILOTMEGA
MAV_AUTOPILOT_INVALID: int = M.MAV_AUTOPILOT_INVALID
MAV_AUTOPILOT_PX4: int = M.MAV_AUTOPILOT_PX4
# MAV_TYPE groups: which ArduPilot firmware a HEARTBEAT.type stands for.
COPTER_TYPES: frozenset[int] = frozenset(
    {
        M.MAV_TYPE_QUADROTOR,
        M.MAV_TYPE_COAXIAL,
        M.MAV_TYPE_HELICOPTER,
        M.MAV_TYPE_HEXAROTOR,
        M.MAV_TYPE_OCTOROTOR,
        M.MAV_TYPE_TRICOPTER,
        M.MAV_TYPE_DODECAROTOR,
        M.MAV_TYPE_DECAROTOR,
        M.MAV_TYPE_GENERIC_MULTIROTOR,
    }
)
ROVER_TYPES: frozenset[int] = frozenset({M.MAV_TYPE_GROUND_ROVER, M.MAV_TYPE_SURFACE_BOAT})
PLANE_TYPES: frozenset[int] = frozenset(  # fixed wing and VTOLs
    {
        M.MAV_TYPE_FIXED_WING,
        M.MAV_TYPE_FLAPPING_WING,
        M.MAV_TYPE_VTOL_DUOROTOR,
        M.MAV_TYPE_VTOL_QUADROTOR,
        M.MAV_TYPE_VTOL_TILTROTOR,
        M.MAV_TYPE_VTOL_RESERVED2,
        M.MAV_TYPE_VTOL_RESERVED3,
        M.MAV_TYPE_VTOL_RESERVED4,
        M.MAV_TYPE_VTOL_RESERVED5,
    }
)
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: int = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
T = TypeVar("T")


def _frozen(mapping: dict[str, T]) -> Mapping[str, T]:
    return MappingProxyType(mapping)


def _ardupilot_modes(enum: str, names: Iterable[str], spelt: Mapping[str, str]) -> dict[str, int]:
    """Mode name -> custom_mode from ardupilotmega.xml's COPTER_MODE / ROVER_MODE / PLANE_MODE.

    `spelt` maps our (MAVProxy's) name to the dialect's where they differ. The dialect's
    enums, not mavutil's mode_mapping_* tables: importing mavutil rewrites os.environ and
    sets a process-wide dialect.
    """
    return {name: int(getattr(M, f"{enum}_{spelt.get(name, name)}")) for name in names}


@dataclass(frozen=True)
class Autopilot:
    """A flavour of autopilot; the default methods are ArduPilot's custom_mode numbering."""

    name: str
    modes: Mapping[str, int] = field(default_factory=dict)
    aliases: Mapping[str, str] = field(default_factory=dict)
    home_is_item_0: bool = False
    hold_mode: str | None = None
    data_streams: bool = False  # understands REQUEST_DATA_STREAM (ArduPilot's stream groups)
    # Answers a legacy MISSION_REQUEST with MISSION_ITEM_INT: ArduPilot 4.5 asks with
    # MISSION_REQUEST yet warns "got MISSION_ITEM; GCS should send MISSION_ITEM_INT" (and
    # float32 degrees lose ~0.2 m); only an autopilot we do not know is answered in kind.
    mission_item_int: bool = False
    # COMMAND_LONG NAV_LAND with a position flies there before landing. ArduCopter's lands
    # where it is (measured on 4.5.7 SITL: 100 m from the point asked for), so the bridge
    # flies it there first (GUIDED + DO_REPOSITION); a flavour that does go there is told
    # the point and left to it.
    land_flies_to_position: bool = False
    land_mode: str | None = None  # the mode NAV_LAND switches to
    rtl_mode: str | None = None  # the mode NAV_RETURN_TO_LAUNCH switches to
    # PARAM_VALUE of an integer parameter carries its bytes in the float (PX4), not its value
    # converted to a float (ArduPilot).
    params_bytewise: bool = False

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

    def known_mode(self, mode: str) -> str | None:
        """The canonical name of `mode` if this flavour has it, else None."""
        name = self.canonical(mode)
        return name if name in self.modes else None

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
_COPTER_MODES = _ardupilot_modes("COPTER_MODE", (
    "STABILIZE", "ACRO", "ALT_HOLD", "AUTO", "GUIDED", "LOITER", "RTL", "CIRCLE", "LAND",
    "DRIFT", "SPORT", "FLIP", "AUTOTUNE", "POSHOLD", "BRAKE", "THROW", "AVOID_ADSB",
    "GUIDED_NOGPS", "SMART_RTL", "FLOWHOLD", "FOLLOW", "ZIGZAG", "SYSTEMID", "AUTOROTATE",
    "AUTO_RTL",
), {})  # fmt: skip
ARDUCOPTER = Autopilot(
    "ArduCopter",
    _frozen(_COPTER_MODES),
    _frozen({"HOLD": "LOITER"}),
    home_is_item_0=True,
    hold_mode="LOITER",
    data_streams=True,
    mission_item_int=True,
    land_mode="LAND",
    rtl_mode="RTL",
)
# Mode::Number of ArduRover (Rover/mode.h).
_ROVER_MODES = _ardupilot_modes("ROVER_MODE", (
    "MANUAL", "ACRO", "STEERING", "HOLD", "LOITER", "FOLLOW", "SIMPLE", "DOCK", "CIRCLE",
    "AUTO", "RTL", "SMART_RTL", "GUIDED", "INITIALISING",
), {"INITIALISING": "INITIALIZING"})  # fmt: skip
ARDUROVER = Autopilot(
    "ArduRover",
    _frozen(_ROVER_MODES),
    home_is_item_0=True,
    hold_mode="HOLD",
    data_streams=True,
    mission_item_int=True,
    rtl_mode="RTL",
)
# Mode::Number of ArduPlane (ArduPlane/mode.h).
_PLANE_MODES = _ardupilot_modes("PLANE_MODE", (
    "MANUAL", "CIRCLE", "STABILIZE", "TRAINING", "ACRO", "FBWA", "FBWB", "CRUISE",
    "AUTOTUNE", "AUTO", "RTL", "LOITER", "TAKEOFF", "AVOID_ADSB", "GUIDED", "QSTABILIZE",
    "QHOVER", "QLOITER", "QLAND", "QRTL", "QAUTOTUNE", "QACRO", "THERMAL",
), {"FBWA": "FLY_BY_WIRE_A", "FBWB": "FLY_BY_WIRE_B"})  # fmt: skip
ARDUPLANE = Autopilot(
    "ArduPlane",
    _frozen(_PLANE_MODES),
    _frozen({"HOLD": "LOITER", "LAND": "QLAND"}),
    home_is_item_0=True,
    hold_mode="LOITER",
    data_streams=True,
    mission_item_int=True,
    rtl_mode="RTL",
)
# Another ArduPilot vehicle (Sub, Blimp, a tracker...): its modes are not ours to guess.
ARDUPILOT = Autopilot("ArduPilot", home_is_item_0=True, data_streams=True, mission_item_int=True)
_PX4_ALIASES = {
    "AUTO": "AUTO.MISSION", "MISSION": "AUTO.MISSION", "HOLD": "AUTO.LOITER",
    "LOITER": "AUTO.LOITER", "GUIDED": "AUTO.LOITER", "RTL": "AUTO.RTL",
    "LAND": "AUTO.LAND", "TAKEOFF": "AUTO.TAKEOFF",
}  # fmt: skip
# PX4_CUSTOM_MAIN_MODE_* and PX4_CUSTOM_SUB_MODE_AUTO_* (src/modules/commander/px4_custom_mode.h).
# No MAVLink XML defines them (pymavlink's mavutil types them in too), so they are typed here.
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
    mission_item_int=True,
    # PX4's Land mode lands where the vehicle is too: "MAV_CMD_NAV_LAND switches to this mode
    # and lands at the current position. Latitude, longitude, and altitude ... are ignored"
    # (PX4 docs, PX4-Autopilot PR #27286), so land_flies_to_position stays False.
    land_mode="AUTO.LAND",
    rtl_mode="AUTO.RTL",
    params_bytewise=True,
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
