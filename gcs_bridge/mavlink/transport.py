"""Byte transports under a MAVLink link: TCP client, UDP listen, UDP send, serial.

Connection strings are the fleet file's (`vehicle_models.connection` is their grammar), read
from the ground station's side:

    tcp:HOST:PORT          connect to a TCP server (ArduPilot SITL's SERIAL0)
    udpin:HOST:PORT        listen; reply to whoever sent the last datagram
    udpout:HOST:PORT       send to that address (also `udp:HOST:PORT`)
    serial:DEVICE:BAUD     a serial port (needs pyserial)

Port 0 (a free port) only works where the ground station listens, so `ground_station_spec`
refuses it for tcp and udpout.

A transport only moves bytes: `read()` returns the next chunk (a TCP segment,
a datagram), `write()` never blocks (a stalled peer loses packets rather than
stalling the event loop), and `read()` raises `TransportClosed` when the
connection ends.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import random
from dataclasses import dataclass
from typing import Any, Protocol

from gcs_bridge.mavlink.errors import TransportUnavailable
from vehicle_models.connection import ConnectionSpec, ConnectionStringError, parse_connection

__all__ = [
    "Backoff",
    "ConnectionSpec",
    "Transport",
    "TransportClosed",
    "ground_station_spec",
    "open_transport",
    "parse_connection",
]

log = logging.getLogger(__name__)

# A peer that does not read for this long a backlog is stalled: drop, do not buffer forever.
MAX_WRITE_BACKLOG = 1 << 20


class TransportClosed(ConnectionError):
    """The connection ended (EOF, reset, or closed by us)."""


def ground_station_spec(connection: str | ConnectionSpec) -> ConnectionSpec:
    """The spec the bridge opens; `ConnectionStringError` for a string it cannot use.

    Port 0 asks for a free port, which only a listener can pick: udpin may, but tcp and
    udpout connect and send to HOST:PORT, so they need the real one.
    """
    spec = connection if isinstance(connection, ConnectionSpec) else parse_connection(connection)
    if spec.port == 0 and spec.kind in ("tcp", "udpout"):
        raise ConnectionStringError(
            f"connection {str(connection)!r}: port 0 is no port to connect to; "
            "only udpin (the ground station listens) may pick a free one"
        )
    return spec


class Transport(Protocol):
    """What a link needs from its connection."""

    spec: ConnectionSpec

    @property
    def local_address(self) -> tuple[str, int] | None: ...

    async def read(self) -> bytes: ...

    def write(self, data: bytes) -> None: ...

    def abort(self) -> None: ...

    async def close(self) -> None: ...


class _Inbox:
    """Chunks from a protocol callback to `read()`, ending with the reason the connection ended."""

    def __init__(self) -> None:
        self._queue: asyncio.Queue[bytes | BaseException] = asyncio.Queue()
        self.closed = False

    def put(self, data: bytes) -> None:
        if not self.closed:
            self._queue.put_nowait(data)

    def end(self, exc: BaseException | None) -> None:
        if not self.closed:
            self.closed = True
            reason = TransportClosed(str(exc) if exc else "connection closed")
            if exc is not None:
                reason.__cause__ = exc
            self._queue.put_nowait(reason)

    async def get(self) -> bytes:
        item = await self._queue.get()
        if isinstance(item, BaseException):
            self._queue.put_nowait(item)  # every later read fails the same way
            raise item
        return item


class _StreamProtocol(asyncio.Protocol):
    def __init__(self, inbox: _Inbox) -> None:
        self.inbox = inbox

    def data_received(self, data: bytes) -> None:
        self.inbox.put(data)

    def eof_received(self) -> bool | None:
        self.inbox.end(None)
        return None

    def connection_lost(self, exc: Exception | None) -> None:
        self.inbox.end(exc)


class TcpTransport:
    """A TCP client connection."""

    def __init__(self, spec: ConnectionSpec, transport: asyncio.Transport, inbox: _Inbox) -> None:
        self.spec = spec
        self._transport = transport
        self._inbox = inbox

    @classmethod
    async def open(cls, spec: ConnectionSpec) -> TcpTransport:
        inbox = _Inbox()
        loop = asyncio.get_running_loop()
        transport, _ = await loop.create_connection(
            lambda: _StreamProtocol(inbox), spec.host, spec.port
        )
        return cls(spec, transport, inbox)

    @property
    def local_address(self) -> tuple[str, int] | None:
        name = self._transport.get_extra_info("sockname")
        return (str(name[0]), int(name[1])) if name else None

    async def read(self) -> bytes:
        return await self._inbox.get()

    def write(self, data: bytes) -> None:
        if self._transport.is_closing():
            return
        if self._transport.get_write_buffer_size() > MAX_WRITE_BACKLOG:
            log.warning("%s: peer is not reading; dropping %d bytes", self.spec, len(data))
            return
        self._transport.write(data)

    def abort(self) -> None:
        self._transport.abort()
        self._inbox.end(None)

    async def close(self) -> None:
        self._transport.close()
        self._inbox.end(None)


class _DatagramProtocol(asyncio.DatagramProtocol):
    def __init__(self, owner: UdpTransport) -> None:
        self.owner = owner

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.owner.received_from(data, (str(addr[0]), int(addr[1])))

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable while nobody listens yet: not the end of the link.
        log.debug("%s: %s", self.owner.spec, exc)

    def connection_lost(self, exc: Exception | None) -> None:
        self.owner.inbox.end(exc)


class UdpTransport:
    """`udpin`: bound to HOST:PORT, replies to the last sender; `udpout`: sends to HOST:PORT."""

    def __init__(self, spec: ConnectionSpec) -> None:
        self.spec = spec
        self.inbox = _Inbox()
        self.peer: tuple[str, int] | None = (
            (spec.host, spec.port) if spec.kind == "udpout" else None
        )
        self._transport: asyncio.DatagramTransport | None = None

    @classmethod
    async def open(cls, spec: ConnectionSpec) -> UdpTransport:
        self = cls(spec)
        loop = asyncio.get_running_loop()
        if spec.kind == "udpin":
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _DatagramProtocol(self), local_addr=(spec.host, spec.port)
            )
        else:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _DatagramProtocol(self), remote_addr=(spec.host, spec.port)
            )
        self._transport = transport
        return self

    def received_from(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.spec.kind == "udpin":
            self.peer = addr
        self.inbox.put(data)

    @property
    def local_address(self) -> tuple[str, int] | None:
        if self._transport is None:
            return None
        name = self._transport.get_extra_info("sockname")
        return (str(name[0]), int(name[1]))

    async def read(self) -> bytes:
        return await self.inbox.get()

    def write(self, data: bytes) -> None:
        if self._transport is None or self._transport.is_closing() or self.peer is None:
            return  # udpin before the vehicle's first datagram: nobody to send to yet
        if self.spec.kind == "udpout":
            self._transport.sendto(data)
        else:
            self._transport.sendto(data, self.peer)

    def abort(self) -> None:
        if self._transport is not None:
            self._transport.abort()
        self.inbox.end(None)

    async def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
        self.inbox.end(None)


class SerialTransport:
    """A serial port read through the event loop's reader callback (POSIX; needs pyserial)."""

    def __init__(self, spec: ConnectionSpec, port: Any) -> None:
        self.spec = spec
        self._port = port
        self._inbox = _Inbox()
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(port.fileno(), self._readable)

    @classmethod
    async def open(cls, spec: ConnectionSpec) -> SerialTransport:
        try:
            import serial
        except ImportError as exc:
            raise TransportUnavailable(
                f"{spec}: serial links need pyserial (pip install pyserial)"
            ) from exc
        try:
            # timeout=0 / write_timeout=0: reads and writes return at once, never block the loop.
            port = serial.Serial(spec.host, spec.port, timeout=0, write_timeout=0)
        except serial.SerialException as exc:
            raise OSError(f"{spec}: {exc}") from exc
        return cls(spec, port)

    @property
    def local_address(self) -> tuple[str, int] | None:
        return None

    def _readable(self) -> None:
        try:
            data = self._port.read(self._port.in_waiting or 1)
        except Exception as exc:  # pyserial raises SerialException and OSError alike
            self._shutdown(exc)
            return
        if data:
            self._inbox.put(bytes(data))

    async def read(self) -> bytes:
        return await self._inbox.get()

    def write(self, data: bytes) -> None:
        try:
            self._port.write(data)
        except Exception as exc:  # a full output buffer times out at once: drop the packet
            log.warning("%s: write failed: %s", self.spec, exc)

    def _shutdown(self, exc: BaseException | None) -> None:
        with contextlib.suppress(Exception):
            self._loop.remove_reader(self._port.fileno())
        with contextlib.suppress(Exception):
            self._port.close()
        self._inbox.end(exc)

    def abort(self) -> None:
        self._shutdown(None)

    async def close(self) -> None:
        self._shutdown(None)


@dataclass(frozen=True, slots=True)
class Backoff:
    """Delay before reconnect attempt n: min(max_s, initial_s * factor**n), minus up to
    `jitter` of it at random, so a fleet of links does not reconnect in lockstep."""

    initial_s: float = 0.25
    max_s: float = 8.0
    factor: float = 2.0
    jitter: float = 0.5

    def __post_init__(self) -> None:
        if not (0 < self.initial_s <= self.max_s) or self.factor < 1 or not 0 <= self.jitter < 1:
            raise ValueError(f"{self}: need 0 < initial_s <= max_s, factor >= 1, 0 <= jitter < 1")

    def delay(self, attempt: int, rng: random.Random) -> float:
        base = min(self.max_s, self.initial_s * self.factor ** min(attempt, 64))
        return base * (1.0 - self.jitter * rng.random())


async def open_transport(spec: ConnectionSpec) -> Transport:
    """Open the transport for `spec`; OSError if it cannot be opened now."""
    if spec.kind == "tcp":
        return await TcpTransport.open(spec)
    if spec.kind == "serial":
        return await SerialTransport.open(spec)
    return await UdpTransport.open(spec)
