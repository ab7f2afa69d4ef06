"""Parameters read by name: PARAM_REQUEST_READ -> PARAM_VALUE, retried, missing ones reported.

The parameter protocol has no "no such parameter": ArduPilot stays silent for a
name it does not have, so a name still unanswered after every retry is reported
missing rather than raised. ArduPilot also queues only so many requests (measured
on 4.5.7 SITL: of 27 sent at once the last 4 were never answered), so they go in
batches, each waiting for its answers or `timeout`.

Values are floats: ArduPilot converts every value to a float; PX4 puts an
integer's bytes in the float (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE),
which `Autopilot.params_bytewise` says and `decode_value` undoes.
"""

from __future__ import annotations

import asyncio
import logging
import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_bridge.mavlink.link import MavlinkLink
from gcs_bridge.mavlink.streams import Message, Replies

__all__ = ["ParamClient", "Params", "decode_value"]

log = logging.getLogger(__name__)

M = mavlink
PARAM_ID_LEN = 16
_INT_FORMATS = {
    M.MAV_PARAM_TYPE_UINT8: "<B",
    M.MAV_PARAM_TYPE_INT8: "<b",
    M.MAV_PARAM_TYPE_UINT16: "<H",
    M.MAV_PARAM_TYPE_INT16: "<h",
    M.MAV_PARAM_TYPE_UINT32: "<I",
    M.MAV_PARAM_TYPE_INT32: "<i",
}


@dataclass(frozen=True, slots=True)
class Params:
    """The values read (name -> float) and the names the vehicle never answered for."""

    values: Mapping[str, float]
    missing: tuple[str, ...] = ()

    def get(self, name: str) -> float | None:
        return self.values.get(name)

    def __contains__(self, name: object) -> bool:
        return name in self.values


def decode_value(msg: Message, bytewise: bool) -> float:
    """PARAM_VALUE.param_value as the parameter's value."""
    fmt = _INT_FORMATS.get(msg.param_type)
    if not bytewise or fmt is None:
        return float(msg.param_value)
    raw = struct.pack("<f", msg.param_value)
    return float(struct.unpack(fmt, raw[: struct.calcsize(fmt)])[0])


class ParamClient:
    """Reads parameters of the link's vehicle."""

    def __init__(self, link: MavlinkLink) -> None:
        self.link = link

    async def read(
        self,
        names: Iterable[str],
        *,
        timeout: float = 1.0,
        retries: int = 2,
        batch: int = 10,
    ) -> Params:
        """The values of `names`; a name unanswered after 1 + `retries` rounds is missing.

        Each round asks for the names still unanswered, `batch` at a time, waiting up to
        `timeout` s per batch. Raises LinkLost if the link is lost meanwhile.
        """
        wanted = list(dict.fromkeys(names))
        for name in wanted:
            if not 0 < len(name) <= PARAM_ID_LEN or not name.isascii():
                raise ValueError(f"parameter name {name!r}: 1-16 ASCII characters")
        if timeout <= 0 or retries < 0 or batch < 1:
            raise ValueError("timeout must be positive, retries >= 0 and batch >= 1")
        await self.link.wait_heartbeat(timeout * (retries + 1))  # the flavour decodes values
        bytewise = self.link.flavour.params_bytewise
        got: dict[str, float] = {}
        with self.link.replies(
            {M.MAVLINK_MSG_ID_PARAM_VALUE}, lambda m: m.param_id in wanted
        ) as inbox:
            for _ in range(retries + 1):
                pending = [n for n in wanted if n not in got]
                for i in range(0, len(pending), batch):
                    await self._round(inbox, pending[i : i + batch], got, bytewise, timeout)
        missing = tuple(n for n in wanted if n not in got)
        if missing:
            log.info("%s: no such parameters: %s", self.link.spec, ", ".join(missing))
        return Params(MappingProxyType(got), missing)

    async def _round(
        self,
        inbox: Replies,
        names: list[str],
        got: dict[str, float],
        bytewise: bool,
        timeout: float,
    ) -> None:
        ts, tc = self.link.target_system, self.link.target_component
        for name in names:
            self.link.send(M.MAVLink_param_request_read_message(ts, tc, name.encode(), -1))
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while any(n not in got for n in names) and (left := deadline - loop.time()) > 0:
            try:
                msg = await inbox.get(left)
            except TimeoutError:
                return
            got[msg.param_id] = decode_value(msg, bytewise)
