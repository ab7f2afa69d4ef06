"""COMMAND_LONG / COMMAND_INT with COMMAND_ACK: timeouts, retries, typed outcomes.

A command is sent, and sent again if no COMMAND_ACK for it arrives within
`timeout`, up to `retries` more times; COMMAND_LONG's `confirmation` counts
the attempts, as the MAVLink command protocol asks, so the vehicle can tell a
repeat from a new command. MAV_RESULT_IN_PROGRESS keeps waiting without
resending. An ACK says which command it answers but not which request, so
commands with the same id are sent one at a time per link.
"""

from __future__ import annotations

import asyncio
import enum
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_bridge.mavlink.errors import CommandRejected, CommandTimeout, LinkLost, mavlink_name
from gcs_bridge.mavlink.link import LinkState, MavlinkLink
from gcs_bridge.mavlink.streams import Message, Replies

__all__ = ["CommandAck", "CommandClient", "MavFrame", "MavResult"]

log = logging.getLogger(__name__)

M = mavlink


class MavResult(enum.IntEnum):
    """MAV_RESULT of COMMAND_ACK."""

    ACCEPTED = M.MAV_RESULT_ACCEPTED
    TEMPORARILY_REJECTED = M.MAV_RESULT_TEMPORARILY_REJECTED
    DENIED = M.MAV_RESULT_DENIED
    UNSUPPORTED = M.MAV_RESULT_UNSUPPORTED
    FAILED = M.MAV_RESULT_FAILED
    IN_PROGRESS = M.MAV_RESULT_IN_PROGRESS
    # common.xml has these two; the dialect of pymavlink 2.4.50 predates them.
    CANCELLED = getattr(M, "MAV_RESULT_CANCELLED", 6)
    COMMAND_LONG_ONLY = M.MAV_RESULT_COMMAND_LONG_ONLY
    COMMAND_INT_ONLY = M.MAV_RESULT_COMMAND_INT_ONLY
    COMMAND_UNSUPPORTED_MAV_FRAME = getattr(M, "MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME", 9)


class MavFrame(enum.IntEnum):
    """The MAV_FRAME values the bridge uses."""

    GLOBAL = M.MAV_FRAME_GLOBAL
    MISSION = M.MAV_FRAME_MISSION
    GLOBAL_RELATIVE_ALT = M.MAV_FRAME_GLOBAL_RELATIVE_ALT
    GLOBAL_INT = M.MAV_FRAME_GLOBAL_INT
    GLOBAL_RELATIVE_ALT_INT = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    GLOBAL_TERRAIN_ALT = M.MAV_FRAME_GLOBAL_TERRAIN_ALT
    GLOBAL_TERRAIN_ALT_INT = M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT


@dataclass(frozen=True, slots=True)
class CommandAck:
    """A decoded COMMAND_ACK."""

    command: int
    result: MavResult | int
    progress: int = 0
    result_param2: int = 0

    @classmethod
    def decode(cls, msg: Message) -> CommandAck:
        return cls(
            msg.command,
            _result(msg.result),
            getattr(msg, "progress", 0),
            getattr(msg, "result_param2", 0),
        )


def _result(value: int) -> MavResult | int:
    try:
        return MavResult(value)
    except ValueError:
        return value


class CommandClient:
    """Sends commands to the link's vehicle (its autopilot component) and awaits their ACKs."""

    def __init__(self, link: MavlinkLink) -> None:
        self.link = link
        self._locks: dict[int, asyncio.Lock] = {}

    async def send_long(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        timeout: float = 1.0,
        retries: int = 3,
    ) -> CommandAck:
        """COMMAND_LONG with up to 7 params (missing ones are 0); the ACCEPTED ack.

        Raises CommandRejected (any other result), CommandTimeout (no ack after
        1 + `retries` attempts, `timeout` s each) or LinkLost.
        """
        p = _params(params, 7)
        link = self.link

        def build(attempt: int) -> Message:
            return M.MAVLink_command_long_message(
                link.target_system, link.target_component, command, min(attempt, 255), *p
            )

        return await self._run(command, build, timeout, retries)

    async def send_int(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        frame: int = MavFrame.GLOBAL_RELATIVE_ALT_INT,
        lat: float = 0.0,
        lon: float = 0.0,
        alt: float = 0.0,
        timeout: float = 1.0,
        retries: int = 3,
    ) -> CommandAck:
        """COMMAND_INT with params 1-4 and a position (degrees, sent as degE7); as `send_long`."""
        p = _params(params, 4)
        x, y = round(lat * 1e7), round(lon * 1e7)
        link = self.link

        def build(attempt: int) -> Message:
            # COMMAND_INT has no confirmation field: a retry is the same message again.
            return M.MAVLink_command_int_message(
                link.target_system, link.target_component, frame, command, 0, 0, *p, x, y, alt
            )

        return await self._run(command, build, timeout, retries)

    async def _run(
        self, command: int, build: Callable[[int], Message], timeout: float, retries: int
    ) -> CommandAck:
        if timeout <= 0 or retries < 0:
            raise ValueError("timeout must be positive and retries >= 0")
        lock = self._locks.setdefault(command, asyncio.Lock())
        async with lock:
            if self.link.state is LinkState.LOST:
                raise LinkLost(
                    f"{self.link.spec}: link lost; {mavlink_name('MAV_CMD', command)} not sent"
                )
            with self.link.replies(
                {M.MAVLINK_MSG_ID_COMMAND_ACK}, lambda m: m.command == command
            ) as acks:
                for attempt in range(retries + 1):
                    self.link.send(build(attempt))
                    ack = await self._await_ack(acks, timeout)
                    if ack is None:
                        name = mavlink_name("MAV_CMD", command)
                        log.debug("%s: no ack (attempt %d)", name, attempt + 1)
                        continue
                    if ack.result != MavResult.ACCEPTED:
                        raise CommandRejected(command, ack.result)
                    return ack
        raise CommandTimeout(command, retries + 1)

    @staticmethod
    async def _await_ack(acks: Replies, timeout: float) -> CommandAck | None:
        """The final ack, waiting `timeout` s afresh after each IN_PROGRESS; None if none comes."""
        while True:
            try:
                ack = CommandAck.decode(await acks.get(timeout))
            except TimeoutError:
                return None
            if ack.result != MavResult.IN_PROGRESS:
                return ack
            name = mavlink_name("MAV_CMD", ack.command)
            log.debug("%s in progress (%d%%)", name, ack.progress)


def _params(params: Sequence[float], n: int) -> list[float]:
    if len(params) > n:
        raise ValueError(f"at most {n} params, got {len(params)}")
    return [float(v) for v in params] + [0.0] * (n - len(params))
