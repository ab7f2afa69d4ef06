"""Loopback transports: a TCP server (like SITL's SERIAL0), a UDP listener, a UDP sender.

A fleet file's `connection` is written from the ground station's side, with
MAVProxy/mavutil-like prefixes, and gcs-bridge reads it that way. The mock
takes the other end of the same string, so one fleet file works for both:

    connection        the GCS                 the mock vehicle
    tcp:HOST:PORT     connects to HOST:PORT   serves TCP there; every client gets every packet
    udpin:HOST:PORT   listens on HOST:PORT    sends there (like SITL's `--out udp:HOST:PORT`)
                                              and hears replies on its own port
    udpout:HOST:PORT  sends to HOST:PORT      listens there, replies to the last sender
    udp:HOST:PORT     (same as udpout)        (same as udpout)

`udp:` follows gcs-bridge, where it means udpout (mavutil's own `udp:` listens).
Port 0 asks for a free port wherever the vehicle listens (`tcp:`, `udpout:`);
`udpin:` needs the GCS's real port. Only loopback hosts are accepted: the mock
never listens on or sends to another network. `tcpin:` (the GCS listens for a
TCP connection) is refused: the mock does not dial out over TCP.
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
# Prefixes as the GCS reads them (gcs_bridge.mavlink.transport): `udp:` is `udpout:`.
_KINDS: dict[str, Kind] = {"tcp": "tcp", "udpin": "udpin", "udpout": "udpout", "udp": "udpout"}
_EXPECTED = "expected tcp:HOST:PORT, udpin:HOST:PORT, udpout:HOST:PORT or udp:HOST:PORT"


class TransportError(ValueError):
    """A connection string the mock cannot serve (bad syntax or a non-loopback host)."""


@dataclass(frozen=True, slots=True)
class ConnectionSpec:
    """A connection as the GCS names it; `str()` is the string a GCS connects with."""

    kind: Kind
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"

    @property
    def vehicle_listens(self) -> bool:
        """The vehicle binds HOST:PORT (tcp, udpout); for udpin it sends to HOST:PORT."""
        return self.kind != "udpin"


def parse_connection(text: str) -> ConnectionSpec:
    """Parse a fleet file's connection string (the GCS's view; loopback hosts only)."""
    parts = text.strip().replace("://", ":").split(":")
    prefix = parts[0].lower()
    if prefix == "tcpin":
        raise TransportError(
            f"connection {text!r}: tcpin (the GCS listens) is not served; "
            "sitl-mock serves TCP, so give the GCS tcp:HOST:PORT"
        )
    if len(parts) != 3 or prefix not in _KINDS:
        raise TransportError(f"connection {text!r}: {_EXPECTED}")
    kind, host, port_text = _KINDS[prefix], parts[1], parts[2]
    try:
        port = int(port_text)
    except ValueError as exc:
        raise TransportError(f"connection {text!r}: port {port_text!r} is not a number") from exc
    if not 0 <= port <= 65535:
        raise TransportError(f"connection {text!r}: port {port} is out of range")
    if kind == "udpin" and port == 0:
        raise TransportError(
            f"connection {text!r}: the vehicle sends to the GCS's udpin port; it cannot be 0"
        )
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
        if self.link.spec.vehicle_listens:  # udpout: answer whoever spoke last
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
        local = (self.spec.host, self.spec.port if self.spec.vehicle_listens else 0)
        try:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _Datagram(self), local_addr=local
            )
        except OSError as exc:
            raise TransportError(f"{self.spec}: cannot open: {exc.strerror or exc}") from exc
        self._transport = transport
        host, port = transport.get_extra_info("sockname")[:2]
        self.local_address = (str(host), int(port))
        if self.spec.vehicle_listens:
            self.bound = ConnectionSpec(self.spec.kind, self.spec.host, int(port))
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
