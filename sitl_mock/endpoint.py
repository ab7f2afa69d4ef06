"""One vehicle's MAVLink endpoint: its own codec, message dispatch, telemetry and faults.

Each endpoint owns a `pymavlink` MAVLink object (its own parse buffer and
sequence numbers; no module-global dialect state). It ignores messages whose
target_system is neither 0 nor its own, because clients such as MAVSDK send
every vehicle's traffic to every peer.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock.autopilot import Autopilot
from sitl_mock.commands import CommandHandler, decode_command
from sitl_mock.faults import FaultConfig, FaultModel
from sitl_mock.items import ItemReached, MavResult, StatusText
from sitl_mock.mission import MissionServer
from sitl_mock.params import ParamServer, default_params
from sitl_mock.telemetry import TelemetryBuilder, TelemetryScheduler

__all__ = ["Link", "VehicleEndpoint"]

log = logging.getLogger(__name__)

M = mavlink
MAV_COMP_ID_AUTOPILOT1: int = M.MAV_COMP_ID_AUTOPILOT1
# SET_POSITION_TARGET_GLOBAL_INT type_mask bits 0-2: ignore the position.
POSITION_IGNORED: int = (
    M.POSITION_TARGET_TYPEMASK_X_IGNORE
    | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | M.POSITION_TARGET_TYPEMASK_Z_IGNORE
)


class Link(Protocol):
    """A transport the endpoint writes its packets to."""

    def send(self, packets: list[bytes]) -> None: ...


class VehicleEndpoint:
    """The MAVLink face of one simulated vehicle."""

    def __init__(
        self,
        system_id: int,
        autopilot: Autopilot,
        *,
        epoch_s: float,
        faults: FaultModel | None = None,
        rate_hz: float | None = None,
        mission_retry_s: float = 1.5,
        mission_retries: int = 5,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.system_id = system_id
        self.autopilot = autopilot
        self.faults = faults or FaultModel(FaultConfig(), 0, system_id)
        autopilot.ready_at_s = self.faults.config.ekf_ready_s
        self.mav = M.MAVLink(None, srcSystem=system_id, srcComponent=MAV_COMP_ID_AUTOPILOT1)
        self.mav.robust_parsing = True
        self.scheduler = TelemetryScheduler(rate_hz)
        self.builder = TelemetryBuilder(autopilot, autopilot.frame, epoch_s)
        self.mission = MissionServer(
            autopilot,
            self.send,
            self.faults,
            retry_s=mission_retry_s,
            max_retries=mission_retries,
            clock=clock,
        )
        self.params = ParamServer(default_params(autopilot, system_id), self.send)
        self._requested: list[int] = []  # MAV_CMD_REQUEST_MESSAGE: sent right after the ACK
        self.commands = CommandHandler(
            autopilot, self.scheduler, self.builder, self._requested.append, self.send
        )
        self.link: Link | None = None
        self.t = 0.0
        self._outbox: list[mavlink.MAVLink_message] = []
        self._mission_changed_seen = -1
        self.received = 0
        self.dropped_in = 0
        self.dropped_out = 0
        self.bad_packets = 0

    # Inbound ------------------------------------------------------------------

    def receive(self, data: bytes) -> None:
        """Bytes from the link: decode, apply inbound faults and latency, dispatch."""
        try:
            msgs = self.mav.parse_buffer(data) or []
        except M.MAVError as exc:  # a malformed packet is logged and survived
            self.bad_packets += 1
            log.debug("sysid %d: bad packet: %s", self.system_id, exc)
            return
        kept = []
        for msg in msgs:
            if msg.get_msgId() == M.MAVLINK_MSG_ID_BAD_DATA:
                self.bad_packets += 1
                continue
            if self.faults.drop_inbound(self.t):
                self.dropped_in += 1
                continue
            kept.append(msg)
        if not kept:
            return
        latency = self.faults.config.latency_s
        if latency > 0:
            asyncio.get_running_loop().call_later(latency, self._dispatch_all, kept)
        else:
            self._dispatch_all(kept)

    def _dispatch_all(self, msgs: list[mavlink.MAVLink_message]) -> None:
        for msg in msgs:
            self.received += 1
            if self._addressed_to_me(msg):
                self.dispatch(msg)
        self.flush()

    def _addressed_to_me(self, msg: mavlink.MAVLink_message) -> bool:
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.system_id):
            return False
        component = getattr(msg, "target_component", 0)
        return component in (0, MAV_COMP_ID_AUTOPILOT1)

    def dispatch(self, msg: mavlink.MAVLink_message) -> None:
        msg_id = msg.get_msgId()
        if msg_id in (M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT):
            cmd = decode_command(msg)
            result = self.commands.run(cmd)
            self._ack(cmd.command, result, msg)
        elif msg_id == M.MAVLINK_MSG_ID_SET_MODE:
            self._ack(M.MAVLINK_MSG_ID_SET_MODE, self.commands.set_mode_message(msg), msg)
        elif msg_id == M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM:
            rate = msg.req_message_rate if msg.start_stop else 0
            self.scheduler.set_stream(msg.req_stream_id, float(rate))
        elif msg_id == M.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT:
            self._position_target(msg)
        elif not (self.params.handle(msg) or self.mission.handle(msg)):
            return  # HEARTBEAT, TIMESYNC...: not served by this mock
        self._requested_out()

    def _ack(self, command: int, result: MavResult, msg: mavlink.MAVLink_message) -> None:
        self.send(
            M.MAVLink_command_ack_message(
                command, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )
        self._requested_out()

    def _requested_out(self) -> None:
        while self._requested:
            self.send_now(self._requested.pop(0))

    def _position_target(self, msg: mavlink.MAVLink_message) -> None:
        """Guided SET_POSITION_TARGET_GLOBAL_INT: a position goal in GUIDED, no ACK."""
        ap = self.autopilot
        if msg.type_mask & POSITION_IGNORED or ap.custom_mode != ap.guided_mode:
            return
        alt = msg.alt
        if msg.coordinate_frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT):
            alt -= ap.frame.alt0
        ap.reposition(msg.lat_int / 1e7, msg.lon_int / 1e7, alt, -1.0)

    # Outbound -----------------------------------------------------------------

    def send(self, msg: mavlink.MAVLink_message) -> None:
        self._outbox.append(msg)

    def send_now(self, msg_id: int) -> None:
        msg = self.builder.build(msg_id, self.t)
        if msg is not None:
            self.send(msg)

    def tick(self, t: float) -> None:
        """After a world step: notices, MISSION_CURRENT on change, due telemetry, timeouts."""
        self.t = t
        ap = self.autopilot
        for notice in ap.drain_notices():
            if isinstance(notice, StatusText):
                text = notice.text.encode("ascii", "replace")[:50]
                self.send(M.MAVLink_statustext_message(int(notice.severity), text))
            elif isinstance(notice, ItemReached):
                self.send(M.MAVLink_mission_item_reached_message(notice.seq))
        if ap.mission_changed != self._mission_changed_seen:
            self._mission_changed_seen = ap.mission_changed
            self.send_now(M.MAVLINK_MSG_ID_MISSION_CURRENT)
        for msg_id in self.scheduler.due(t):
            self.send_now(msg_id)
        self.mission.poll()
        self.flush()

    def flush(self) -> None:
        """Pack the outbox (faults applied per packet) and write it to the link in one go."""
        if not self._outbox:
            return
        outbox, self._outbox = self._outbox, []
        if self.link is None:
            return
        chunks = []
        for msg in outbox:
            data = msg.pack(self.mav)
            if self.faults.drop_outbound(self.t):
                self.dropped_out += 1
                continue
            chunks.append(data)
        if not chunks:
            return
        latency = self.faults.config.latency_s
        if latency > 0:
            asyncio.get_running_loop().call_later(latency, self._write, chunks)
        else:
            self._write(chunks)

    def _write(self, packets: list[bytes]) -> None:
        if self.link is not None:
            self.link.send(packets)

    def set_faults(self, config: FaultConfig, seed: int = 0) -> None:
        self.faults = FaultModel(config, seed, self.system_id)
        self.mission.faults = self.faults
        self.autopilot.ready_at_s = config.ekf_ready_s
