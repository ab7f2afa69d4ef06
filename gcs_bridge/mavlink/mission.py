"""The mission microservice, ground side: upload, download to confirm, clear.

Upload: MISSION_COUNT -> (MISSION_REQUEST_INT | MISSION_REQUEST) seq -> MISSION_ITEM_INT
... -> MISSION_ACK. ArduPilot 4.5 asks with the legacy MISSION_REQUEST yet wants
MISSION_ITEM_INT (answered with MISSION_ITEM it warns "got MISSION_ITEM; GCS should
send MISSION_ITEM_INT", and float32 degrees lose ~0.2 m), so every flavour that takes
MISSION_ITEM_INT (`Autopilot.mission_item_int`) gets it; only an unknown autopilot
asking with MISSION_REQUEST gets MISSION_ITEM. The vehicle drives the transfer; the
client answers every request, repeated or out of order, and when nothing arrives for
`item_timeout` it sends its last packet again, at most `retries` times in a row (the
count restarts whenever the vehicle asks for a new item). MAV_MISSION_INVALID_SEQUENCE
is not fatal: ArduPilot sends it for an item that arrives twice and carries on. A
transfer that makes no progress (a vehicle asking for the same item for ever) ends
with MissionTimeout after the time a lossy but working link could need.

Verification compares what the autopilot stores, not what was sent (`MissionItem.
mismatch`): ArduPilot keeps no frame for a command without a location (DO_CHANGE_SPEED,
NAV_DELAY come back with frame 0, no coordinates) and keeps its parameters as float32
(15.952 comes back 15.95199966); it also keeps only some parameters of a command with a
location (NAV_WAYPOINT's hold time as whole seconds, NAV_LAND's yaw), so those are
compared by frame and position alone.

Download: MISSION_REQUEST_LIST -> MISSION_COUNT, then MISSION_REQUEST_INT for
each item, then MISSION_ACK, with the same timeouts and retries.

ArduPilot stores home as mission item 0; PX4 does not. The caller deals in
the real items only: for a flavour whose item 0 is home, upload prepends a
placeholder (ArduPilot overwrites it with the current home) and download
drops item 0.
"""

from __future__ import annotations

import asyncio
import enum
import logging
import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_bridge.mavlink.commands import MavFrame
from gcs_bridge.mavlink.errors import (
    MissionMismatch,
    MissionRejected,
    MissionTimeout,
    short_name,
)
from gcs_bridge.mavlink.link import MavlinkLink
from gcs_bridge.mavlink.streams import Message, Replies

__all__ = ["MissionClient", "MissionItem", "MissionResult", "has_location"]

log = logging.getLogger(__name__)

M = mavlink
MAV_CMD_NAV_WAYPOINT: int = M.MAV_CMD_NAV_WAYPOINT
MAV_MISSION_TYPE_MISSION: int = M.MAV_MISSION_TYPE_MISSION
# Each global frame has a float and an _INT spelling that mean the same; items keep the _INT one.
_INT_FRAME: dict[int, int] = {
    MavFrame.GLOBAL: MavFrame.GLOBAL_INT,
    MavFrame.GLOBAL_RELATIVE_ALT: MavFrame.GLOBAL_RELATIVE_ALT_INT,
    MavFrame.GLOBAL_TERRAIN_ALT: MavFrame.GLOBAL_TERRAIN_ALT_INT,
}
_FLOAT_FRAME: dict[int, int] = {v: k for k, v in _INT_FRAME.items()}
# MISSION_ITEM_INT x/y: metres * 1e4 in local frames, degrees * 1e7 otherwise.
_LOCAL_FRAMES = frozenset(
    {
        M.MAV_FRAME_LOCAL_NED,
        M.MAV_FRAME_LOCAL_ENU,
        M.MAV_FRAME_LOCAL_OFFSET_NED,
        M.MAV_FRAME_BODY_NED,
        M.MAV_FRAME_BODY_OFFSET_NED,
        M.MAV_FRAME_BODY_FRD,
        M.MAV_FRAME_LOCAL_FRD,
        M.MAV_FRAME_LOCAL_FLU,
        # Numbers past MAV_FRAME_LOCAL_FLU that this pymavlink does not name; kept local, as
        # they always were here.
        22,
        23,
        24,
    }
)
_REQUESTS = frozenset({M.MAVLINK_MSG_ID_MISSION_REQUEST_INT, M.MAVLINK_MSG_ID_MISSION_REQUEST})
_ITEMS = frozenset({M.MAVLINK_MSG_ID_MISSION_ITEM_INT, M.MAVLINK_MSG_ID_MISSION_ITEM})
# Verification tolerances: legacy MISSION_ITEM carries float32 degrees (~0.4 m at 40 deg).
_LATLON_TOL_DEG = 1e-5
_ALT_TOL_M = 1e-3


class MissionResult(enum.IntEnum):
    """MAV_MISSION_RESULT of MISSION_ACK."""

    ACCEPTED = M.MAV_MISSION_ACCEPTED
    ERROR = M.MAV_MISSION_ERROR
    UNSUPPORTED_FRAME = M.MAV_MISSION_UNSUPPORTED_FRAME
    UNSUPPORTED = M.MAV_MISSION_UNSUPPORTED
    NO_SPACE = M.MAV_MISSION_NO_SPACE
    INVALID = M.MAV_MISSION_INVALID
    INVALID_PARAM1 = M.MAV_MISSION_INVALID_PARAM1
    INVALID_PARAM2 = M.MAV_MISSION_INVALID_PARAM2
    INVALID_PARAM3 = M.MAV_MISSION_INVALID_PARAM3
    INVALID_PARAM4 = M.MAV_MISSION_INVALID_PARAM4
    INVALID_PARAM5_X = M.MAV_MISSION_INVALID_PARAM5_X
    INVALID_PARAM6_Y = M.MAV_MISSION_INVALID_PARAM6_Y
    INVALID_PARAM7 = M.MAV_MISSION_INVALID_PARAM7
    INVALID_SEQUENCE = M.MAV_MISSION_INVALID_SEQUENCE
    DENIED = M.MAV_MISSION_DENIED
    OPERATION_CANCELLED = M.MAV_MISSION_OPERATION_CANCELLED


def _result(value: int) -> MissionResult | int:
    try:
        return MissionResult(value)
    except ValueError:
        return value


def _f32(value: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", value))[0])


def _same_f32(a: float, b: float) -> bool:
    """Equal as float32 (what MISSION_ITEM_INT carries), NaN equal to NaN."""
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return _f32(a) == _f32(b)


def _differs(what: str, enum: str, ours: int, theirs: int) -> str:
    return f"{what}: uploaded {short_name(enum, ours)}, vehicle holds {short_name(enum, theirs)}"


def has_location(command: int) -> bool:
    """Whether MAV_CMD `command` carries a location (common.xml's hasLocation)."""
    entry = M.enums["MAV_CMD"].get(int(command))
    return bool(getattr(entry, "has_location", False))


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One mission item, independent of pymavlink.

    `lat`/`lon` are degrees (metres in local frames), `alt` metres in `frame`.
    Global frames are kept in their _INT spelling (MAV_FRAME_GLOBAL_RELATIVE_ALT
    becomes MAV_FRAME_GLOBAL_RELATIVE_ALT_INT): the two mean the same frame and
    autopilots answer in either.
    """

    command: int
    frame: int = MavFrame.GLOBAL_RELATIVE_ALT_INT
    p1: float = 0.0
    p2: float = 0.0
    p3: float = 0.0
    p4: float = 0.0
    lat: float = 0.0
    lon: float = 0.0
    alt: float = 0.0
    autocontinue: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "frame", int(_INT_FRAME.get(self.frame, self.frame)))
        for name in ("p1", "p2", "p3", "p4", "lat", "lon", "alt"):
            if math.isinf(getattr(self, name)):
                raise ValueError(f"MissionItem.{name}: must be finite or NaN (unused)")

    @property
    def xy_scale(self) -> float:
        return 1e4 if self.frame in _LOCAL_FRAMES else 1e7

    def quantised(self) -> MissionItem:
        """The item as MISSION_ITEM_INT carries it: x/y on the integer grid, the rest float32."""
        s = self.xy_scale
        return replace(
            self,
            p1=_f32(self.p1),
            p2=_f32(self.p2),
            p3=_f32(self.p3),
            p4=_f32(self.p4),
            lat=round(self.lat * s) / s,
            lon=round(self.lon * s) / s,
            alt=_f32(self.alt),
        )

    def mismatch(self, stored: MissionItem) -> str | None:
        """What differs between this uploaded item and the item the vehicle `stored`, or None.

        Same command; a command with a location by frame and position (float32 precision
        of legacy items: 1e-5 degrees, 1 mm + 1 ppm of altitude); any other by its float32
        parameters p1..p4 (NaN equals NaN), whatever its frame and coordinates.
        """
        if self.command != stored.command:
            return _differs("command", "MAV_CMD", self.command, stored.command)
        if not has_location(self.command):
            for name in ("p1", "p2", "p3", "p4"):
                ours, theirs = getattr(self, name), getattr(stored, name)
                if not _same_f32(ours, theirs):
                    return f"{name}: uploaded {ours!r}, vehicle holds {theirs!r}"
            return None
        if self.frame != stored.frame:
            return _differs("frame", "MAV_FRAME", self.frame, stored.frame)
        if not (
            abs(self.lat - stored.lat) <= _LATLON_TOL_DEG
            and abs(self.lon - stored.lon) <= _LATLON_TOL_DEG
            and abs(self.alt - stored.alt) <= _ALT_TOL_M + 1e-6 * abs(self.alt)
        ):
            ours = f"({self.lat:.7f}, {self.lon:.7f}, {self.alt:.3f})"
            theirs = f"({stored.lat:.7f}, {stored.lon:.7f}, {stored.alt:.3f})"
            return f"position: uploaded {ours}, vehicle holds {theirs}"
        return None

    def matches(self, stored: MissionItem) -> bool:
        """The vehicle stores this item as uploaded (`mismatch` finds nothing)."""
        return self.mismatch(stored) is None


HOME_PLACEHOLDER = MissionItem(MAV_CMD_NAV_WAYPOINT, MavFrame.GLOBAL_INT)


def encode_item(
    item: MissionItem, seq: int, target: tuple[int, int], mission_type: int, *, legacy: bool
) -> Message:
    """MISSION_ITEM_INT, or MISSION_ITEM (float frame spelling, float degrees) if `legacy`."""
    ps = (item.p1, item.p2, item.p3, item.p4)
    auto = int(item.autocontinue)
    if legacy:
        frame = _FLOAT_FRAME.get(item.frame, item.frame)
        return M.MAVLink_mission_item_message(
            *target, seq, frame, item.command, 0, auto, *ps, item.lat, item.lon, item.alt,
            mission_type,
        )  # fmt: skip
    s = item.xy_scale
    x, y = round(item.lat * s), round(item.lon * s)
    return M.MAVLink_mission_item_int_message(
        *target, seq, item.frame, item.command, 0, auto, *ps, x, y, item.alt, mission_type
    )


def decode_item(msg: Message) -> MissionItem:
    """A MISSION_ITEM_INT or MISSION_ITEM as a `MissionItem`."""
    item = MissionItem(
        msg.command, msg.frame, msg.param1, msg.param2, msg.param3, msg.param4,
        0.0, 0.0, msg.z, bool(msg.autocontinue),
    )  # fmt: skip
    if msg.get_msgId() == M.MAVLINK_MSG_ID_MISSION_ITEM:
        return replace(item, lat=float(msg.x), lon=float(msg.y))
    s = item.xy_scale
    return replace(item, lat=msg.x / s, lon=msg.y / s)


class MissionClient:
    """Mission transfers with the link's vehicle, one at a time."""

    def __init__(self, link: MavlinkLink, *, mission_type: int = MAV_MISSION_TYPE_MISSION) -> None:
        self.link = link
        self.mission_type = mission_type
        self._lock = asyncio.Lock()

    @property
    def _target(self) -> tuple[int, int]:
        return (self.link.target_system, self.link.target_component)

    def _ours(self, msg: Message) -> bool:
        return getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION) == self.mission_type

    async def _home_is_item_0(self, timeout: float) -> bool:
        await self.link.wait_heartbeat(timeout)  # the flavour comes from the HEARTBEAT
        return self.link.flavour.home_is_item_0

    async def upload(
        self,
        items: Sequence[MissionItem],
        *,
        item_timeout: float = 1.0,
        retries: int = 5,
        verify: bool = True,
    ) -> None:
        """Replace the vehicle's mission with `items`; with `verify`, download and compare.

        Raises MissionRejected (a MISSION_ACK error), MissionTimeout (no answer after
        `retries` resends), MissionMismatch (verification), LinkLost.
        """
        _check(item_timeout, retries)
        async with self._lock:
            home0 = await self._home_is_item_0(item_timeout * (retries + 1))
            wire = [HOME_PLACEHOLDER, *items] if home0 else list(items)
            await self._upload(wire, item_timeout, retries)
            log.info("%s: uploaded %d mission items", self.link.spec, len(items))
            if not verify:
                return
            stored = await self._download(home0, item_timeout, retries)
        _verify(list(items), stored)

    async def download(self, *, item_timeout: float = 1.0, retries: int = 5) -> list[MissionItem]:
        """The vehicle's mission (without ArduPilot's home item)."""
        _check(item_timeout, retries)
        async with self._lock:
            home0 = await self._home_is_item_0(item_timeout * (retries + 1))
            return await self._download(home0, item_timeout, retries)

    async def clear(self, *, timeout: float = 1.0, retries: int = 5) -> None:
        """MISSION_CLEAR_ALL, confirmed by MISSION_ACK."""
        _check(timeout, retries)
        async with self._lock:
            with self.link.replies({M.MAVLINK_MSG_ID_MISSION_ACK}, self._ours) as inbox:
                request = M.MAVLink_mission_clear_all_message(*self._target, self.mission_type)
                # _exchange raises on an error ACK, so the ACK it returns is ACCEPTED.
                await _exchange(self.link, inbox, request, lambda m: True, timeout, retries)

    async def _upload(self, wire: list[MissionItem], item_timeout: float, retries: int) -> None:
        link = self.link
        ids = {*_REQUESTS, M.MAVLINK_MSG_ID_MISSION_ACK}
        loop = asyncio.get_running_loop()
        # Every item may need every retry on a lossy link; beyond that nothing is progressing.
        bound = item_timeout * (retries + 1) * (len(wire) + 1)
        give_up = loop.time() + bound
        with link.replies(ids, self._ours) as inbox:
            last = M.MAVLink_mission_count_message(*self._target, len(wire), self.mission_type)
            link.send(last)
            sent_final = not wire
            progress, misses = -1, 0
            while True:
                if loop.time() > give_up:
                    raise MissionTimeout(
                        f"upload: {len(wire)} items not accepted after {bound:g} s"
                        f" (the vehicle got to item {progress})"
                    )
                try:
                    msg = await inbox.get(item_timeout)
                except TimeoutError:
                    misses += 1
                    if misses > retries:
                        raise MissionTimeout(
                            f"upload: no answer to {last.get_type()} after {retries} retries"
                        ) from None
                    link.send(last)  # our packet or the answer to it was lost
                    continue
                if msg.get_msgId() == M.MAVLINK_MSG_ID_MISSION_ACK:
                    if _upload_done(msg, sent_final):
                        return
                    continue
                seq = msg.seq
                if not 0 <= seq < len(wire):
                    log.warning("upload: vehicle asked for item %d of %d", seq, len(wire))
                    continue
                if seq > progress:
                    progress, misses = seq, 0
                legacy = (
                    msg.get_msgId() == M.MAVLINK_MSG_ID_MISSION_REQUEST
                    and not link.flavour.mission_item_int
                )
                last = encode_item(wire[seq], seq, self._target, self.mission_type, legacy=legacy)
                link.send(last)
                sent_final = sent_final or seq == len(wire) - 1

    async def _download(self, home0: bool, item_timeout: float, retries: int) -> list[MissionItem]:
        link = self.link
        ids = {*_ITEMS, M.MAVLINK_MSG_ID_MISSION_COUNT, M.MAVLINK_MSG_ID_MISSION_ACK}
        with link.replies(ids, self._ours) as inbox:
            request = M.MAVLink_mission_request_list_message(*self._target, self.mission_type)
            count = (await _exchange(link, inbox, request, _is_count, item_timeout, retries)).count
            items = []
            for seq in range(count):
                request = M.MAVLink_mission_request_int_message(
                    *self._target, seq, self.mission_type
                )
                reply = await _exchange(link, inbox, request, _is_item(seq), item_timeout, retries)
                items.append(decode_item(reply))
            link.send(
                M.MAVLink_mission_ack_message(
                    *self._target, MissionResult.ACCEPTED, self.mission_type
                )
            )
        return items[1:] if home0 and items else items


def _is_count(msg: Message) -> bool:
    return bool(msg.get_msgId() == M.MAVLINK_MSG_ID_MISSION_COUNT)


def _is_item(seq: int) -> Callable[[Message], bool]:
    return lambda m: m.get_msgId() in _ITEMS and m.seq == seq


def _upload_done(ack: Message, sent_final: bool) -> bool:
    result = _result(ack.type)
    if result == MissionResult.ACCEPTED:
        if not sent_final:
            log.debug("upload: ignoring an ACCEPTED ack before the last item (a stale ack)")
        return sent_final
    if result == MissionResult.INVALID_SEQUENCE:
        log.debug("upload: vehicle reports an out-of-order item; carrying on")
        return False
    raise MissionRejected(result)


async def _exchange(
    link: MavlinkLink,
    inbox: Replies,
    request: Message,
    wanted: Callable[[Message], bool],
    timeout: float,
    retries: int,
) -> Message:
    """Send `request` until a `wanted` reply arrives; a MISSION_ACK error raises MissionRejected.

    MissionTimeout after `retries` silent `timeout`s, or after (1 + `retries`) * `timeout` s
    of replies that are not the one wanted (late answers, ACKs of nothing).
    """
    loop = asyncio.get_running_loop()
    give_up = loop.time() + timeout * (retries + 1)
    link.send(request)
    misses = 0
    while True:
        if loop.time() > give_up:
            raise MissionTimeout(f"no answer to {request.get_type()} among the vehicle's replies")
        try:
            msg = await inbox.get(timeout)
        except TimeoutError:
            misses += 1
            if misses > retries:
                raise MissionTimeout(
                    f"no answer to {request.get_type()} after {retries} retries"
                ) from None
            link.send(request)
            continue
        if msg.get_msgId() == M.MAVLINK_MSG_ID_MISSION_ACK:
            result = _result(msg.type)
            if result not in (MissionResult.ACCEPTED, MissionResult.INVALID_SEQUENCE):
                raise MissionRejected(result)
        if wanted(msg):
            return msg
        # anything else is a late answer to an earlier request: ignore it


def _verify(sent: list[MissionItem], stored: list[MissionItem]) -> None:
    if len(sent) != len(stored):
        raise MissionMismatch(f"uploaded {len(sent)} items, vehicle holds {len(stored)}")
    for seq, (a, b) in enumerate(zip(sent, stored, strict=True)):
        problem = a.mismatch(b)
        if problem is not None:
            name = short_name("MAV_CMD", a.command)
            raise MissionMismatch(f"item {seq} ({name}): {problem}", seq, a.command)


def _check(timeout: float, retries: int) -> None:
    if timeout <= 0 or retries < 0:
        raise ValueError("timeouts must be positive and retries >= 0")
