"""COMMAND_LONG / COMMAND_INT with COMMAND_ACK: timeouts, retries, typed outcomes.

A command is sent, and sent again if no COMMAND_ACK for it arrives within
`timeout`, up to `retries` more times; COMMAND_LONG's `confirmation` counts
the attempts, as the MAVLink command protocol asks, so the vehicle can tell a
repeat from a new command. MAV_RESULT_IN_PROGRESS keeps waiting without
resending, for at most `progress_timeout`. An ACK says which command it answers
but not which request, so commands with the same id are sent one at a time per
link.

A refusal carries its reason: ArduPilot explains a refused arm in STATUSTEXT
("Arm: Need Position Estimate"), sent right after the failed ACK (measured on
4.5.7 SITL: in the same burst, up to six texts for one refusal). The client
collects the vehicle's warnings from the refused attempt's send until it falls
quiet after the ACK, within `reason_wait_s`.

Retries (`retries`) answer a lost ACK; a refusal is the vehicle's answer and is
raised at once. `retry_refusals` is the other policy, for refusals the vehicle
may lift (not ready yet): the whole command again after a jittered exponential
backoff, a fixed number of times.
"""

from __future__ import annotations

import asyncio
import enum
import logging
import random
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from typing import TypeVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_bridge.mavlink.errors import CommandRejected, CommandTimeout, LinkLost, mavlink_name
from gcs_bridge.mavlink.link import LinkState, MavlinkLink
from gcs_bridge.mavlink.statustext import StatusText
from gcs_bridge.mavlink.streams import Feed, Message, Replies
from gcs_bridge.mavlink.transport import Backoff

__all__ = [
    "REFUSAL_BACKOFF",
    "CommandAck",
    "CommandClient",
    "MavFrame",
    "MavResult",
    "retry_refusals",
]

log = logging.getLogger(__name__)

M = mavlink
T = TypeVar("T")
# Between attempts of a refused command: about 1, 2, 4 s (each minus up to half, at random).
REFUSAL_BACKOFF = Backoff(initial_s=1.0, max_s=8.0, factor=2.0, jitter=0.5)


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


# The results of a vehicle that may say yes later (not ready, busy, a check failing).
REFUSALS: frozenset[MavResult] = frozenset(
    {MavResult.TEMPORARILY_REJECTED, MavResult.FAILED, MavResult.DENIED}
)


class CommandClient:
    """Sends commands to the link's vehicle (its autopilot component) and awaits their ACKs.

    `reason_wait_s`: how long after a refusal to wait for the STATUSTEXT explaining it;
    `reason_quiet_s`: a burst of texts has ended after this long without another.
    """

    def __init__(
        self, link: MavlinkLink, *, reason_wait_s: float = 0.5, reason_quiet_s: float = 0.15
    ) -> None:
        self.link = link
        self.reason_wait_s = reason_wait_s
        self.reason_quiet_s = reason_quiet_s
        self._locks: dict[int, asyncio.Lock] = {}

    async def send_long(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        timeout: float = 1.0,
        retries: int = 3,
        progress_timeout: float = 30.0,
    ) -> CommandAck:
        """COMMAND_LONG with up to 7 params (missing ones are 0); the ACCEPTED ack.

        Raises CommandRejected (any other result, with the vehicle's reason), CommandTimeout
        (no ack after 1 + `retries` attempts, `timeout` s each, or IN_PROGRESS for longer
        than `progress_timeout` s) or LinkLost.
        """
        p = _params(params, 7)
        link = self.link

        def build(attempt: int) -> Message:
            return M.MAVLink_command_long_message(
                link.target_system, link.target_component, command, min(attempt, 255), *p
            )

        return await self._run(command, build, timeout, retries, progress_timeout)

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
        progress_timeout: float = 30.0,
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

        return await self._run(command, build, timeout, retries, progress_timeout)

    async def _run(
        self,
        command: int,
        build: Callable[[int], Message],
        timeout: float,
        retries: int,
        progress_timeout: float,
    ) -> CommandAck:
        if timeout <= 0 or retries < 0 or progress_timeout <= 0:
            raise ValueError("timeouts must be positive and retries >= 0")
        loop = asyncio.get_running_loop()
        lock = self._locks.setdefault(command, asyncio.Lock())
        async with lock:
            if self.link.state is LinkState.LOST:
                raise LinkLost(
                    f"{self.link.spec}: link lost; {mavlink_name('MAV_CMD', command)} not sent"
                )
            with (
                self.link.replies(
                    {M.MAVLINK_MSG_ID_COMMAND_ACK}, lambda m: m.command == command
                ) as acks,
                self.link.collect_status_texts() as texts,
            ):
                for attempt in range(retries + 1):
                    sent_at = loop.time()
                    self.link.send(build(attempt))
                    ack = await self._await_ack(acks, timeout, progress_timeout, attempt)
                    if ack is None:
                        name = mavlink_name("MAV_CMD", command)
                        log.debug("%s: no ack (attempt %d)", name, attempt + 1)
                        continue
                    if ack.result != MavResult.ACCEPTED:
                        reason = await self._reason(texts, sent_at)
                        raise CommandRejected(command, ack.result, reason)
                    return ack
        raise CommandTimeout(command, retries + 1)

    @staticmethod
    async def _await_ack(
        acks: Replies, timeout: float, progress_timeout: float, attempt: int
    ) -> CommandAck | None:
        """The final ack, waiting `timeout` s afresh after each IN_PROGRESS (for at most
        `progress_timeout` s in all); None if none comes."""
        loop = asyncio.get_running_loop()
        give_up = loop.time() + progress_timeout
        while True:
            try:
                ack = CommandAck.decode(await acks.get(timeout))
            except TimeoutError:
                return None
            if ack.result != MavResult.IN_PROGRESS:
                return ack
            name = mavlink_name("MAV_CMD", ack.command)
            log.debug("%s in progress (%d%%)", name, ack.progress)
            if loop.time() >= give_up:
                raise CommandTimeout(
                    ack.command,
                    attempt + 1,
                    detail=f"still IN_PROGRESS after {progress_timeout:g} s",
                )

    async def _reason(self, texts: Feed[StatusText], since: float) -> str | None:
        """The vehicle's warnings from `since` (the refused attempt's send) until it falls
        quiet after the ACK, joined with "; "; None if it says nothing in `reason_wait_s`."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.reason_wait_s
        found: list[str] = []
        while (left := deadline - loop.time()) > 0:
            try:
                text = await texts.get(min(left, self.reason_quiet_s) if found else left)
            except TimeoutError:
                break
            if text is None:
                break  # the link closed
            if text.is_warning and text.t >= since and text.text not in found:
                found.append(text.text)
        return "; ".join(found) or None


async def retry_refusals(
    call: Callable[[], Awaitable[T]],
    *,
    attempts: int,
    backoff: Backoff = REFUSAL_BACKOFF,
    rng: random.Random | None = None,
) -> T:
    """`call()`, called again after a refusal the vehicle may lift (TEMPORARILY_REJECTED,
    FAILED, DENIED), `attempts` calls in all, sleeping `backoff`'s jittered delays between.

    The last refusal is raised after the last attempt; any other error (UNSUPPORTED, a
    timeout, a lost link) at once.
    """
    if attempts < 1:
        raise ValueError(f"attempts: must be >= 1, got {attempts}")
    rng = rng or random.Random()
    attempt = 0
    while True:
        try:
            return await call()
        except CommandRejected as exc:
            attempt += 1
            if exc.result not in REFUSALS or attempt >= attempts:
                raise
            delay = backoff.delay(attempt - 1, rng)
            log.info("%s; again in %.1f s (attempt %d of %d)", exc, delay, attempt + 1, attempts)
            await asyncio.sleep(delay)


def _params(params: Sequence[float], n: int) -> list[float]:
    if len(params) > n:
        raise ValueError(f"at most {n} params, got {len(params)}")
    return [float(v) for v in params] + [0.0] * (n - len(params))
