"""The MAVLink mission microservice, vehicle side (as ArduPilot 4.5 serves it).

Upload: MISSION_COUNT -> MISSION_REQUEST (seq; the legacy request, as ArduPilot 4.5
asks) -> MISSION_ITEM_INT / MISSION_ITEM -> ... -> MISSION_ACK. A legacy MISSION_ITEM
is accepted with a warning, once per upload, in ArduPilot's words: "got MISSION_ITEM;
GCS should send MISSION_ITEM_INT". An item that does not arrive within `retry_s`
(wall clock) is requested again, up to `max_retries` times, then the upload is
cancelled with MAV_MISSION_OPERATION_CANCELLED.

Download: MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT ->
MISSION_ITEM_INT ... <- MISSION_ACK (a legacy MISSION_REQUEST gets MISSION_ITEM and
ArduPilot's "got MISSION_REQUEST; use MISSION_REQUEST_INT!", once per download).

Stored as ArduPilot stores it (measured on 4.5.7 SITL): a command without a location
(DO_CHANGE_SPEED, NAV_DELAY...) keeps no frame and no coordinates and comes back
with frame 0 (MAV_FRAME_GLOBAL), x = y = z = 0; parameters are the float32 the wire
carried. Item 0 is home: downloaded as the current home (frame 0, altitude above
mean sea level) and ignored on upload.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock.autopilot import Autopilot
from sitl_mock.faults import FaultModel
from sitl_mock.items import (
    MISSION_COMMANDS,
    MavCmd,
    MavFrame,
    MissionItem,
    Severity,
    has_location,
)

__all__ = ["MissionAck", "MissionServer"]

log = logging.getLogger(__name__)

M = mavlink
MISSION_TYPE_MISSION: int = M.MAV_MISSION_TYPE_MISSION
MISSION_TYPE_FENCE: int = M.MAV_MISSION_TYPE_FENCE
MISSION_TYPE_RALLY: int = M.MAV_MISSION_TYPE_RALLY
POSITION_FRAMES = frozenset(
    {
        MavFrame.GLOBAL,
        MavFrame.GLOBAL_RELATIVE_ALT,
        MavFrame.GLOBAL_INT,
        MavFrame.GLOBAL_RELATIVE_ALT_INT,
    }
)
INT_FRAME = {
    MavFrame.GLOBAL: MavFrame.GLOBAL_INT,
    MavFrame.GLOBAL_RELATIVE_ALT: MavFrame.GLOBAL_RELATIVE_ALT_INT,
}
FLOAT_FRAME = {v: k for k, v in INT_FRAME.items()}  # legacy MISSION_ITEM spells them so
# ArduPilot's words (GCS_Common.cpp, 4.5), each said once per transfer.
LEGACY_ITEM_WARNING = "got MISSION_ITEM; GCS should send MISSION_ITEM_INT"
LEGACY_REQUEST_WARNING = "got MISSION_REQUEST; use MISSION_REQUEST_INT!"


class MissionAck:
    """MAV_MISSION_RESULT values sent in MISSION_ACK."""

    ACCEPTED: int = M.MAV_MISSION_ACCEPTED
    ERROR: int = M.MAV_MISSION_ERROR
    UNSUPPORTED_FRAME: int = M.MAV_MISSION_UNSUPPORTED_FRAME
    UNSUPPORTED: int = M.MAV_MISSION_UNSUPPORTED
    NO_SPACE: int = M.MAV_MISSION_NO_SPACE
    INVALID_SEQUENCE: int = M.MAV_MISSION_INVALID_SEQUENCE
    DENIED: int = M.MAV_MISSION_DENIED
    OPERATION_CANCELLED: int = M.MAV_MISSION_OPERATION_CANCELLED


Send = Callable[[mavlink.MAVLink_message], None]


@dataclass(slots=True)
class _Upload:
    count: int
    peer: tuple[int, int]
    items: list[MissionItem] = field(default_factory=list)
    last_io: float = 0.0
    retries: int = 0
    warned: bool = False  # about a legacy MISSION_ITEM

    @property
    def expected(self) -> int:
        return len(self.items)


class MissionServer:
    """Mission upload/download/clear/set-current for one vehicle's autopilot."""

    def __init__(
        self,
        autopilot: Autopilot,
        send: Send,
        faults: FaultModel,
        *,
        max_items: int = 700,
        retry_s: float = 1.5,
        max_retries: int = 5,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.autopilot = autopilot
        self._send = send
        self.faults = faults
        self.max_items = max_items
        self.retry_s = retry_s
        self.max_retries = max_retries
        self._clock = clock
        self._upload: _Upload | None = None
        self._last_upload: tuple[tuple[int, int], int] | None = None  # peer, count
        self._download_warned = False  # about a legacy MISSION_REQUEST, this download
        self.rerequests = 0  # how many items were requested again (for tests and logs)

    @property
    def uploading(self) -> bool:
        return self._upload is not None

    # Replies ----------------------------------------------------------------

    def _ack(
        self, peer: tuple[int, int], result: int, mission_type: int = MISSION_TYPE_MISSION
    ) -> None:
        self._send(mavlink.MAVLink_mission_ack_message(peer[0], peer[1], result, mission_type))

    def _request(self, up: _Upload) -> None:
        up.last_io = self._clock()
        # ArduPilot 4.5 asks for upload items with the legacy MISSION_REQUEST.
        self._send(
            mavlink.MAVLink_mission_request_message(
                up.peer[0], up.peer[1], up.expected, MISSION_TYPE_MISSION
            )
        )

    # Dispatch ---------------------------------------------------------------

    def handle(self, msg: mavlink.MAVLink_message) -> bool:
        """Handle a mission message addressed to this vehicle; False if it is not one."""
        handler = self._handlers.get(msg.get_msgId())
        if handler is None:
            return False
        handler(self, msg, (msg.get_srcSystem(), msg.get_srcComponent()))
        return True

    def poll(self) -> None:
        """Re-request an item that did not arrive in time; cancel after `max_retries`."""
        up = self._upload
        if up is None or self._clock() - up.last_io < self.retry_s:
            return
        up.retries += 1
        if up.retries > self.max_retries:
            log.warning("mission upload timed out at item %d of %d", up.expected, up.count)
            self._upload = None
            self._ack(up.peer, MissionAck.OPERATION_CANCELLED)
            return
        self.rerequests += 1
        self._request(up)

    # Upload -------------------------------------------------------------------

    def _on_count(self, msg: mavlink.MAVLink_message, peer: tuple[int, int]) -> None:
        mission_type = getattr(msg, "mission_type", MISSION_TYPE_MISSION)
        if mission_type != MISSION_TYPE_MISSION:
            self._ack(peer, MissionAck.UNSUPPORTED, mission_type)
            return
        if self._upload is not None and self._upload.peer != peer:
            self._ack(peer, MissionAck.DENIED)  # another GCS is uploading
            return
        self._upload = None
        if self.faults.reject_upload():
            self._ack(peer, MissionAck.ERROR)
            return
        if msg.count > self.max_items:
            self._ack(peer, MissionAck.NO_SPACE)
            return
        if msg.count == 0:
            self._finish(peer, [])
            return
        self._upload = _Upload(msg.count, peer)
        self._request(self._upload)

    def _on_item(self, msg: mavlink.MAVLink_message, peer: tuple[int, int]) -> None:
        mission_type = getattr(msg, "mission_type", MISSION_TYPE_MISSION)
        up = self._upload
        if up is None:
            if self._last_upload == (peer, msg.seq + 1):
                self._ack(peer, MissionAck.ACCEPTED)  # our final ACK was lost: say it again
            else:
                self._ack(peer, MissionAck.ERROR, mission_type)
            return
        if mission_type != MISSION_TYPE_MISSION or peer != up.peer:
            self._ack(peer, MissionAck.UNSUPPORTED if peer == up.peer else MissionAck.DENIED)
            return
        if msg.seq < up.expected:
            self._request(up)  # a repeat of an item we have: ask for the one we need
            return
        if msg.seq > up.expected:
            self._ack(peer, MissionAck.INVALID_SEQUENCE)
            self._request(up)
            return
        if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_MISSION_ITEM and not up.warned:
            up.warned = True
            self.autopilot.say(LEGACY_ITEM_WARNING, Severity.WARNING)
        item = _decode_item(msg)
        problem = _check_item(item)
        if problem is not None:
            self._upload = None
            self._ack(peer, problem)
            return
        up.items.append(_stored(item))
        up.retries = 0
        if up.expected == up.count:
            self._finish(peer, up.items)
        else:
            self._request(up)

    def _finish(self, peer: tuple[int, int], items: list[MissionItem]) -> None:
        self._upload = None
        self._last_upload = (peer, len(items))
        self.autopilot.replace_mission(items)
        self._ack(peer, MissionAck.ACCEPTED)
        self.autopilot.say(f"Flight plan received ({len(items)} items)")

    # Download, clear, set current -------------------------------------------------

    def _on_request_list(self, msg: mavlink.MAVLink_message, peer: tuple[int, int]) -> None:
        mission_type = getattr(msg, "mission_type", MISSION_TYPE_MISSION)
        if mission_type in (MISSION_TYPE_FENCE, MISSION_TYPE_RALLY):
            self._send(mavlink.MAVLink_mission_count_message(peer[0], peer[1], 0, mission_type))
        elif mission_type != MISSION_TYPE_MISSION:
            self._ack(peer, MissionAck.UNSUPPORTED, mission_type)
        else:
            self._download_warned = False
            count = max(1, len(self.autopilot.mission))
            self._send(
                mavlink.MAVLink_mission_count_message(peer[0], peer[1], count, MISSION_TYPE_MISSION)
            )

    def _on_request(self, msg: mavlink.MAVLink_message, peer: tuple[int, int]) -> None:
        mission_type = getattr(msg, "mission_type", MISSION_TYPE_MISSION)
        if mission_type != MISSION_TYPE_MISSION:
            self._ack(peer, MissionAck.UNSUPPORTED, mission_type)
            return
        items = self.download_items()
        if not 0 <= msg.seq < len(items):
            self._ack(peer, MissionAck.INVALID_SEQUENCE)
            return
        it = items[msg.seq]
        current = int(it.seq == self.autopilot.current_seq)
        if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_MISSION_REQUEST:
            if not self._download_warned:
                self._download_warned = True
                self.autopilot.say(LEGACY_REQUEST_WARNING, Severity.WARNING)
            legacy_frame = FLOAT_FRAME.get(it.frame, it.frame)
            reply: mavlink.MAVLink_message = mavlink.MAVLink_mission_item_message(
                peer[0], peer[1], it.seq, legacy_frame, it.command, current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x / 1e7, it.y / 1e7, it.z,
                MISSION_TYPE_MISSION,
            )  # fmt: skip
        else:
            reply = mavlink.MAVLink_mission_item_int_message(
                peer[0], peer[1], it.seq, it.frame, it.command, current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
                MISSION_TYPE_MISSION,
            )  # fmt: skip
        self._send(reply)

    def download_items(self) -> list[MissionItem]:
        """The stored mission with item 0 replaced by the current home, as ArduPilot does."""
        lat, lon, alt = self.autopilot.home
        home = MissionItem(
            0, MavFrame.GLOBAL, MavCmd.NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
            round(lat * 1e7), round(lon * 1e7), alt,
        )  # fmt: skip
        return [home, *self.autopilot.mission[1:]]

    def _on_clear(self, msg: mavlink.MAVLink_message, peer: tuple[int, int]) -> None:
        mission_type = getattr(msg, "mission_type", MISSION_TYPE_MISSION)
        if mission_type == MISSION_TYPE_MISSION:
            self._upload = None
            self.autopilot.replace_mission([])
            self._ack(peer, MissionAck.ACCEPTED)
        elif mission_type in (MISSION_TYPE_FENCE, MISSION_TYPE_RALLY):
            self._ack(peer, MissionAck.ACCEPTED, mission_type)
        else:
            self._ack(peer, MissionAck.UNSUPPORTED, mission_type)

    def _on_set_current(self, msg: mavlink.MAVLink_message, peer: tuple[int, int]) -> None:
        # MISSION_SET_CURRENT has no ACK; the vehicle answers with MISSION_CURRENT.
        if not self.autopilot.set_current(msg.seq):
            self.autopilot.say(f"Mission: invalid item {msg.seq}", Severity.WARNING)
        self.autopilot.mission_changed += 1

    def _on_ack(self, msg: mavlink.MAVLink_message, peer: tuple[int, int]) -> None:
        pass  # the end of a download; nothing to do

    _handlers: ClassVar[
        dict[int, Callable[[MissionServer, mavlink.MAVLink_message, tuple[int, int]], None]]
    ] = {
        mavlink.MAVLINK_MSG_ID_MISSION_COUNT: _on_count,
        mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT: _on_item,
        mavlink.MAVLINK_MSG_ID_MISSION_ITEM: _on_item,
        mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: _on_request_list,
        mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT: _on_request,
        mavlink.MAVLINK_MSG_ID_MISSION_REQUEST: _on_request,
        mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: _on_clear,
        mavlink.MAVLINK_MSG_ID_MISSION_SET_CURRENT: _on_set_current,
        mavlink.MAVLINK_MSG_ID_MISSION_ACK: _on_ack,
    }


def _decode_item(msg: mavlink.MAVLink_message) -> MissionItem:
    """MISSION_ITEM_INT as is; legacy MISSION_ITEM with degrees converted to degE7."""
    frame = msg.frame
    if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_MISSION_ITEM:
        frame = INT_FRAME.get(frame, frame)
        x, y = round(msg.x * 1e7), round(msg.y * 1e7)
    else:
        x, y = msg.x, msg.y
    return MissionItem(
        msg.seq, frame, msg.command, msg.current, msg.autocontinue,
        msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z,
    )  # fmt: skip


def _check_item(item: MissionItem) -> int | None:
    """The MAV_MISSION_RESULT error for an item this autopilot cannot fly, else None."""
    if item.seq == 0:
        return None  # home: stored, never flown
    if item.command not in MISSION_COMMANDS:
        return MissionAck.UNSUPPORTED
    needs_position = has_location(item.command)
    if needs_position and item.frame not in POSITION_FRAMES:
        return MissionAck.UNSUPPORTED_FRAME
    if not needs_position and item.frame not in POSITION_FRAMES | {MavFrame.MISSION}:
        return MissionAck.UNSUPPORTED_FRAME
    return None


def _stored(item: MissionItem) -> MissionItem:
    """The item as ArduPilot keeps it: a command without a location loses frame and
    coordinates (it comes back with frame 0, x = y = z = 0)."""
    if item.seq == 0 or has_location(item.command):
        return item
    return replace(item, frame=MavFrame.GLOBAL, x=0, y=0, z=0.0)
