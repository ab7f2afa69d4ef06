"""Loopback transports: a TCP server (like SITL's SERIAL0), a UDP listener, a UDP sender.

A fleet file's `connection` is written from the ground station's side, with
MAVProxy's prefixes (`vehicle_models.connection` is the grammar), and gcs-bridge
reads it that way. The mock takes the other end of the same string, so one
fleet file works for both:

    connection        the GCS                 the mock vehicle
    tcp:HOST:PORT     connects to HOST:PORT   serves TCP there; every client gets every packet
    udpin:HOST:PORT   listens on HOST:PORT    sends there (like SITL's `--out udp:HOST:PORT`)
                                              and hears replies on its own port
    udpout:HOST:PORT  sends to HOST:PORT      listens there, replies to the last sender
    udp:HOST:PORT     (same as udpout)        (same as udpout)

`udp:` follows gcs-bridge, where it means udpout (mavutil's own `udp:` listens).
Port 0 asks for a free port wherever the vehicle listens (`tcp:`, `udpout:`);
`udpin:` needs the GCS's real port. Only loopback hosts (127.0.0.0/8, `localhost`,
`[::1]`) are served: the mock never listens on or sends to another network, and it
has no serial ports. `servable` applies these rules to a parsed spec.
"""

from __future__ import annotations

import asyncio
import dataclasses
import ipaddress
import logging
from collections.abc import Callable

from vehicle_models.connection import ConnectionSpec, ConnectionStringError, parse_connection

__all__ = [
    "ConnectionSpec",
    "ConnectionStringError",
    "TcpServerLink",
    "TransportError",
    "UdpLink",
    "open_link",
    "parse_connection",
    "servable",
    "vehicle_listens",
]

log = logging.getLogger(__name__)

CLOSE_TIMEOUT_S = 2.0  # how long closing waits for clients to take their last packets

Receiver = Callable[[bytes], None]


class TransportError(ConnectionStringError):
    """A connection the mock cannot serve: not loopback, not UDP/TCP, or its port is taken."""


def vehicle_listens(spec: ConnectionSpec) -> bool:
    """The vehicle binds HOST:PORT (tcp, udpout); for udpin it sends to HOST:PORT."""
    return spec.kind != "udpin"


def servable(connection: str | ConnectionSpec) -> ConnectionSpec:
    """The spec as the mock serves it, its host a loopback IP (`localhost` is 127.0.0.1).

    A string outside the grammar raises `ConnectionStringError`; one the mock cannot
    serve, its subclass `TransportError`.
    """
    spec = connection if isinstance(connection, ConnectionSpec) else parse_connection(connection)
    text = str(connection)
    if not spec.is_network:
        raise TransportError(f"connection {text!r}: sitl-mock serves TCP and UDP, not serial")
    if not vehicle_listens(spec) and spec.port == 0:
        raise TransportError(
            f"connection {text!r}: the vehicle sends to the GCS's udpin port; it cannot be 0"
        )
    return dataclasses.replace(spec, host=_loopback(spec.host, text))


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
            "sitl-mock serves loopback only"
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
        self.bound = dataclasses.replace(self.spec, port=port)

    def send(self, packets: list[bytes]) -> None:
        data = b"".join(packets)
        for client in list(self.clients):
            if client.is_closing():
                self.clients.discard(client)
            elif client.get_write_buffer_size() < 1 << 20:  # a stalled client loses packets
                client.write(data)

    async def close(self) -> None:
        clients = list(self.clients)
        for client in clients:
            client.close()
        self.clients.clear()
        if self._server is not None:
            self._server.close()
            # From Python 3.12 wait_closed also waits for every connection to end, and a
            # client that stopped reading never lets its buffered telemetry drain: bounded.
            try:
                async with asyncio.timeout(CLOSE_TIMEOUT_S):
                    await self._server.wait_closed()
            except TimeoutError:
                for client in clients:
                    client.abort()


class _Datagram(asyncio.DatagramProtocol):
    def __init__(self, link: UdpLink) -> None:
        self.link = link

    def datagram_received(self, data: bytes, addr: tuple[str | object, int]) -> None:
        if vehicle_listens(self.link.spec):  # udpout: answer whoever spoke last
            self.link.peer = (str(addr[0]), int(addr[1]))
        self.link.receiver(data)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable while the GCS is not listening yet: keep sending.
        log.debug("%s: %s", self.link.spec, exc)


class UdpLink:
    """The vehicle's end of a UDP connection, mirroring the GCS's.

    `udpout:`/`udp:` (the GCS sends): bind HOST:PORT and reply to the last sender;
    nothing is sent before the first datagram arrives. `udpin:` (the GCS listens):
    send to HOST:PORT from an ephemeral loopback port and hear replies there.
    """

    def __init__(self, spec: ConnectionSpec, receiver: Receiver) -> None:
        self.spec = spec
        self.receiver = receiver
        self.peer: tuple[str, int] | None = None
        self._transport: asyncio.DatagramTransport | None = None
        self.bound: ConnectionSpec = spec
        self.local_address: tuple[str, int] | None = None

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        listens = vehicle_listens(self.spec)
        local = (self.spec.host, self.spec.port if listens else 0)
        try:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _Datagram(self), local_addr=local
            )
        except OSError as exc:
            raise TransportError(f"{self.spec}: cannot open: {exc.strerror or exc}") from exc
        self._transport = transport
        host, port = transport.get_extra_info("sockname")[:2]
        self.local_address = (str(host), int(port))
        if listens:
            self.bound = dataclasses.replace(self.spec, port=int(port))
        else:
            self.peer = (self.spec.host, self.spec.port)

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
