"""`MavlinkLink`: one vehicle's MAVLink connection, an async context manager owning its tasks.

    async with MavlinkLink("tcp:127.0.0.1:5760", target_system=1) as link:
        await link.wait_heartbeat(timeout=10)
        async for msg in link.messages():
            ...

Entering the context opens the transport (or, if the vehicle is not up yet,
keeps trying in the background) and starts one named task running a
`TaskGroup` of three loops: receive (with reconnect and jittered exponential
backoff), the ground station's 1 Hz HEARTBEAT, and a watchdog that declares
the link LOST when the vehicle's HEARTBEAT has been silent for
`heartbeat_timeout` wall seconds. A lost TCP or serial link is re-opened
(an autopilot that rebooted leaves a half-open socket that never errors); a
UDP link keeps listening. Leaving the context cancels and awaits the task.

Only the target system's messages come through, and of those only messages
addressed to us or to everyone (target_system 0). STATUSTEXT is decoded here,
chunks joined, into `StatusText` (`status_texts()`, `collect_status_texts()`). Heartbeats with
autopilot = MAV_AUTOPILOT_INVALID (a gimbal, a companion computer, another
ground station) are passed on but do not count as the vehicle being alive and
do not choose its flavour.

One module, over 500 lines: the link is one state machine (connect, heartbeat,
rates, receive, reconnect with backoff) whose parts share its state.
"""

from __future__ import annotations

import asyncio
import contextlib
import enum
import logging
import random
from collections.abc import AsyncIterator, Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import TypeVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_bridge.mavlink.autopilot import MAV_AUTOPILOT_INVALID, UNKNOWN, Autopilot, autopilot_for
from gcs_bridge.mavlink.codec import MavlinkCodec
from gcs_bridge.mavlink.errors import HeartbeatTimeout, LinkLost
from gcs_bridge.mavlink.rates import DATA_STREAM_HZ, DEFAULT_RATES_HZ, resolve_rates
from gcs_bridge.mavlink.statustext import StatusText, StatusTextDecoder
from gcs_bridge.mavlink.streams import Feed, Message, Replies
from gcs_bridge.mavlink.tlog import TlogWriter
from gcs_bridge.mavlink.transport import (
    Backoff,
    ConnectionSpec,
    Transport,
    TransportClosed,
    ground_station_spec,
    open_transport,
)

__all__ = [
    "DEFAULT_RATES_HZ",
    "Backoff",
    "Feed",
    "Heartbeat",
    "LinkEvent",
    "LinkEventKind",
    "LinkState",
    "MavlinkLink",
    "Message",
    "Replies",
]

log = logging.getLogger(__name__)

M = mavlink
T = TypeVar("T")

# Replies someone normally waits for: logged when nobody does.
_REPLY_IDS = frozenset(
    {
        M.MAVLINK_MSG_ID_COMMAND_ACK,
        M.MAVLINK_MSG_ID_MISSION_ACK,
        M.MAVLINK_MSG_ID_MISSION_REQUEST,
        M.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
        M.MAVLINK_MSG_ID_MISSION_COUNT,
        M.MAVLINK_MSG_ID_MISSION_ITEM,
        M.MAVLINK_MSG_ID_MISSION_ITEM_INT,
    }
)
MAV_MODE_FLAG_SAFETY_ARMED: int = M.MAV_MODE_FLAG_SAFETY_ARMED


class LinkState(enum.Enum):
    CONNECTING = "connecting"  # no vehicle HEARTBEAT heard yet
    ACTIVE = "active"
    LOST = "lost"  # heard before, silent for heartbeat_timeout since
    CLOSED = "closed"


class LinkEventKind(enum.Enum):
    CONNECTED = "connected"  # the first vehicle HEARTBEAT
    LOST = "lost"
    RESTORED = "restored"


@dataclass(frozen=True, slots=True)
class LinkEvent:
    kind: LinkEventKind
    at: float  # event loop time (wall seconds, monotonic)
    reason: str = ""


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """A vehicle HEARTBEAT, decoded."""

    component: int
    autopilot: int
    mav_type: int
    base_mode: int
    custom_mode: int
    system_status: int

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)

    @classmethod
    def decode(cls, msg: Message) -> Heartbeat:
        return cls(
            msg.get_srcComponent(),
            msg.autopilot,
            msg.type,
            msg.base_mode,
            msg.custom_mode,
            msg.system_status,
        )


class MavlinkLink:
    """The MAVLink connection to one vehicle (system id `target_system`).

    `heartbeat_timeout`: wall seconds without a vehicle HEARTBEAT before the link is LOST.
    `rates_hz`: message name (or id) -> rate requested when the vehicle is first heard and
    after every reconnect; None or {} asks for nothing. `tlog`: a writer (left open) or a
    path (opened and closed with the link) recording every packet both ways. `seed` makes
    the reconnect jitter reproducible.
    """

    def __init__(
        self,
        connection: str | ConnectionSpec,
        target_system: int = 1,
        *,
        gcs_system_id: int = 255,
        gcs_component_id: int = M.MAV_COMP_ID_MISSIONPLANNER,
        heartbeat_timeout: float = 5.0,
        heartbeat_interval: float = 1.0,
        rates_hz: Mapping[str | int, float] | None = DEFAULT_RATES_HZ,
        tlog: TlogWriter | str | Path | None = None,
        backoff: Backoff | None = None,
        seed: int | None = None,
        queue_size: int = 1000,
    ) -> None:
        self.spec = ground_station_spec(connection)
        if not 1 <= target_system <= 255 or not 1 <= gcs_system_id <= 255:
            raise ValueError("target_system and gcs_system_id must be in 1..255")
        if heartbeat_timeout <= 0 or heartbeat_interval <= 0:
            raise ValueError("heartbeat_timeout and heartbeat_interval must be positive")
        self.target_system = target_system
        self.gcs_system_id = gcs_system_id
        self.heartbeat_timeout = heartbeat_timeout
        self.heartbeat_interval = heartbeat_interval
        self.backoff = backoff or Backoff()
        self.codec = MavlinkCodec(gcs_system_id, gcs_component_id)
        self.target_component = M.MAV_COMP_ID_AUTOPILOT1  # until its HEARTBEAT says
        self._rates = resolve_rates(rates_hz or {})
        self._owns_tlog = not isinstance(tlog, TlogWriter) and tlog is not None
        self.tlog = TlogWriter(tlog) if isinstance(tlog, str | Path) else tlog
        self._rng = random.Random(seed)
        self._queue_size = queue_size
        self._state = LinkState.CONNECTING
        self._heartbeat: Heartbeat | None = None
        self._flavour: Autopilot = UNKNOWN
        self._transport: Transport | None = None
        self._messages: set[Feed[Message]] = set()
        self._events: set[Feed[LinkEvent]] = set()
        self._texts: set[Feed[StatusText]] = set()
        self._text_decoder = StatusTextDecoder()
        self._replies: dict[int, list[Replies]] = {}
        self._heard = asyncio.Event()
        self._last_heard = 0.0
        self._needs_rates = True
        self._task: asyncio.Task[None] | None = None
        self.last_heartbeat_at: float | None = None  # event loop time of the last vehicle HEARTBEAT
        self.heartbeats = 0
        self.connections = 0  # transports opened so far

    # Properties -------------------------------------------------------------------

    @property
    def state(self) -> LinkState:
        return self._state

    @property
    def flavour(self) -> Autopilot:
        """The vehicle's autopilot flavour (Unknown until its first HEARTBEAT)."""
        return self._flavour

    @property
    def heartbeat(self) -> Heartbeat | None:
        return self._heartbeat

    @property
    def local_address(self) -> tuple[str, int] | None:
        """The bound (host, port) of the current socket, e.g. to point a udpout vehicle at."""
        return None if self._transport is None else self._transport.local_address

    # Lifecycle --------------------------------------------------------------------

    async def __aenter__(self) -> MavlinkLink:
        if self._task is not None:
            raise RuntimeError("MavlinkLink is not reentrant")
        if self._owns_tlog and self.tlog is not None:
            self.tlog.open()
        try:
            first = await self._try_open()
        except BaseException:
            self._close_tlog()
            raise
        self._task = asyncio.create_task(self._run(first), name=f"mavlink-link {self.spec}")
        self._task.add_done_callback(self._task_ended)
        return self

    def _task_ended(self, task: asyncio.Task[None]) -> None:
        if not task.cancelled() and task.exception() is not None:
            log.error(
                "%s: link task failed; the link is down", self.spec, exc_info=task.exception()
            )

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            await asyncio.wait({task})
        if self._transport is not None:
            await self._transport.close()
            self._transport = None
        self._state = LinkState.CLOSED
        self._fail_replies(LinkLost(f"{self.spec}: link closed"), everyone=True)
        for feed in (*self._messages, *self._events, *self._texts):
            feed.end()
        self._close_tlog()

    def _close_tlog(self) -> None:
        if self.tlog is not None:
            if self._owns_tlog:
                self.tlog.close()
            elif not self.tlog.closed:
                self.tlog.flush()

    async def _run(self, first: Transport | None) -> None:
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self._connection_loop(first), name=f"mavlink-rx {self.spec}")
            tg.create_task(self._watchdog(), name=f"mavlink-watchdog {self.spec}")
            tg.create_task(self._send_heartbeats(), name=f"mavlink-heartbeat {self.spec}")

    # Connection and receive ---------------------------------------------------------

    async def _try_open(self) -> Transport | None:
        try:
            async with asyncio.timeout(self.heartbeat_timeout):
                transport = await open_transport(self.spec)
        except OSError as exc:  # refused, unreachable, timed out (TimeoutError is an OSError)
            log.warning("%s: cannot open: %s", self.spec, exc)
            return None
        self._transport = transport
        self.connections += 1
        self._needs_rates = True
        self._last_heard = asyncio.get_running_loop().time()
        self._heard.set()  # the watchdog measures silence from the new connection
        log.info("%s: opened (local %s)", self.spec, transport.local_address)
        return transport

    async def _connection_loop(self, transport: Transport | None) -> None:
        attempt = 0
        while True:
            if transport is None:
                await asyncio.sleep(self.backoff.delay(attempt, self._rng))
                attempt += 1
                transport = await self._try_open()
                continue
            heard_before = self.heartbeats
            await self._serve(transport)
            if self.heartbeats > heard_before:
                attempt = 0  # that connection worked: start the backoff afresh
            transport = None

    async def _serve(self, transport: Transport) -> None:
        try:
            while True:
                self._receive(await transport.read())
        except TransportClosed as exc:
            log.info("%s: connection ended: %s", self.spec, exc)
        finally:
            if self._transport is transport:
                self._transport = None
            await transport.close()

    def _receive(self, data: bytes) -> None:
        skipped = self.codec.skipped_bytes
        msgs = self.codec.feed(data)
        if self.codec.skipped_bytes > skipped:
            skipped = self.codec.skipped_bytes - skipped
            log.debug("%s: skipped %d non-MAVLink bytes", self.spec, skipped)
        for msg in msgs:
            try:
                self._handle(msg)
            except Exception:  # one bad message must not end the link
                log.exception("%s: failed to handle %s", self.spec, msg.get_type())

    def _handle(self, msg: Message) -> None:
        if self.tlog is not None and not self.tlog.closed:
            self.tlog.write(bytes(msg.get_msgbuf()))
        if msg.get_srcSystem() != self.target_system:
            return
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.gcs_system_id):
            return  # addressed to another ground station
        msg_id = msg.get_msgId()
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            self._on_heartbeat(msg)
        elif msg_id == M.MAVLINK_MSG_ID_STATUSTEXT:
            self._on_status_text(msg)
        for feed in self._messages:
            feed.put(msg)
        matched = False
        for replies in list(self._replies.get(msg_id, ())):
            matched = replies.offer(msg) or matched
        if not matched and msg_id in _REPLY_IDS:
            log.debug("%s: unsolicited %s", self.spec, msg)

    def _on_heartbeat(self, msg: Message) -> None:
        if msg.autopilot == MAV_AUTOPILOT_INVALID:
            return
        hb = Heartbeat.decode(msg)
        flavour = autopilot_for(hb.autopilot, hb.mav_type)
        if flavour is not self._flavour:
            log.info("%s: system %d is %s", self.spec, self.target_system, flavour.name)
            self._flavour = flavour
        self._heartbeat = hb
        self.target_component = hb.component
        now = asyncio.get_running_loop().time()
        self.last_heartbeat_at = self._last_heard = now
        self.heartbeats += 1
        self._heard.set()
        if self._state is LinkState.CONNECTING:
            self._set_state(LinkState.ACTIVE, LinkEvent(LinkEventKind.CONNECTED, now))
        elif self._state is LinkState.LOST:
            self._set_state(LinkState.ACTIVE, LinkEvent(LinkEventKind.RESTORED, now))
        if self._needs_rates:
            self._needs_rates = False
            self._request_rates()

    def _on_status_text(self, msg: Message) -> None:
        for text in self._text_decoder.feed(msg, asyncio.get_running_loop().time()):
            log.debug("%s: %s: %s", self.spec, text.severity.name, text.text)
            for feed in self._texts:
                feed.put(text)

    # Liveness ------------------------------------------------------------------------

    async def _watchdog(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            delay = self._last_heard + self.heartbeat_timeout - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
                continue
            self._on_silence()
            self._heard.clear()
            await self._heard.wait()  # a HEARTBEAT or a new connection re-arms the watchdog

    def _on_silence(self) -> None:
        if self._state is LinkState.ACTIVE:
            reason = f"no HEARTBEAT for {self.heartbeat_timeout:g} s"
            log.warning("%s: link lost: %s", self.spec, reason)
            now = asyncio.get_running_loop().time()
            self._set_state(LinkState.LOST, LinkEvent(LinkEventKind.LOST, now, reason))
            self._fail_replies(LinkLost(f"{self.spec}: {reason}"))
        transport = self._transport
        if transport is not None and self.spec.is_stream:
            log.info("%s: silent; reconnecting", self.spec)
            transport.abort()

    def _set_state(self, state: LinkState, event: LinkEvent) -> None:
        self._state = state
        for feed in self._events:
            feed.put(event)

    def _fail_replies(self, exc: LinkLost, everyone: bool = False) -> None:
        for waiting in self._replies.values():
            for replies in waiting:
                if everyone or replies.fail_on_loss:
                    replies.fail(exc)

    # Sending -------------------------------------------------------------------------

    async def _send_heartbeats(self) -> None:
        while True:
            # heartbeat_encode fills in mavlink_version (3) itself.
            self._write(
                self.codec.mav.heartbeat_encode(
                    M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE
                )
            )
            await asyncio.sleep(self.heartbeat_interval)

    def _write(self, msg: Message) -> bool:
        transport = self._transport
        if transport is None:
            return False
        data = self.codec.pack(msg)
        transport.write(data)
        if self.tlog is not None and not self.tlog.closed:
            self.tlog.write(data)
        return True

    def send(self, msg: Message) -> None:
        """Send a message now; LinkLost if no connection is open."""
        if not self._write(msg):
            raise LinkLost(f"{self.spec}: not connected")

    def _request_rates(self) -> None:
        ts, tc = self.target_system, self.target_component
        if self._rates and self._flavour.data_streams:
            for stream, stream_hz in DATA_STREAM_HZ.items():
                self._write(M.MAVLink_request_data_stream_message(ts, tc, stream, stream_hz, 1))
        for msg_id, hz in self._rates.items():
            interval_us = round(1e6 / hz) if hz > 0 else -1  # -1: stop sending it
            self._write(
                M.MAVLink_command_long_message(
                    ts, tc, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, interval_us, 0, 0, 0, 0, 0
                )
            )

    # Receiving -----------------------------------------------------------------------

    def messages(self) -> AsyncIterator[Message]:
        """Every message of the target system from when iteration starts; ends when the link closes.

        Each iterator has its own bounded queue; a consumer that falls `queue_size` behind
        loses the oldest messages (counted and logged), never stalls the link.
        """
        return self._iterate(self._messages)

    def events(self) -> AsyncIterator[LinkEvent]:
        """CONNECTED / LOST / RESTORED, from when iteration starts; ends when the link closes."""
        return self._iterate(self._events)

    def status_texts(self) -> AsyncIterator[StatusText]:
        """The vehicle's STATUSTEXT, chunks joined, from when iteration starts."""
        return self._iterate(self._texts)

    @contextlib.contextmanager
    def collect_status_texts(self) -> Iterator[Feed[StatusText]]:
        """The vehicle's texts from now on (registered at once, unlike an iterator's first
        step) while the block runs: what a command waits on to learn why it was refused."""
        feed: Feed[StatusText] = Feed(self._queue_size)
        if self._state is LinkState.CLOSED:
            feed.end()
        self._texts.add(feed)
        try:
            yield feed
        finally:
            self._texts.discard(feed)

    async def _iterate(self, feeds: set[Feed[T]]) -> AsyncIterator[T]:
        feed: Feed[T] = Feed(self._queue_size)
        if self._state is LinkState.CLOSED:
            return
        feeds.add(feed)
        try:
            async for item in feed:
                yield item
        finally:
            feeds.discard(feed)

    @contextlib.contextmanager
    def replies(
        self,
        msg_ids: Iterable[int],
        match: Callable[[Message], bool] = lambda msg: True,
        *,
        fail_on_loss: bool = True,
    ) -> Iterator[Replies]:
        """Collect the target's messages of `msg_ids` satisfying `match` while the block runs.

        Register before sending the request, so a fast reply is not missed. If the link is
        lost (and `fail_on_loss`) or closed, `get()` raises LinkLost.
        """
        box = Replies(frozenset(msg_ids), match, fail_on_loss)
        for msg_id in box.msg_ids:
            self._replies.setdefault(msg_id, []).append(box)
        if self._state is LinkState.CLOSED:
            box.fail(LinkLost(f"{self.spec}: link closed"))
        try:
            yield box
        finally:
            for msg_id in box.msg_ids:
                waiting = self._replies.get(msg_id, [])
                if box in waiting:
                    waiting.remove(box)
                if not waiting:
                    self._replies.pop(msg_id, None)

    async def wait_heartbeat(self, timeout: float = 10.0) -> Heartbeat:
        """The vehicle's last HEARTBEAT if the link is ACTIVE, else the next one to arrive."""
        if self._state is LinkState.ACTIVE and self._heartbeat is not None:
            return self._heartbeat
        with self.replies(
            {M.MAVLINK_MSG_ID_HEARTBEAT},
            lambda m: m.autopilot != MAV_AUTOPILOT_INVALID,
            fail_on_loss=False,
        ) as box:
            try:
                return Heartbeat.decode(await box.get(timeout))
            except TimeoutError as exc:
                raise HeartbeatTimeout(
                    f"{self.spec}: no HEARTBEAT from system {self.target_system} in {timeout:g} s"
                ) from exc
