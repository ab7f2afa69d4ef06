"""Connection strings: the one grammar of the fleet file, the bridge and the mock."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from vehicle_models.connection import ConnectionSpec, ConnectionStringError, parse_connection

# A udev serial name with colons in it: the baud is after the last one.
BY_PATH = "/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0-port0"


@pytest.mark.parametrize(
    ("text", "spec"),
    [
        ("tcp:127.0.0.1:5760", ConnectionSpec("tcp", "127.0.0.1", 5760)),
        ("udpin:0.0.0.0:14550", ConnectionSpec("udpin", "0.0.0.0", 14550)),
        ("udpout:127.0.0.1:14550", ConnectionSpec("udpout", "127.0.0.1", 14550)),
        ("udp:127.0.0.1:14550", ConnectionSpec("udpout", "127.0.0.1", 14550)),
        ("serial:/dev/ttyUSB0:57600", ConnectionSpec("serial", "/dev/ttyUSB0", 57600)),
        ("serial:COM3:115200", ConnectionSpec("serial", "COM3", 115200)),
        ("tcp://localhost:5760", ConnectionSpec("tcp", "localhost", 5760)),
        ("TCP:sitl.local:5760", ConnectionSpec("tcp", "sitl.local", 5760)),
        ("  udpin:127.0.0.1:0 ", ConnectionSpec("udpin", "127.0.0.1", 0)),
        ("tcp:127.0.0.1:0", ConnectionSpec("tcp", "127.0.0.1", 0)),
        ("udpin:[::1]:14550", ConnectionSpec("udpin", "::1", 14550)),
        ("udpin:::1:14550", ConnectionSpec("udpin", "::1", 14550)),
        ("udpout://[fe80::1%eth0]:14550", ConnectionSpec("udpout", "fe80::1%eth0", 14550)),
        (
            "serial:/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0-port0:921600",
            ConnectionSpec(
                "serial", "/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0-port0", 921600
            ),
        ),
    ],
)
def test_accepted_forms(text: str, spec: ConnectionSpec) -> None:
    """Each form parses into kind, host/device and port/baud; udp: is udpout (MAVProxy reads it
    as udpin); KIND:// is KIND:; an IPv6 host may stand in brackets."""
    assert parse_connection(text) == spec


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("", "expected tcp:HOST:PORT"),
        ("tcp", "expected tcp:HOST:PORT"),
        ("ftp:host:1", "expected tcp:HOST:PORT"),
        ("tcpin:127.0.0.1:5760", "tcpin"),
        ("tcp:127.0.0.1", "expected tcp:HOST:PORT"),
        ("tcp::5760", "expected tcp:HOST:PORT"),
        ("serial:/dev/ttyUSB0", "expected serial:DEVICE:BAUD"),
        ("tcp:h:port", "port 'port' is not a number"),
        ("tcp:h:+1", "port '+1' is not a number"),
        ("tcp:h:", "expected tcp:HOST:PORT"),
        ("udpout:h:70000", "port 70000 is out of range"),
        ("serial:/dev/ttyUSB0:0", "baud 0 must be positive"),
        ("tcp:a:b:5760", "not an IPv6 address"),
        ("udpin:[::1:14550", "not an IPv6 address"),
        ("tcp:my host:5760", "is not a host name"),
        ("tcp:[]:5760", "is not a host name"),
    ],
)
def test_refused_forms_name_the_problem(text: str, problem: str) -> None:
    """A string outside the grammar is one ConnectionStringError (a ValueError) that quotes it
    and names what is wrong, on one line."""
    with pytest.raises(ConnectionStringError) as info:
        parse_connection(text)
    message = str(info.value)
    assert isinstance(info.value, ValueError)
    assert message.startswith(f"connection {text!r}: ") and problem in message
    assert "\n" not in message


def test_a_spec_is_valid_by_construction() -> None:
    """A spec built directly obeys the grammar too, so every spec prints a parsable string."""
    with pytest.raises(ConnectionStringError, match="out of range"):
        ConnectionSpec("udpin", "127.0.0.1", 65536)
    with pytest.raises(ConnectionStringError, match="unknown kind"):
        ConnectionSpec("udp", "127.0.0.1", 1)  # type: ignore[arg-type]


names = st.from_regex(r"[A-Za-z0-9][A-Za-z0-9.-]{0,20}", fullmatch=True)
ipv4 = st.ip_addresses(v=4).map(str)
ipv6 = st.ip_addresses(v=6).map(str)
ports = st.integers(0, 65535)


@st.composite
def network_strings(draw: st.DrawFn) -> str:
    """tcp/udpin/udpout/udp strings, in every spelling the grammar accepts."""
    prefix = draw(st.sampled_from(["tcp", "udpin", "udpout", "udp", "TCP", "Udp"]))
    slashes = draw(st.sampled_from(["", "//"]))
    host = draw(st.one_of(names, ipv4, ipv6))
    if draw(st.booleans()):
        host = f"[{host}]"  # brackets are optional around any host, needed around none
    port = draw(ports)
    zeros = "0" * draw(st.integers(0, 2))
    return f"{prefix}:{slashes}{host}:{zeros}{port}"


devices = st.from_regex(
    r"(/dev/tty[A-Za-z0-9]{1,8}|COM[0-9]{1,2}|/dev/serial/by-path/[a-z0-9:.-]{1,30})",
    fullmatch=True,
)
serial_strings = st.builds("serial:{}:{}".format, devices, st.integers(1, 4_000_000))


# Strings near the grammar, many of them refused: KIND:HOST:NUMBER with odd parts.
near_misses = st.builds(
    "{}:{}:{}".format,
    st.sampled_from(["tcp", "udpin", "udp", "serial", "tcpin", "ftp", "", "tcp:/"]),
    st.text(alphabet="ab01.:[]%/- ", max_size=12),
    st.text(alphabet="0123456789+_ x", max_size=7),
)


@given(st.one_of(network_strings(), serial_strings, near_misses))
def test_every_accepted_string_round_trips_through_str(text: str) -> None:
    """Whatever the grammar accepts, str(spec) is a canonical string that parses to the same
    spec (and is its own canonical form); anything else is a ConnectionStringError."""
    try:
        spec = parse_connection(text)
    except ConnectionStringError:
        return
    canonical = str(spec)
    assert parse_connection(canonical) == spec
    assert str(parse_connection(canonical)) == canonical


@given(st.sampled_from(["tcp", "udpin", "udpout"]), ipv6, ports)
def test_ipv6_hosts_print_in_brackets(kind: str, host: str, port: int) -> None:
    """An IPv6 host prints in brackets, so its colons cannot be taken for the port's."""
    spec = ConnectionSpec(kind, host, port)  # type: ignore[arg-type]
    assert str(spec) == f"{kind}:[{host}]:{port}"
    assert parse_connection(str(spec)) == spec
