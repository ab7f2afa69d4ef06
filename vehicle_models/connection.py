"""MAVLink connection strings, the one grammar the fleet file, the bridge and the mock share.

A string is written from the ground station's side, with MAVProxy's prefixes:

    tcp:HOST:PORT        the GCS connects to a TCP server there (ArduPilot SITL's SERIAL0)
    udpin:HOST:PORT      the GCS listens there
    udpout:HOST:PORT     the GCS sends there
    udp:HOST:PORT        the same as udpout: here (MAVProxy reads it as udpin)
    serial:DEVICE:BAUD   a serial port

The network kinds may also be written `KIND://HOST:PORT`, kinds are case-insensitive, and
an IPv6 host may stand in brackets (`udpin:[::1]:14550`; without them the last colon ends
the host, as the bridge has always read it). `str()` of a spec writes the canonical form,
brackets included, and parses back to the same spec. PORT is 0-65535: 0 asks for a free
port, which only the side that listens can use, so each side checks that for itself (the
bridge in `gcs_bridge.mavlink.transport`, the mock in `sitl_mock.transport`). BAUD is a
positive number.

Nothing here opens a socket or imports pymavlink: the fleet file validates its strings with
this module at load, before anything connects.
"""

from __future__ import annotations

import ipaddress
import re
from dataclasses import dataclass
from typing import Literal

__all__ = ["FORMS", "ConnectionSpec", "ConnectionStringError", "Kind", "parse_connection"]

Kind = Literal["tcp", "udpin", "udpout", "serial"]
_KINDS: dict[str, Kind] = {
    "tcp": "tcp",
    "udpin": "udpin",
    "udpout": "udpout",
    # MAVProxy/mavutil read `udp:` as udpin (listen); the bridge and the mock have always read
    # it as udpout, so it stays udpout here.
    "udp": "udpout",
    "serial": "serial",
}
FORMS = "tcp:HOST:PORT, udpin:HOST:PORT, udpout:HOST:PORT, udp:HOST:PORT or serial:DEVICE:BAUD"
# A host name or IPv4 address; an IPv6 address (it has colons) is checked by `ipaddress`.
_NAME = re.compile(r"[A-Za-z0-9._-]+")
_DEVICE = re.compile(r"\S+")
_DIGITS = re.compile(r"[0-9]+")
_NO_TCPIN = (
    "tcpin (the ground station listens for TCP) is not supported: vehicles serve TCP, "
    "so the ground station connects with tcp:HOST:PORT"
)
MAX_PORT = 65535


class ConnectionStringError(ValueError):
    """A connection string that is not in the grammar, or that a side cannot use; the message
    quotes the string and names the problem."""


@dataclass(frozen=True, slots=True)
class ConnectionSpec:
    """A parsed connection; for `serial`, `host` is the device and `port` the baud."""

    kind: Kind
    host: str
    port: int

    def __post_init__(self) -> None:
        problem = _problem(self.kind, self.host, self.port)
        if problem is not None:
            raise _error(f"{self.kind}:{self.host}:{self.port}", problem)

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host and self.is_network else self.host
        return f"{self.kind}:{host}:{self.port}"

    @property
    def is_network(self) -> bool:
        """TCP or UDP (a host and a port), not a serial device."""
        return self.kind != "serial"

    @property
    def is_stream(self) -> bool:
        """A byte stream with a connection to re-open (TCP, serial), not datagrams."""
        return self.kind in ("tcp", "serial")


def parse_connection(text: str) -> ConnectionSpec:
    """The spec of a connection string; `ConnectionStringError` names what is wrong."""
    head, sep, rest = text.strip().partition(":")
    if head.lower() == "tcpin":
        raise _error(text, _NO_TCPIN)
    kind = _KINDS.get(head.lower())
    if not sep or kind is None:
        raise _error(text, f"expected {FORMS}")
    if kind != "serial" and rest.startswith("//"):
        rest = rest[2:]  # tcp://HOST:PORT, as MAVSDK and URLs write it
    host, sep, number = rest.rpartition(":")
    if not sep or not host or not number:
        what = "DEVICE:BAUD" if kind == "serial" else "HOST:PORT"
        raise _error(text, f"expected {head.lower()}:{what}")
    if not _DIGITS.fullmatch(number):
        raise _error(text, f"{'baud' if kind == 'serial' else 'port'} {number!r} is not a number")
    if kind != "serial" and host.startswith("[") and host.endswith("]"):
        host = host[1:-1]  # [::1]
    problem = _problem(kind, host, int(number))
    if problem is not None:
        raise _error(text, problem)
    return ConnectionSpec(kind, host, int(number))


def _problem(kind: str, host: str, port: int) -> str | None:
    """What is wrong with these parts of a spec, or None."""
    if kind not in _KINDS.values():
        return f"unknown kind {kind!r}; expected {FORMS}"
    if kind == "serial":
        if not _DEVICE.fullmatch(host):
            return f"device {host!r} must be a name without spaces"
        return None if port > 0 else f"baud {port} must be positive"
    if not 0 <= port <= MAX_PORT:
        return f"port {port} is out of range 0-{MAX_PORT}"
    if ":" in host:
        try:
            ipaddress.IPv6Address(host)
        except ValueError:
            return f"host {host!r} has colons but is not an IPv6 address"
        return None
    if not _NAME.fullmatch(host):
        return f"host {host!r} is not a host name or an IP address"
    return None


def _error(text: str, problem: str) -> ConnectionStringError:
    return ConnectionStringError(f"connection {text!r}: {problem}")
