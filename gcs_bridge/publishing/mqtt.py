"""Publish the run to an MQTT broker: status, plan, missions, telemetry and events.

`MqttPublisher` is an async context manager that owns one task: it connects
(with a retained last will "offline" on `{prefix}/status`), publishes what
the bridge hands it and reconnects with jittered exponential backoff. The
publishing methods are plain, non-blocking calls that never raise because of
the broker: while it is unreachable the latest retained values are kept (and
re-published on every connect, so a broker restarted without persistence
gets them back), events are queued (bounded, oldest dropped) and telemetry is
dropped. `NullPublisher` has the same interface and publishes nothing.
Topics and payloads: docs/mqtt.md.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import json
import logging
import math
import os
import random
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Protocol, Self
from urllib.parse import unquote, urlsplit

import aiomqtt

__all__ = ["BrokerAddress", "MqttPublisher", "NullPublisher", "Publisher", "parse_broker_url"]

log = logging.getLogger(__name__)

DEFAULT_PORT = 1883
_FORBIDDEN = frozenset("/+#")


@dataclass(frozen=True, slots=True)
class BrokerAddress:
    host: str
    port: int
    username: str | None = None
    password: str | None = None


def parse_broker_url(url: str) -> BrokerAddress:
    """`mqtt://[user[:password]@]HOST[:PORT]` (port 1883 by default); ValueError otherwise."""
    parts = urlsplit(url)
    if parts.scheme != "mqtt" or not parts.hostname:
        raise ValueError(f"broker URL {url!r}: expected mqtt://HOST[:PORT]")
    try:
        port = parts.port or DEFAULT_PORT
    except ValueError as exc:
        raise ValueError(f"broker URL {url!r}: bad port") from exc
    if parts.path not in ("", "/") or parts.query:
        raise ValueError(f"broker URL {url!r}: no path or query expected")
    user = unquote(parts.username) if parts.username else None
    password = unquote(parts.password) if parts.password else None
    return BrokerAddress(parts.hostname, port, user, password)


class Publisher(Protocol):
    """What the bridge publishes to; `MqttPublisher` and `NullPublisher` implement it."""

    async def __aenter__(self) -> Self: ...

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...

    def telemetry(self, vehicle_id: str, data: Mapping[str, Any]) -> bool: ...

    def plan(self, plan_json: str) -> None: ...

    def mission(self, vehicle_id: str, data: Mapping[str, Any]) -> None: ...

    def event(self, kind: str, **fields: Any) -> None: ...

    def status(self, text: str) -> None: ...


class NullPublisher:
    """The `Publisher` of a run without MQTT: accepts everything, publishes nothing."""

    async def __aenter__(self) -> Self:
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        return None

    def telemetry(self, vehicle_id: str, data: Mapping[str, Any]) -> bool:
        return False

    def plan(self, plan_json: str) -> None:
        return None

    def mission(self, vehicle_id: str, data: Mapping[str, Any]) -> None:
        return None

    def event(self, kind: str, **fields: Any) -> None:
        return None

    def status(self, text: str) -> None:
        return None


_Message = tuple[str, bytes]


class MqttPublisher:
    """Publishes to `url` under `prefix`; see the module docstring and docs/mqtt.md.

    Timeouts and retries: connecting and each publish give up after
    `timeout_s` (default 5 s); reconnects wait a uniformly jittered
    `backoff_initial_s * 2**k` seconds, at most `backoff_max_s` (0.5 s, 30 s),
    reset after a successful connection. At most `max_queued_events` events
    wait for the broker (1000). `clock`, `wall_clock` and `rng` are injectable.
    """

    def __init__(
        self,
        url: str,
        prefix: str = "gcs-bridge",
        client_id: str | None = None,
        *,
        telemetry_hz: float = 2.0,
        qos: int = 1,
        timeout_s: float = 5.0,
        keepalive_s: int = 15,
        backoff_initial_s: float = 0.5,
        backoff_max_s: float = 30.0,
        max_queued_events: int = 1000,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        rng: random.Random | None = None,
    ) -> None:
        if not telemetry_hz > 0:
            raise ValueError("telemetry_hz must be > 0")
        if not prefix or prefix.startswith("/") or prefix.endswith("/") or "+" in prefix:
            raise ValueError(f"bad topic prefix {prefix!r}")
        self.address = parse_broker_url(url)
        self.prefix = prefix
        self.client_id = client_id or f"gcs-bridge-{os.getpid()}-{random.getrandbits(32):08x}"
        self.qos = qos
        self.timeout_s = timeout_s
        self.keepalive_s = keepalive_s
        self.backoff_initial_s = backoff_initial_s
        self.backoff_max_s = backoff_max_s
        self._period = 1.0 / telemetry_hz
        self._clock, self._wall, self._rng = clock, wall_clock, rng or random.Random()
        self.status_topic = f"{prefix}/status"
        # Retained values by topic, the status first so a (re)connect announces it first.
        self._retained: dict[str, bytes] = {self.status_topic: b"online"}
        self._dirty: dict[str, None] = {}
        self._events: collections.deque[_Message] = collections.deque(maxlen=max_queued_events)
        self._telemetry: dict[str, _Message] = {}
        self._last_telemetry: dict[str, float] = {}
        self._wake = asyncio.Event()
        self._idle = asyncio.Event()
        self._connected = asyncio.Event()
        self._inflight = 0
        self._client: aiomqtt.Client | None = None
        self._task: asyncio.Task[None] | None = None
        self.connects = 0
        self.dropped_telemetry = 0
        self.dropped_events = 0

    # Lifecycle ----------------------------------------------------------------

    async def __aenter__(self) -> Self:
        self._task = asyncio.create_task(self._run(), name=f"mqtt-publisher {self.client_id}")
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Flush what is queued (bounded by `timeout_s`), say "offline", stop the task."""
        client = self._client
        if client is not None and self.connected:
            self._retained[self.status_topic] = b"offline"
            self._dirty[self.status_topic] = None
            self._wake.set()
            with contextlib.suppress(TimeoutError):
                await self._flush_while_connected(self.timeout_s)
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None

    @property
    def connected(self) -> bool:
        return self._connected.is_set()

    async def wait_connected(self, timeout: float | None = None) -> None:
        """Wait until connected to the broker; TimeoutError after `timeout` seconds."""
        async with asyncio.timeout(timeout):
            await self._connected.wait()

    async def flush(self, timeout: float | None = None) -> None:
        """Wait until everything queued has reached the broker; TimeoutError after `timeout`."""
        async with asyncio.timeout(timeout):
            while True:
                await self._connected.wait()
                if not self._pending():
                    return
                self._idle.clear()
                self._wake.set()
                await self._idle.wait()

    async def _flush_while_connected(self, timeout: float) -> None:
        """Like `flush`, but give up as soon as the connection drops (no waiting to reconnect)."""
        async with asyncio.timeout(timeout):
            while self.connected and self._pending():
                self._idle.clear()
                self._wake.set()
                await self._idle.wait()

    # Publishing (never raises because of the broker) ---------------------------

    def telemetry(self, vehicle_id: str, data: Mapping[str, Any]) -> bool:
        """Publish a vehicle's telemetry, at most `telemetry_hz` per vehicle; True if accepted."""
        topic = self._vehicle_topic(vehicle_id, "telemetry")
        now = self._clock()
        last = self._last_telemetry.get(vehicle_id)
        # 0.1 % slack: a sender on a fixed period must not lose every other sample to jitter.
        if last is not None and now - last < 0.999 * self._period:
            return False
        if not self.connected:
            self.dropped_telemetry += 1
            return False
        self._last_telemetry[vehicle_id] = now
        payload = {"t": self._wall(), "vehicle": vehicle_id, **data}
        self._telemetry[vehicle_id] = (topic, _json(payload))
        self._wake.set()
        return True

    def plan(self, plan_json: str) -> None:
        """The current plan file (uavugv-plan/1 JSON text), retained on `{prefix}/plan`."""
        self._retain(f"{self.prefix}/plan", plan_json.encode())

    def mission(self, vehicle_id: str, data: Mapping[str, Any]) -> None:
        """A vehicle's current missions, retained on `{prefix}/vehicles/{id}/mission`."""
        self._retain(self._vehicle_topic(vehicle_id, "mission"), _json(dict(data)))

    def event(self, kind: str, **fields: Any) -> None:
        """`{"t": unix time, "kind": kind, **fields}` on `{prefix}/events` (queued offline)."""
        if "t" in fields:
            raise ValueError("event field 't' is reserved for the time")
        message = (f"{self.prefix}/events", _json({"t": self._wall(), "kind": kind, **fields}))
        if len(self._events) == self._events.maxlen:
            self.dropped_events += 1
            log.warning("mqtt: event queue full, dropping the oldest event")
        self._events.append(message)
        self._wake.set()

    def status(self, text: str) -> None:
        """Retained on `{prefix}/status` (the last will replaces it with "offline")."""
        self._retain(self.status_topic, text.encode())

    # Internals -------------------------------------------------------------------

    def _vehicle_topic(self, vehicle_id: str, leaf: str) -> str:
        if not vehicle_id or _FORBIDDEN & set(vehicle_id):
            raise ValueError(f"vehicle id {vehicle_id!r} cannot be a topic level")
        return f"{self.prefix}/vehicles/{vehicle_id}/{leaf}"

    def _retain(self, topic: str, payload: bytes) -> None:
        self._retained[topic] = payload
        self._dirty[topic] = None
        self._wake.set()

    def _pending(self) -> bool:
        return bool(self._dirty or self._events or self._telemetry or self._inflight)

    def _next(self) -> tuple[str, bytes, bool] | None:
        """Retained values first, then events in order, then the latest telemetry."""
        if self._dirty:
            topic = next(iter(self._dirty))
            del self._dirty[topic]
            return (topic, self._retained[topic], True)
        if self._events:
            topic, payload = self._events.popleft()
            return (topic, payload, False)
        if self._telemetry:
            vid = next(iter(self._telemetry))
            topic, payload = self._telemetry.pop(vid)
            return (topic, payload, False)
        return None

    def _requeue(self, message: tuple[str, bytes, bool]) -> None:
        """Put back a message whose publish did not complete (telemetry is just dropped)."""
        topic, payload, retain = message
        if retain:
            self._dirty = {topic: None, **self._dirty}
        elif topic == f"{self.prefix}/events":
            self._events.appendleft((topic, payload))
        else:
            self.dropped_telemetry += 1

    async def _run(self) -> None:
        delay = self.backoff_initial_s
        while True:
            try:
                await self._session()
            except* (aiomqtt.MqttError, OSError, TimeoutError) as group:
                first = group.exceptions[0]
                where = f"{self.address.host}:{self.address.port}"
                if self.connected:
                    log.warning("mqtt: connection to %s lost: %s", where, first)
                else:
                    log.debug("mqtt: cannot connect to %s: %s", where, first)
            except* Exception:
                # A bug here must not take the bridge down: log it and reconnect.
                log.exception("mqtt: publisher failed; reconnecting")
            if self.connected:
                delay = self.backoff_initial_s
            self._connected.clear()
            self._client = None
            self._telemetry.clear()  # stale samples are not worth sending later
            self._idle.set()  # wake flushes: they wait for the next connection instead
            await asyncio.sleep(self._rng.uniform(0.5, 1.0) * delay)
            delay = min(self.backoff_max_s, delay * 2.0)

    async def _session(self) -> None:
        a = self.address
        will = aiomqtt.Will(self.status_topic, b"offline", qos=1, retain=True)
        async with aiomqtt.Client(
            a.host, a.port, username=a.username, password=a.password,
            identifier=self.client_id, will=will, keepalive=self.keepalive_s,
            timeout=self.timeout_s,
        ) as client:  # fmt: skip
            self._client = client
            self.connects += 1
            # Every connect re-publishes every retained value: a restarted broker has lost them.
            self._dirty = dict.fromkeys(self._retained)
            self._connected.set()
            log.info("mqtt: connected to %s:%s as %s", a.host, a.port, self.client_id)
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self._send_loop(client), name="mqtt-send")
                tg.create_task(self._watch(client), name="mqtt-watch")

    async def _watch(self, client: aiomqtt.Client) -> None:
        """Raise MqttError as soon as the connection drops (we subscribe to nothing)."""
        async for _ in client.messages:
            pass

    async def _send_loop(self, client: aiomqtt.Client) -> None:
        while True:
            message = self._next()
            if message is None:
                self._idle.set()
                self._wake.clear()
                await self._wake.wait()
                continue
            topic, payload, retain = message
            self._inflight += 1
            try:
                await client.publish(topic, payload, qos=self.qos, retain=retain,
                                     timeout=self.timeout_s)  # fmt: skip
            except BaseException:
                self._requeue(message)
                raise
            finally:
                self._inflight -= 1


def _json(data: Mapping[str, Any]) -> bytes:
    """Strict JSON; non-finite floats (no fix yet, unknown energy) become null."""
    return json.dumps(_finite(data), separators=(",", ":")).encode()


def _finite(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value
