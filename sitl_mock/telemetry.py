"""Telemetry: per-message intervals on the simulated clock, and the messages themselves.

Rates follow ArduPilot's stream groups (REQUEST_DATA_STREAM) and can be set per
message with MAV_CMD_SET_MESSAGE_INTERVAL. Every timestamp is simulated time,
so a client can compute rates and durations from the vehicle's own clock.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock.autopilot import Autopilot
from sitl_mock.world import LandedState, SimVehicle
from vehicle_models.geo import LocalFrame

__all__ = ["DEFAULT_STREAM_HZ", "STREAMS", "TelemetryBuilder", "TelemetryScheduler"]

M = mavlink
STREAMS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (
        M.MAVLINK_MSG_ID_SYS_STATUS,
        M.MAVLINK_MSG_ID_GPS_RAW_INT,
        M.MAVLINK_MSG_ID_MISSION_CURRENT,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    ),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (
        M.MAVLINK_MSG_ID_SYSTEM_TIME,
        M.MAVLINK_MSG_ID_BATTERY_STATUS,
        M.MAVLINK_MSG_ID_HOME_POSITION,
        M.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
    ),
}
# Rates of a SITL vehicle after a GCS stream request (MAVProxy's defaults), in Hz.
DEFAULT_STREAM_HZ: dict[int, float] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: 2.0,
    M.MAV_DATA_STREAM_POSITION: 4.0,
    M.MAV_DATA_STREAM_EXTRA1: 4.0,
    M.MAV_DATA_STREAM_EXTRA2: 4.0,
    M.MAV_DATA_STREAM_EXTRA3: 1.0,
}

SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY
    | M.MAV_SYS_STATUS_PREARM_CHECK
)
CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
# EKF_STATUS_REPORT.flags of 4.5.7 SITL before its EKF uses GPS, and once it does.
EKF_FLAGS_BOOTING = 0xA7
# ATTITUDE | VELOCITY_HORIZ | VELOCITY_VERT | POS_HORIZ_REL | POS_HORIZ_ABS | POS_VERT_ABS
# | PRED_POS_HORIZ_REL | PRED_POS_HORIZ_ABS: what 4.5.7 SITL reports once "EKF3 IMU0 is using GPS".
EKF_FLAGS_READY = 0x33F
FLIGHT_SW_VERSION = (4 << 24) | (5 << 16) | (0 << 8) | M.FIRMWARE_VERSION_TYPE_OFFICIAL  # 4.5.0
UINT16_MAX = 65535


class TelemetryScheduler:
    """Which messages are due at simulated time `t`, each at its own interval."""

    def __init__(self, rate_hz: float | None = None) -> None:
        self.intervals: dict[int, float] = {M.MAVLINK_MSG_ID_HEARTBEAT: 1.0}
        self._next: dict[int, float] = {}
        for stream, hz in DEFAULT_STREAM_HZ.items():
            self.set_stream(stream, rate_hz if rate_hz is not None else hz)
        self.defaults = dict(self.intervals)

    def set_interval(self, msg_id: int, interval_s: float | None) -> None:
        """Send `msg_id` every `interval_s` simulated seconds; None stops it."""
        if interval_s is None or interval_s <= 0:
            self.intervals.pop(msg_id, None)
            self._next.pop(msg_id, None)
            return
        self.intervals[msg_id] = interval_s
        self._next.pop(msg_id, None)  # due at once, then every interval

    def reset(self, msg_id: int) -> None:
        self.set_interval(msg_id, self.defaults.get(msg_id))

    def set_stream(self, stream_id: int, rate_hz: float) -> None:
        """REQUEST_DATA_STREAM: every message of the group (0: all groups) at `rate_hz`."""
        groups = (
            STREAMS.values() if stream_id == M.MAV_DATA_STREAM_ALL else [STREAMS.get(stream_id, ())]
        )
        interval = 1.0 / rate_hz if rate_hz > 0 else None
        for group in groups:
            for msg_id in group:
                self.set_interval(msg_id, interval)

    def due(self, t: float) -> list[int]:
        """Messages due at `t`; a message sends at most once per call, its average rate is exact."""
        out = []
        for msg_id, interval in self.intervals.items():
            nxt = self._next.get(msg_id)
            if nxt is None or t >= nxt:
                out.append(msg_id)
                # Keep the phase, so the long-run rate is exact; skip missed slots after a stall.
                base = t if nxt is None or t - nxt > interval else nxt
                self._next[msg_id] = base + interval
        return out


class TelemetryBuilder:
    """Builds the vehicle's telemetry messages from the world state at simulated time `t`."""

    def __init__(self, autopilot: Autopilot, frame: LocalFrame, epoch_s: float) -> None:
        self.autopilot = autopilot
        self.frame = frame
        self.epoch_s = epoch_s  # wall-clock UNIX time of simulated t = 0
        self._geo_key: tuple[float, float] | None = None
        self._geo: tuple[float, float] = (0.0, 0.0)
        self._builders = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self.gps_raw_int,
            M.MAVLINK_MSG_ID_MISSION_CURRENT: self.mission_current,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position_int,
            M.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            M.MAVLINK_MSG_ID_VFR_HUD: self.vfr_hud,
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self.system_time,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self.battery_status,
            M.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
            M.MAVLINK_MSG_ID_EKF_STATUS_REPORT: self.ekf_status_report,
        }

    def can_build(self, msg_id: int) -> bool:
        return msg_id in self._builders

    def build(self, msg_id: int, t: float) -> mavlink.MAVLink_message | None:
        builder = self._builders.get(msg_id)
        return None if builder is None else builder(t)

    @property
    def v(self) -> SimVehicle:
        return self.autopilot.vehicle

    def _latlon_e7(self) -> tuple[int, int]:
        v = self.v
        key = (v.x, v.y)
        if key != self._geo_key:
            lat, lon, _ = self.frame.to_geodetic(v.x, v.y)
            self._geo_key, self._geo = key, (lat, lon)
        return round(self._geo[0] * 1e7), round(self._geo[1] * 1e7)

    @staticmethod
    def _ms(t: float) -> int:
        return int(t * 1000.0) & 0xFFFFFFFF

    def _system_status(self) -> int:
        v = self.v
        if v.empty or v.stranded:
            return int(M.MAV_STATE_CRITICAL)
        return int(M.MAV_STATE_ACTIVE if self.autopilot.armed else M.MAV_STATE_STANDBY)

    def heartbeat(self, t: float) -> mavlink.MAVLink_message:
        ap = self.autopilot
        return M.MAVLink_heartbeat_message(
            ap.mav_type, M.MAV_AUTOPILOT_ARDUPILOTMEGA, ap.base_mode, ap.custom_mode,
            self._system_status(), 3,  # mavlink_version: always 3
        )  # fmt: skip

    def _battery_numbers(self) -> tuple[int, int, int]:
        """(voltage mV, current cA, remaining %): V * I equals the power drawn."""
        v = self.v
        volts = v.battery.voltage(v.soc)
        current_ca = round(100.0 * v.power_w / volts)
        return round(volts * 1000.0), max(-32768, min(32767, current_ca)), round(100.0 * v.soc)

    def sys_status(self, t: float) -> mavlink.MAVLink_message:
        mv, ca, pct = self._battery_numbers()
        health = SENSORS & ~M.MAV_SYS_STATUS_SENSOR_BATTERY if self.v.empty else SENSORS
        if not self.autopilot.ready:
            health &= ~(M.MAV_SYS_STATUS_PREARM_CHECK | M.MAV_SYS_STATUS_SENSOR_GPS)
        return M.MAVLink_sys_status_message(
            SENSORS, SENSORS, health, 200, mv, ca, pct, 0, 0, 0, 0, 0, 0,
        )  # fmt: skip

    def battery_status(self, t: float) -> mavlink.MAVLink_message:
        v = self.v
        mv, ca, pct = self._battery_numbers()
        voltages = [min(mv, UINT16_MAX - 1)] + [UINT16_MAX] * 9  # total voltage in cell 0
        # energy_consumed in hJ: a client computes E = battery_j - 100 * energy_consumed.
        hj = round((v.battery_j - v.energy_j) / 100.0)
        mah = round(v.consumed_c / 3.6)
        remaining_s = int(v.energy_j / v.power_w) if v.power_w > 1.0 else 0
        return M.MAVLink_battery_status_message(
            0, M.MAV_BATTERY_FUNCTION_ALL, v.battery.chemistry, 32767, voltages, ca, mah, hj, pct,
            remaining_s, self._charge_state(), (0, 0, 0, 0), 0, 0,
        )  # fmt: skip

    def _charge_state(self) -> int:
        v = self.v
        soc = v.soc
        if v.charging:
            state = M.MAV_BATTERY_CHARGE_STATE_CHARGING
        elif soc <= 0.05:
            state = M.MAV_BATTERY_CHARGE_STATE_EMERGENCY
        elif soc <= 0.10:
            state = M.MAV_BATTERY_CHARGE_STATE_CRITICAL
        elif soc <= 0.20:
            state = M.MAV_BATTERY_CHARGE_STATE_LOW
        else:
            state = M.MAV_BATTERY_CHARGE_STATE_OK
        return int(state)

    def global_position_int(self, t: float) -> mavlink.MAVLink_message:
        v = self.v
        lat, lon = self._latlon_e7()
        alt_mm = round((self.frame.alt0 + v.z) * 1000.0)
        # GLOBAL_POSITION_INT velocities are NED cm/s; the world is ENU.
        return M.MAVLink_global_position_int_message(
            self._ms(t), lat, lon, alt_mm, round(v.z * 1000.0),
            round(v.vy * 100.0), round(v.vx * 100.0), round(-v.vz * 100.0),
            round(v.heading_deg * 100.0) % 36000,
        )  # fmt: skip

    def gps_raw_int(self, t: float) -> mavlink.MAVLink_message:
        v = self.v
        lat, lon = self._latlon_e7()
        ready = self.autopilot.ready
        fix = M.GPS_FIX_TYPE_3D_FIX if ready else M.GPS_FIX_TYPE_NO_FIX
        return M.MAVLink_gps_raw_int_message(
            int(t * 1e6), fix, lat, lon, round((self.frame.alt0 + v.z) * 1000.0),
            121, 200, round(v.ground_speed_mps * 100.0), round(v.heading_deg * 100.0) % 36000,
            10 if ready else 0,
        )  # fmt: skip

    def ekf_status_report(self, t: float) -> mavlink.MAVLink_message:
        flags = EKF_FLAGS_READY if self.autopilot.ready else EKF_FLAGS_BOOTING
        return M.MAVLink_ekf_status_report_message(flags, 0.02, 0.02, 0.02, 0.02, 0.0, 0.0)

    def attitude(self, t: float) -> mavlink.MAVLink_message:
        yaw = math.radians(self.v.heading_deg)
        yaw = yaw - 2 * math.pi if yaw > math.pi else yaw
        return M.MAVLink_attitude_message(self._ms(t), 0.0, 0.0, yaw, 0.0, 0.0, 0.0)

    def vfr_hud(self, t: float) -> mavlink.MAVLink_message:
        v = self.v
        gs = v.ground_speed_mps
        throttle = 0 if v.on_ground and v.is_uav else min(100, round(100 * gs / v.max_speed_mps))
        return M.MAVLink_vfr_hud_message(
            gs, gs, round(v.heading_deg) % 360, throttle, self.frame.alt0 + v.z, v.vz
        )

    def extended_sys_state(self, t: float) -> mavlink.MAVLink_message:
        v = self.v
        state = v.landed_state if v.is_uav else LandedState.ON_GROUND
        return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, int(state))

    def home_position(self, t: float) -> mavlink.MAVLink_message:
        lat, lon, alt = self.autopilot.home
        return M.MAVLink_home_position_message(
            round(lat * 1e7), round(lon * 1e7), round(alt * 1000.0), 0.0, 0.0, 0.0,
            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(t * 1e6),
        )  # fmt: skip

    def system_time(self, t: float) -> mavlink.MAVLink_message:
        return M.MAVLink_system_time_message(int((self.epoch_s + t) * 1e6), self._ms(t))

    def mission_current(self, t: float) -> mavlink.MAVLink_message:
        ap = self.autopilot
        total = len(ap.mission)
        in_auto = 1 if ap.custom_mode == ap.auto_mode else 2  # mission_mode: 2 is suspended
        return M.MAVLink_mission_current_message(ap.current_seq, total, ap.mission_state, in_auto)

    def autopilot_version(self, t: float) -> mavlink.MAVLink_message:
        zeros = [0] * 8
        return M.MAVLink_autopilot_version_message(
            CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, zeros, zeros, zeros, 0, 0, 0,
        )  # fmt: skip
