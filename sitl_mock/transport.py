"""Loopback transports: a TCP server (like SITL's SERIAL0), UDP listen and UDP send.

Connection strings are the fleet file's: `tcp:HOST:PORT` (a server that
accepts many clients and streams to all of them), `udp:HOST:PORT` or
`udpin:HOST:PORT` (listen, reply to the last sender), `udpout:HOST:PORT`
(send to that address). Only loopback hosts are accepted: the mock never
listens on or sends to another network.
"""

from __future__ import annotations

import asyncio
import ipaddress
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

__all__ = [
    "ConnectionSpec",
    "TcpServerLink",
    "TransportError",
    "UdpLink",
    "open_link",
    "parse_connection",
]

log = logging.getLogger(__name__)

Receiver = Callable[[bytes], None]
Kind = Literal["tcp", "udpin", "udpout"]
_KINDS: dict[str, Kind] = {"tcp": "tcp", "tcpin": "tcp", "udp": "udpin", "udpin": "udpin"}
_KINDS["udpout"] = "udpout"


class TransportError(ValueError):
    """A connection string the mock cannot serve (bad syntax or a non-loopback host)."""


@dataclass(frozen=True, slots=True)
class ConnectionSpec:
    kind: Kind
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


def parse_connection(text: str) -> ConnectionSpec:
    """Parse `tcp:HOST:PORT`, `udp:`/`udpin:HOST:PORT` or `udpout:HOST:PORT` (loopback only)."""
    parts = text.strip().replace("://", ":").split(":")
    if len(parts) != 3 or parts[0].lower() not in _KINDS:
        raise TransportError(
            f"connection {text!r}: expected tcp:HOST:PORT, udpin:HOST:PORT or udpout:HOST:PORT"
        )
    kind, host, port_text = _KINDS[parts[0].lower()], parts[1], parts[2]
    try:
        port = int(port_text)
    except ValueError as exc:
        raise TransportError(f"connection {text!r}: port {port_text!r} is not a number") from exc
    if not 0 <= port <= 65535 or (kind == "udpout" and port == 0):
        raise TransportError(f"connection {text!r}: port {port} is out of range")
    return ConnectionSpec(kind, _loopback(host, text), port)


def _loopback(host: str, text: str) -> str:
    if host.lower() == "localhost":
        return "127.0.0.1"
    try:
        addr = ipaddress.ip_address(host)
    except ValueError as exc:
        raise TransportError(f"connection {text!r}: host {host!r} is not an IP address") from exc
    if not addr.is_loopback:
        raise TransportError(
            f"connection {text!r}: host {host} is not a loopback address; "
            "sitl-mock serves 127.0.0.1 only"
        )
    return str(addr)


class _TcpClient(asyncio.Protocol):
    def __init__(self, server: TcpServerLink) -> None:
        self.server = server
        self.transport: asyncio.Transport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self.transport = transport
        self.server.clients.add(transport)

    def data_received(self, data: bytes) -> None:
        self.server.receiver(data)

    def connection_lost(self, exc: Exception | None) -> None:
        if self.transport is not None:
            self.server.clients.discard(self.transport)


class TcpServerLink:
    """A TCP server on loopback: every connected client gets every packet."""

    def __init__(self, spec: ConnectionSpec, receiver: Receiver) -> None:
        self.spec = spec
        self.receiver = receiver
        self.clients: set[asyncio.Transport] = set()
        self._server: asyncio.Server | None = None
        self.bound: ConnectionSpec = spec

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            self._server = await loop.create_server(
                lambda: _TcpClient(self), self.spec.host, self.spec.port, reuse_address=True
            )
        except OSError as exc:
            raise TransportError(f"{self.spec}: cannot listen: {exc.strerror or exc}") from exc
        port = self._server.sockets[0].getsockname()[1]
        self.bound = ConnectionSpec("tcp", self.spec.host, port)

    def send(self, packets: list[bytes]) -> None:
        data = b"".join(packets)
        for client in list(self.clients):
            if client.is_closing():
                self.clients.discard(client)
            elif client.get_write_buffer_size() < 1 << 20:  # a stalled client loses packets
                client.write(data)

    async def close(self) -> None:
        for client in list(self.clients):
            client.close()
        self.clients.clear()
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()


class _Datagram(asyncio.DatagramProtocol):
    def __init__(self, link: UdpLink) -> None:
        self.link = link

    def datagram_received(self, data: bytes, addr: tuple[str | object, int]) -> None:
        if self.link.spec.kind == "udpin":
            self.link.peer = (str(addr[0]), int(addr[1]))
        self.link.receiver(data)

    def error_received(self, exc: Exception) -> None:
        log.debug("%s: %s", self.link.spec, exc)


class UdpLink:
    """`udpin`: listen and reply to the last sender; `udpout`: send to a fixed address."""

    def __init__(self, spec: ConnectionSpec, receiver: Receiver) -> None:
        self.spec = spec
        self.receiver = receiver
        self.peer: tuple[str, int] | None = None
        self._transport: asyncio.DatagramTransport | None = None
        self.bound: ConnectionSpec = spec

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            if self.spec.kind == "udpin":
                transport, _ = await loop.create_datagram_endpoint(
                    lambda: _Datagram(self), local_addr=(self.spec.host, self.spec.port)
                )
            else:
                self.peer = (self.spec.host, self.spec.port)
                transport, _ = await loop.create_datagram_endpoint(
                    lambda: _Datagram(self), local_addr=(self.spec.host, 0)
                )
        except OSError as exc:
            raise TransportError(f"{self.spec}: cannot open: {exc.strerror or exc}") from exc
        self._transport = transport
        port = transport.get_extra_info("sockname")[1]
        self.bound = ConnectionSpec(self.spec.kind, self.spec.host, port)

    def send(self, packets: list[bytes]) -> None:
        if self._transport is None or self.peer is None:
            return
        for packet in packets:  # one MAVLink packet per datagram, as autopilots send them
            self._transport.sendto(packet, self.peer)

    async def close(self) -> None:
        if self._transport is not None:
            self._transport.close()


def open_link(spec: ConnectionSpec, receiver: Receiver) -> TcpServerLink | UdpLink:
    """The link object for `spec`; call `await link.start()` to bind it."""
    if spec.kind == "tcp":
        return TcpServerLink(spec, receiver)
    return UdpLink(spec, receiver)
