"""Telemetry decoded at the edge: MAVLink messages in, one frozen `Telemetry` snapshot out.

`TelemetryState.update(msg)` folds one message into the vehicle's state and
returns the new snapshot, or None for a message it does not use or rejects
(an invalid position is logged and ignored; the rest of the state stands).

Battery energy follows the fleet file's capacity: E = battery_j - 100 *
BATTERY_STATUS.energy_consumed (hJ), falling back to battery_remaining % *
battery_j when the vehicle does not report energy. Mission sequence numbers
are indices into the list the caller uploaded: for a flavour whose mission
item 0 is home (ArduPilot), vehicle seq n is index n - 1 and seq 0 (home) is
None, matching `MissionClient`, which hides the home item.

Readiness is kept as reported, for `preflight` to judge: GPS_RAW_INT's fix type and
satellites, EKF_STATUS_REPORT's flags, and SYS_STATUS's pre-arm health bit.
"""

from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass, field, replace
from typing import Any, TypeVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_bridge.mavlink.autopilot import MAV_AUTOPILOT_INVALID, UNKNOWN, Autopilot, autopilot_for
from gcs_bridge.mavlink.link import MAV_MODE_FLAG_SAFETY_ARMED
from gcs_bridge.mavlink.streams import Message
from vehicle_models.geo import LocalFrame

__all__ = ["BatteryState", "ChargeState", "LandedState", "Telemetry", "TelemetryState"]

log = logging.getLogger(__name__)

M = mavlink
UINT16_UNKNOWN = 65535
UINT8_UNKNOWN = 255
E = TypeVar("E", bound=enum.IntEnum)


class LandedState(enum.IntEnum):
    """MAV_LANDED_STATE of EXTENDED_SYS_STATE."""

    UNDEFINED = M.MAV_LANDED_STATE_UNDEFINED
    ON_GROUND = M.MAV_LANDED_STATE_ON_GROUND
    IN_AIR = M.MAV_LANDED_STATE_IN_AIR
    TAKEOFF = M.MAV_LANDED_STATE_TAKEOFF
    LANDING = M.MAV_LANDED_STATE_LANDING


class ChargeState(enum.IntEnum):
    """MAV_BATTERY_CHARGE_STATE of BATTERY_STATUS."""

    UNDEFINED = M.MAV_BATTERY_CHARGE_STATE_UNDEFINED
    OK = M.MAV_BATTERY_CHARGE_STATE_OK
    LOW = M.MAV_BATTERY_CHARGE_STATE_LOW
    CRITICAL = M.MAV_BATTERY_CHARGE_STATE_CRITICAL
    EMERGENCY = M.MAV_BATTERY_CHARGE_STATE_EMERGENCY
    FAILED = M.MAV_BATTERY_CHARGE_STATE_FAILED
    UNHEALTHY = M.MAV_BATTERY_CHARGE_STATE_UNHEALTHY
    CHARGING = M.MAV_BATTERY_CHARGE_STATE_CHARGING


@dataclass(frozen=True, slots=True)
class BatteryState:
    energy_j: float | None = None
    remaining_pct: float | None = None
    charge_state: ChargeState = ChargeState.UNDEFINED
    voltage_v: float | None = None
    current_a: float | None = None


@dataclass(frozen=True, slots=True)
class Telemetry:
    """One vehicle's state as last reported; None: not reported yet."""

    vehicle_id: str
    autopilot: str = UNKNOWN.name
    time_boot_s: float | None = None  # the vehicle's clock
    position_time_s: float | None = None  # its clock when the position below was measured
    lat: float | None = None
    lon: float | None = None
    alt: float | None = None  # metres above mean sea level
    relative_alt: float | None = None  # metres above home
    x: float | None = None  # local ENU metres (with a LocalFrame)
    y: float | None = None
    ground_speed_mps: float | None = None
    heading_deg: float | None = None
    armed: bool = False
    mode: str = "UNKNOWN"
    landed_state: LandedState = LandedState.UNDEFINED
    battery: BatteryState = field(default_factory=BatteryState)
    mission_current: int | None = None  # index into the uploaded items
    mission_item_reached: int | None = None  # index into the uploaded items
    gps_fix_type: int | None = None  # GPS_RAW_INT.fix_type (GPS_FIX_TYPE: 3 is a 3D fix)
    satellites: int | None = None  # GPS_RAW_INT.satellites_visible
    ekf_flags: int | None = None  # EKF_STATUS_REPORT.flags (EKF_STATUS_FLAGS bits)
    prearm_ok: bool | None = None  # SYS_STATUS MAV_SYS_STATUS_PREARM_CHECK health


class TelemetryState:
    """Folds a vehicle's messages into `Telemetry`.

    `frame` gives local x/y; `battery_j` (the fleet file's capacity) gives energy.
    """

    def __init__(
        self,
        vehicle_id: str,
        *,
        frame: LocalFrame | None = None,
        battery_j: float | None = None,
    ) -> None:
        if battery_j is not None and not battery_j > 0:
            raise ValueError(f"battery_j: must be > 0, got {battery_j}")
        self.frame = frame
        self.battery_j = battery_j
        self.flavour: Autopilot = UNKNOWN
        self.current = Telemetry(vehicle_id)
        self.rejected = 0  # messages with invalid positions
        self._battery_status_seen = False
        self._handlers = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._position,
            M.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self._battery_status,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            M.MAVLINK_MSG_ID_MISSION_CURRENT: self._mission_current,
            M.MAVLINK_MSG_ID_MISSION_ITEM_REACHED: self._item_reached,
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self._system_time,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw,
            M.MAVLINK_MSG_ID_EKF_STATUS_REPORT: self._ekf_status,
        }

    def update(self, msg: Message) -> Telemetry | None:
        """The new snapshot if `msg` was used, else None (not telemetry, or rejected)."""
        handler = self._handlers.get(msg.get_msgId())
        if handler is None:
            return None
        changes = handler(msg)
        if changes is None:
            return None
        self.current = replace(self.current, **changes)
        return self.current

    # Handlers: each returns the changed fields, or None to ignore the message ------------

    def _heartbeat(self, msg: Message) -> dict[str, Any] | None:
        if msg.autopilot == MAV_AUTOPILOT_INVALID:
            return None  # a gimbal, a companion computer, a ground station
        self.flavour = autopilot_for(msg.autopilot, msg.type)
        return {
            "autopilot": self.flavour.name,
            "armed": bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED),
            "mode": self.flavour.mode_name(msg.custom_mode),
        }

    def _position(self, msg: Message) -> dict[str, Any] | None:
        lat, lon = msg.lat / 1e7, msg.lon / 1e7
        problem = _position_problem(lat, lon)
        xy: tuple[float, float] | None = None
        if problem is None and self.frame is not None:
            x, y, _ = self.frame.to_local(lat, lon)
            xy = (x, y)
            if not (math.isfinite(x) and math.isfinite(y)):
                problem = "not projectable"
        if problem is not None:
            self.rejected += 1
            log.debug("%s: position rejected (%s): %s", self.current.vehicle_id, problem, msg)
            return None
        changes: dict[str, Any] = {
            "time_boot_s": msg.time_boot_ms / 1000.0,
            "position_time_s": msg.time_boot_ms / 1000.0,
            "lat": lat,
            "lon": lon,
            "alt": msg.alt / 1000.0,
            "relative_alt": msg.relative_alt / 1000.0,
            "ground_speed_mps": math.hypot(msg.vx, msg.vy) / 100.0,
            "heading_deg": None if msg.hdg == UINT16_UNKNOWN else msg.hdg / 100.0,
        }
        if xy is not None:
            changes["x"], changes["y"] = xy
        return changes

    def _sys_status(self, msg: Message) -> dict[str, Any] | None:
        prearm = _prearm_ok(msg)
        if self._battery_status_seen:
            # BATTERY_STATUS says more; do not let the summary flip-flop with it.
            return None if prearm == self.current.prearm_ok else {"prearm_ok": prearm}
        b = self.current.battery
        pct = None if msg.battery_remaining < 0 else float(msg.battery_remaining)
        battery = replace(
            b,
            remaining_pct=pct,
            energy_j=self._energy(None, pct),
            voltage_v=None if msg.voltage_battery == UINT16_UNKNOWN else msg.voltage_battery / 1e3,
            current_a=None if msg.current_battery < 0 else msg.current_battery / 100.0,
        )
        return {"battery": battery, "prearm_ok": prearm}

    def _battery_status(self, msg: Message) -> dict[str, Any] | None:
        if msg.id != 0:
            return None  # the bridge models one battery per vehicle
        self._battery_status_seen = True
        pct = None if msg.battery_remaining < 0 else float(msg.battery_remaining)
        hj = None if msg.energy_consumed < 0 else msg.energy_consumed
        cells = [mv for mv in msg.voltages if mv != UINT16_UNKNOWN]
        # ArduPilot puts the pack voltage in cell 0 when it does not measure cells: the sum
        # of the reported cells is the pack voltage either way.
        voltage = sum(cells) / 1e3 if cells else None
        battery = BatteryState(
            energy_j=self._energy(hj, pct),
            remaining_pct=pct,
            charge_state=_enum(ChargeState, msg.charge_state, ChargeState.UNDEFINED),
            voltage_v=voltage,
            current_a=None if msg.current_battery == -1 else msg.current_battery / 100.0,
        )
        return {"battery": battery}

    def _energy(self, consumed_hj: int | None, pct: float | None) -> float | None:
        capacity = self.battery_j
        if capacity is None:
            return None
        if consumed_hj is not None:
            energy = capacity - 100.0 * consumed_hj  # energy_consumed is in hJ
        elif pct is not None:
            energy = capacity * pct / 100.0
        else:
            return None
        return min(capacity, max(0.0, energy))

    def _extended_sys_state(self, msg: Message) -> dict[str, Any] | None:
        return {"landed_state": _enum(LandedState, msg.landed_state, LandedState.UNDEFINED)}

    def _index(self, seq: int) -> int | None:
        if self.flavour.home_is_item_0:
            return seq - 1 if seq >= 1 else None
        return seq

    def _mission_current(self, msg: Message) -> dict[str, Any] | None:
        return {"mission_current": self._index(msg.seq)}

    def _item_reached(self, msg: Message) -> dict[str, Any] | None:
        return {"mission_item_reached": self._index(msg.seq)}

    def _system_time(self, msg: Message) -> dict[str, Any] | None:
        return {"time_boot_s": msg.time_boot_ms / 1000.0}

    def _gps_raw(self, msg: Message) -> dict[str, Any] | None:
        sats = None if msg.satellites_visible == UINT8_UNKNOWN else int(msg.satellites_visible)
        return {"gps_fix_type": int(msg.fix_type), "satellites": sats}

    def _ekf_status(self, msg: Message) -> dict[str, Any] | None:
        return {"ekf_flags": int(msg.flags)}


def _prearm_ok(msg: Message) -> bool | None:
    """SYS_STATUS's pre-arm bit: None if the autopilot does not report it."""
    bit = M.MAV_SYS_STATUS_PREARM_CHECK
    if not msg.onboard_control_sensors_present & bit:
        return None
    return bool(msg.onboard_control_sensors_health & bit)


def _position_problem(lat: float, lon: float) -> str | None:
    if not (math.isfinite(lat) and math.isfinite(lon)):
        return "not a number"
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        return "out of range"
    if lat == 0.0 and lon == 0.0:
        return "no fix (0, 0)"  # ArduPilot reports 0, 0 before its first GPS fix
    return None


def _enum(cls: type[E], value: int, default: E) -> E:
    try:
        return cls(value)
    except ValueError:
        return default
