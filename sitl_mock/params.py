"""The parameter protocol, vehicle side: ArduPilot's names, values that describe this mock.

PARAM_REQUEST_READ (by name, or by index), PARAM_REQUEST_LIST and PARAM_SET are
answered with PARAM_VALUE as ArduPilot 4.5 answers them: a read by name comes back
with param_index 65535, a name the vehicle does not have gets no answer at all, and
values are sent as floats with the parameter's own MAV_PARAM_TYPE.

The values are what the mock does, so a ground station's pre-flight check reads the
truth: BATT_CAPACITY is the charge the simulated pack delivers from full to empty
(its voltage falls linearly with the charge, so mAh = ∫ dE / V), the speeds are the
fleet file's and the world's kinematics, and every failsafe is off (the mock has
none: a UAV whose pack empties makes a forced landing). A PARAM_SET is stored and
reported back; it does not change how the mock flies.
"""

from __future__ import annotations

import struct
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock.autopilot import RTL_MIN_ALT_M, Autopilot

__all__ = ["ParamServer", "default_params"]

M = mavlink
INT8, INT16, INT32, REAL32 = (
    M.MAV_PARAM_TYPE_INT8,
    M.MAV_PARAM_TYPE_INT16,
    M.MAV_PARAM_TYPE_INT32,
    M.MAV_PARAM_TYPE_REAL32,
)
BY_NAME_INDEX = 65535  # ArduPilot's param_index of a PARAM_VALUE answering a read by name

Table = dict[str, tuple[float, int]]  # name -> (value, MAV_PARAM_TYPE)


def _f32(value: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", value))[0])


def default_params(autopilot: Autopilot, system_id: int) -> Table:
    """The parameters of `autopilot`'s vehicle, by ArduPilot's names and types."""
    v = autopilot.vehicle
    capacity_mah = v.battery.charge_c(v.battery_j, 1.0, 0.0) / 3.6
    params: Table = {
        "SYSID_THISMAV": (float(system_id), INT16),
        "BATT_CAPACITY": (float(round(capacity_mah)), INT32),
        # No battery failsafe, as ArduPilot's SITL defaults (and the mock has none).
        "BATT_FS_LOW_ACT": (0.0, INT8),
        "BATT_FS_CRT_ACT": (0.0, INT8),
        "BATT_LOW_MAH": (0.0, REAL32),
        "BATT_CRT_MAH": (0.0, REAL32),
        "BATT_LOW_VOLT": (0.0, REAL32),
        "BATT_CRT_VOLT": (0.0, REAL32),
        "FS_GCS_ENABLE": (0.0, INT8),
        "FS_GCS_TIMEOUT": (5.0, REAL32),
        # ArduPilot's fence defaults, disabled.
        "FENCE_ENABLE": (0.0, INT8),
        "FENCE_TYPE": (7.0, INT8),
        "FENCE_RADIUS": (150.0, REAL32),
        "FENCE_ALT_MAX": (100.0, REAL32),
        "FENCE_ACTION": (1.0, INT8),
    }
    if v.is_uav:
        k = autopilot.world.kinematics
        params |= {
            "WPNAV_SPEED": (v.max_speed_mps * 100.0, REAL32),  # the mock cruises at max speed
            "WPNAV_SPEED_UP": (k.climb_mps * 100.0, REAL32),
            "WPNAV_SPEED_DN": (k.descent_mps * 100.0, REAL32),
            "LAND_SPEED": (k.descent_mps * 100.0, INT16),  # it lands at one rate all the way
            "LAND_SPEED_HIGH": (0.0, INT16),
            "RTL_ALT": (RTL_MIN_ALT_M * 100.0, INT32),
        }
    else:
        params |= {
            "WP_SPEED": (v.max_speed_mps, REAL32),
            "CRUISE_SPEED": (v.max_speed_mps, REAL32),
        }
    return {name: (_f32(value), kind) for name, (value, kind) in params.items()}


class ParamServer:
    """Answers one vehicle's parameter messages from its table."""

    def __init__(self, params: Table, send: Callable[[mavlink.MAVLink_message], None]) -> None:
        self.params = dict(params)
        self._names = list(self.params)
        self._send = send

    def handle(self, msg: mavlink.MAVLink_message) -> bool:
        """Answer a PARAM_* message; False if `msg` is not one."""
        msg_id = msg.get_msgId()
        if msg_id == M.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            if msg.param_index >= 0:
                if msg.param_index < len(self._names):
                    self._value(self._names[msg.param_index], msg.param_index)
            elif msg.param_id in self.params:
                self._value(msg.param_id, BY_NAME_INDEX)
        elif msg_id == M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            for index, name in enumerate(self._names):
                self._value(name, index)
        elif msg_id == M.MAVLINK_MSG_ID_PARAM_SET:
            if msg.param_id in self.params:
                kind = self.params[msg.param_id][1]
                self.params[msg.param_id] = (_f32(msg.param_value), kind)
                self._value(msg.param_id, self._names.index(msg.param_id))
        else:
            return False
        return True

    def _value(self, name: str, index: int) -> None:
        value, kind = self.params[name]
        self._send(
            M.MAVLink_param_value_message(name.encode(), value, kind, len(self._names), index)
        )
