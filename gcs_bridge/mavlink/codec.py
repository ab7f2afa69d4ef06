"""One link's MAVLink codec: pymavlink's message classes and CRCs, our own framing.

Each link owns a `MAVLink` object (its own sequence numbers and parse state;
no module-global dialect state). Framing is done here rather than by
`MAVLink.parse_buffer` because pymavlink drops a whole false frame when a
stray 0xFE/0xFD in non-MAVLink bytes looks like a start marker: a length byte
of 253 then swallows the next dozen real packets (twelve seconds of 1 Hz
heartbeats, enough to declare the link lost). Here a candidate frame whose
header is implausible (unknown message id, impossible length, unknown
incompatibility flags) or whose CRC fails costs one byte, and scanning resumes
at the next start marker, so real packets after garbage decode at once.
"""

from __future__ import annotations

import logging
import re

from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = ["MavlinkCodec"]

log = logging.getLogger(__name__)

_V1: int = mavlink.PROTOCOL_MARKER_V1
_V2: int = mavlink.PROTOCOL_MARKER_V2
_MARKER = re.compile(b"[" + bytes((_V2, _V1)) + b"]")
_V1_HEADER: int = mavlink.HEADER_LEN_V1
_V2_HEADER: int = mavlink.HEADER_LEN_V2
_CRC = 2
_SIGNATURE: int = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
_IFLAG_SIGNED: int = mavlink.MAVLINK_IFLAG_SIGNED


class MavlinkCodec:
    """Bytes in, decoded messages out (and messages in, packets out) for one link."""

    def __init__(
        self, src_system: int = 255, src_component: int = mavlink.MAV_COMP_ID_MISSIONPLANNER
    ) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        self.mav.robust_parsing = True
        self._buf = bytearray()
        self.skipped_bytes = 0  # non-MAVLink bytes seen (boot text, line noise)
        self.bad_frames = 0  # start markers whose frame failed its checks

    def pack(self, msg: mavlink.MAVLink_message) -> bytes:
        return bytes(msg.pack(self.mav))

    def feed(self, data: bytes) -> list[mavlink.MAVLink_message]:
        """Every complete message in the bytes received so far; the rest waits for more."""
        buf = self._buf
        buf.extend(data)
        out: list[mavlink.MAVLink_message] = []
        i = 0
        while True:
            found = _MARKER.search(buf, i)
            if found is None:
                self.skipped_bytes += len(buf) - i
                i = len(buf)
                break
            self.skipped_bytes += found.start() - i
            i = found.start()
            length = _frame_length(buf, i)
            if length is None or len(buf) - i < length:
                break  # wait for the rest of the header or frame
            if length == 0:
                self._bad(i, "implausible header")
                i += 1
                continue
            frame = buf[i : i + length]
            try:
                msg = self.mav.decode(frame)
            except mavlink.MAVError as exc:
                self._bad(i, exc.message)
                i += 1
                continue
            out.append(msg)
            i += length
        del buf[:i]
        return out

    def _bad(self, offset: int, reason: str) -> None:
        self.bad_frames += 1
        self.skipped_bytes += 1
        log.debug("skipping a byte at a false MAVLink start marker: %s", reason)


def _frame_length(buf: bytearray, i: int) -> int | None:
    """The frame length at `buf[i]` from its header; None: header incomplete; 0: not a frame."""
    v2 = buf[i] == _V2
    header = _V2_HEADER if v2 else _V1_HEADER
    if len(buf) - i < header:
        return None
    payload = buf[i + 1]
    if v2:
        flags = buf[i + 2]
        if flags & ~_IFLAG_SIGNED:
            return 0
        msg_id = buf[i + 7] | buf[i + 8] << 8 | buf[i + 9] << 16
        extra = _SIGNATURE if flags & _IFLAG_SIGNED else 0
    else:
        msg_id, extra = buf[i + 5], 0
    msg_type = mavlink.mavlink_map.get(msg_id)
    if msg_type is None or payload > msg_type.unpacker.size:
        return 0
    return header + payload + _CRC + extra
