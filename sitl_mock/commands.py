"""COMMAND_LONG / COMMAND_INT -> COMMAND_ACK: every command gets an answer, never silence."""

from __future__ import annotations

import logging
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock.autopilot import Autopilot
from sitl_mock.items import AMSL_FRAMES, Command, MavCmd, MavResult, command_name
from sitl_mock.telemetry import TelemetryBuilder, TelemetryScheduler

__all__ = ["CommandHandler", "decode_command"]

log = logging.getLogger(__name__)

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: int = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def decode_command(msg: mavlink.MAVLink_message) -> Command:
    """A COMMAND_LONG or COMMAND_INT as a typed `Command` (COMMAND_INT x/y stay degE7)."""
    if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_COMMAND_INT:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        return Command(msg.command, params, is_int=True, frame=msg.frame)
    params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
    return Command(msg.command, params)


class CommandHandler:
    """Runs commands against an autopilot, its telemetry and its mission server."""

    def __init__(
        self,
        autopilot: Autopilot,
        scheduler: TelemetryScheduler,
        builder: TelemetryBuilder,
        send_now: Callable[[int], None],
        send: Callable[[mavlink.MAVLink_message], None],
    ) -> None:
        self.autopilot = autopilot
        self.scheduler = scheduler
        self.builder = builder
        self._send_now = send_now
        self._send = send
        self._table: dict[int, Callable[[Command], MavResult]] = {
            MavCmd.COMPONENT_ARM_DISARM: self._arm,
            MavCmd.DO_SET_MODE: self._set_mode,
            MavCmd.NAV_TAKEOFF: lambda c: autopilot.takeoff(c.param(7)),
            MavCmd.NAV_LAND: lambda c: autopilot.land(c.lat_lon),
            MavCmd.NAV_RETURN_TO_LAUNCH: lambda c: autopilot.return_to_launch(),
            MavCmd.MISSION_START: lambda c: autopilot.mission_start(),
            MavCmd.DO_CHANGE_SPEED: lambda c: autopilot.change_speed(c.param(2)),
            MavCmd.DO_REPOSITION: self._reposition,
            MavCmd.DO_SET_MISSION_CURRENT: self._set_mission_current,
            MavCmd.SET_MESSAGE_INTERVAL: self._set_message_interval,
            MavCmd.GET_MESSAGE_INTERVAL: self._get_message_interval,
            MavCmd.REQUEST_MESSAGE: self._request_message,
            MavCmd.GET_HOME_POSITION: self._request(mavlink.MAVLINK_MSG_ID_HOME_POSITION),
            MavCmd.REQUEST_AUTOPILOT_CAPABILITIES: self._request(
                mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            ),
            MavCmd.BATTERY_RESET: self._battery_reset,
        }

    def run(self, cmd: Command) -> MavResult:
        handler = self._table.get(cmd.command)
        if handler is None:
            log.debug("unsupported command %s", command_name(cmd.command))
            return MavResult.UNSUPPORTED
        try:
            return handler(cmd)
        except (ValueError, OverflowError) as exc:  # e.g. NaN parameters
            log.warning("%s failed: %s", command_name(cmd.command), exc)
            return MavResult.FAILED

    def _arm(self, cmd: Command) -> MavResult:
        return self.autopilot.arm(cmd.param(1) >= 0.5, cmd.param(2))

    def _set_mode(self, cmd: Command) -> MavResult:
        # MAV_CMD_DO_SET_MODE: param1 base_mode (needs CUSTOM_MODE_ENABLED), param2 custom_mode.
        if not int(cmd.param(1)) & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return MavResult.UNSUPPORTED
        return self.autopilot.set_mode(int(cmd.param(2)))

    def set_mode_message(self, msg: mavlink.MAVLink_message) -> MavResult:
        """SET_MODE (message 11), acknowledged like ArduPilot with command = 11."""
        if not msg.base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return MavResult.UNSUPPORTED
        return self.autopilot.set_mode(msg.custom_mode)

    def _reposition(self, cmd: Command) -> MavResult:
        # MAV_CMD_DO_REPOSITION: param1 ground speed, params 5-7 lat/lon/alt.
        where = cmd.lat_lon
        if where is None:
            return MavResult.FAILED
        alt = cmd.param(7)
        if cmd.frame in AMSL_FRAMES:
            alt -= self.autopilot.frame.alt0
        return self.autopilot.reposition(where[0], where[1], alt, cmd.param(1))

    def _battery_reset(self, cmd: Command) -> MavResult:
        # MAV_CMD_BATTERY_RESET: param1 battery mask, param2 remaining %. As 4.5.7 SITL: mask
        # bit 0 (1, 0xFF) sets the one pack; any other mask (0, 2) is ACCEPTED and changes
        # nothing, so only telemetry can confirm it.
        mask, percent = int(cmd.param(1)), min(100.0, max(0.0, cmd.param(2)))
        if mask & 1:
            self.autopilot.reset_battery(percent / 100.0)
        return MavResult.ACCEPTED

    def _set_mission_current(self, cmd: Command) -> MavResult:
        ok = self.autopilot.set_current(int(cmd.param(1)))
        self._send_now(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT)
        return MavResult.ACCEPTED if ok else MavResult.DENIED

    def _set_message_interval(self, cmd: Command) -> MavResult:
        # MAV_CMD_SET_MESSAGE_INTERVAL: param1 message id, param2 interval us (-1 off, 0 default).
        msg_id, interval_us = int(cmd.param(1)), cmd.param(2)
        if not self.builder.can_build(msg_id):
            return MavResult.UNSUPPORTED
        if interval_us == 0:
            self.scheduler.reset(msg_id)
        elif interval_us < 0:
            self.scheduler.set_interval(msg_id, None)
        else:
            self.scheduler.set_interval(msg_id, interval_us / 1e6)
        return MavResult.ACCEPTED

    def _get_message_interval(self, cmd: Command) -> MavResult:
        msg_id = int(cmd.param(1))
        if not self.builder.can_build(msg_id):
            return MavResult.UNSUPPORTED
        interval = self.scheduler.intervals.get(msg_id)
        us = -1 if interval is None else round(interval * 1e6)
        self._send(mavlink.MAVLink_message_interval_message(msg_id, us))
        return MavResult.ACCEPTED

    def _request_message(self, cmd: Command) -> MavResult:
        # MAV_CMD_REQUEST_MESSAGE: param1 message id; the message follows the ACK.
        msg_id = int(cmd.param(1))
        if not self.builder.can_build(msg_id):
            return MavResult.UNSUPPORTED
        self._send_now(msg_id)
        return MavResult.ACCEPTED

    def _request(self, msg_id: int) -> Callable[[Command], MavResult]:
        def handler(cmd: Command) -> MavResult:
            self._send_now(msg_id)
            return MavResult.ACCEPTED

        return handler
