"""Watch a SITL instance over its second MAVLink port until it is ready to arm.

The probe talks to SERIAL1 (TCP 5762 + 10 i) so that SERIAL0, the bridge's
port, stays free, and asks only for what it needs with
MAV_CMD_SET_MESSAGE_INTERVAL (a copter streams nothing but HEARTBEAT on a
fresh port); intervals are per port, so the bridge's streams are untouched.

Ready means what ArduPilot's own autotest waits for before arming in a mode
that needs a position (GUIDED, AUTO): GPS_RAW_INT fix_type >= 3D, every
EKF_STATUS_REPORT flag of `EKF_REQUIRED` and none of `EKF_FORBIDDEN`
(Copter's position_ok() needs an absolute horizontal position, not constant
position mode, once armed), and SYS_STATUS's MAV_SYS_STATUS_PREARM_CHECK
healthy (the other pre-arm checks of the current mode pass).
"""

from __future__ import annotations

import asyncio
import contextlib
import random
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass

# The codec's own dialect module: what `mavutil.mavlink` is under ArduPilot's dialect, without
# mavutil's process-wide selection; its constants and the classes the codec decodes into.
from pymavlink.dialects.v20 import ardupilotmega as M

from gcs_bridge.mavlink import Backoff, MavlinkCodec
from gcs_bridge.mavlink.preflight import EKF_FORBIDDEN, EKF_REQUIRED, ekf_flag_names
from gcs_bridge.sitl.errors import SitlNotReady
from gcs_bridge.state.clock import ClockRate

__all__ = [
    "EKF_FORBIDDEN",
    "EKF_REQUIRED",
    "ProbeLink",
    "Readiness",
    "connect_probe",
    "measure_clock_rate",
    "wait_ready",
]

# A component id the bridge does not use: ArduPilot routes by (system, component),
# and the probe on SERIAL1 must never look like the bridge on SERIAL0.
PROBE_SYSTEM, PROBE_COMPONENT = 255, M.MAV_COMP_ID_USER1
_READY_STREAMS_US = {
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 500_000,
    M.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 500_000,
    M.MAVLINK_MSG_ID_SYS_STATUS: 500_000,
}
_CONNECT_BACKOFF = Backoff(initial_s=0.05, max_s=1.0)


@dataclass
class Readiness:
    """What the probe has seen of one instance; `ready` once it may arm in GUIDED/AUTO."""

    system_id: int
    connect_error: str | None = None
    heartbeat: tuple[int, int] | None = None  # (autopilot, type) of HEARTBEAT
    fix_type: int | None = None
    ekf_flags: int | None = None
    prearm_ok: bool | None = None
    last_text: str | None = None

    def update(self, msg: M.MAVLink_message) -> None:
        """Take in one message; only the autopilot component of `system_id` counts."""
        if (msg.get_srcSystem(), msg.get_srcComponent()) != (
            self.system_id,
            M.MAV_COMP_ID_AUTOPILOT1,
        ):
            return
        if isinstance(msg, M.MAVLink_heartbeat_message):
            self.heartbeat = (msg.autopilot, msg.type)
        elif isinstance(msg, M.MAVLink_gps_raw_int_message):
            self.fix_type = msg.fix_type
        elif isinstance(msg, M.MAVLink_ekf_status_report_message):
            self.ekf_flags = msg.flags
        elif isinstance(msg, M.MAVLink_sys_status_message):
            self.prearm_ok = _prearm_ok(msg)
        elif isinstance(msg, M.MAVLink_statustext_message):
            self.last_text = msg.text

    @property
    def ekf_missing(self) -> int:
        flags = self.ekf_flags or 0
        return (EKF_REQUIRED & ~flags) | (EKF_FORBIDDEN & flags)

    @property
    def ready(self) -> bool:
        return (
            self.fix_type is not None
            and self.fix_type >= M.GPS_FIX_TYPE_3D_FIX
            and self.ekf_flags is not None
            and self.ekf_missing == 0
            and self.prearm_ok is True
        )

    def describe(self) -> str:
        """One phrase for a timeout message: the last state of each condition."""
        if self.heartbeat is None:
            return f"no HEARTBEAT from system {self.system_id} ({self.connect_error or 'silent'})"
        parts = [
            "no GPS_RAW_INT" if self.fix_type is None else f"GPS fix_type {self.fix_type}",
            "no EKF_STATUS_REPORT" if self.ekf_flags is None else _describe_ekf(self),
            {None: "no SYS_STATUS", True: "pre-arm ok", False: "pre-arm failing"}[self.prearm_ok],
        ]
        if self.last_text:
            parts.append(f"last text {self.last_text!r}")
        return ", ".join(parts)


def _prearm_ok(msg: M.MAVLink_sys_status_message) -> bool:
    bit = M.MAV_SYS_STATUS_PREARM_CHECK
    if not msg.onboard_control_sensors_present & bit:
        return True  # an autopilot that does not report pre-arm state: EKF and GPS decide
    return bool(msg.onboard_control_sensors_health & bit)


def _describe_ekf(state: Readiness) -> str:
    bad = state.ekf_missing
    names = ekf_flag_names(bad)
    detail = f" (wrong: {'|'.join(names)})" if names else ""
    return f"EKF flags {state.ekf_flags:#06x}{detail}"


class ProbeLink:
    """One TCP connection to SERIAL1, framed by the bridge's MAVLink codec."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.codec = MavlinkCodec(src_system=PROBE_SYSTEM, src_component=PROBE_COMPONENT)
        self.reader, self.writer = reader, writer
        self.arrived_s = 0.0  # time.monotonic() of the chunk the last message came in

    async def messages(self) -> AsyncIterator[M.MAVLink_message]:
        while data := await self.reader.read(65536):
            self.arrived_s = time.monotonic()
            for msg in self.codec.feed(data):
                yield msg

    def command(self, system_id: int, command: int, *params: float) -> None:
        """COMMAND_LONG to the autopilot; up to seven params, the rest 0."""
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        msg = M.MAVLink_command_long_message(system_id, M.MAV_COMP_ID_AUTOPILOT1, command, 0, *p)
        self.writer.write(self.codec.pack(msg))

    def request(self, system_id: int, intervals_us: dict[int, int]) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL (param1 message id, param2 interval in us) for each."""
        for msg_id, interval in intervals_us.items():
            self.command(system_id, M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval)


@contextlib.asynccontextmanager
async def connect_probe(address: tuple[str, int], state: Readiness) -> AsyncIterator[ProbeLink]:
    """Connect, retrying while SITL is not listening yet (its accept is the only signal)."""
    rng = random.Random()
    attempt = 0
    while True:
        try:
            reader, writer = await asyncio.open_connection(*address)
            break
        except OSError as exc:
            state.connect_error = f"tcp:{address[0]}:{address[1]}: {exc.strerror or exc}"
            await asyncio.sleep(_CONNECT_BACKOFF.delay(attempt, rng))
            attempt += 1
    try:
        yield ProbeLink(reader, writer)
    finally:
        writer.close()
        with contextlib.suppress(OSError):
            await writer.wait_closed()


async def _watch(address: tuple[str, int], state: Readiness) -> None:
    """Until `state.ready`; a connection that ends is opened again."""
    while True:
        try:
            async with connect_probe(address, state) as probe:
                if await _watch_link(probe, state):
                    return
            state.connect_error = "connection closed"
        except OSError as exc:  # reset while reading
            state.connect_error = f"connection lost: {exc.strerror or exc}"
        state.heartbeat = None
        # A pause before connecting again, so a port that accepts and closes is not a busy loop.
        await asyncio.sleep(_CONNECT_BACKOFF.initial_s)


async def _watch_link(probe: ProbeLink, state: Readiness) -> bool:
    """True once ready; False when the connection ends first. Streams are asked for at the
    first HEARTBEAT: the autopilot is then up to take MAV_CMD_SET_MESSAGE_INTERVAL."""
    async for msg in probe.messages():
        had_heartbeat = state.heartbeat is not None
        state.update(msg)
        if not had_heartbeat and state.heartbeat is not None:
            probe.request(state.system_id, _READY_STREAMS_US)
        if state.ready:
            return True
    return False


async def wait_ready(
    address: tuple[str, int],
    system_id: int,
    *,
    name: str,
    state: Readiness | None = None,
    timeout_s: float = 120.0,
) -> Readiness:
    """Watch `address` (SERIAL1) until system `system_id` is ready to arm; the probe closes.

    `SitlNotReady` naming `name` and the last state seen if that takes over `timeout_s`.
    """
    seen = Readiness(system_id) if state is None else state
    try:
        async with asyncio.timeout(timeout_s):
            await _watch(address, seen)
    except TimeoutError as exc:
        raise SitlNotReady(name, timeout_s, seen.describe()) from exc
    return seen


async def measure_clock_rate(
    address: tuple[str, int],
    system_id: int,
    *,
    window_s: float = 3.0,
    interval_us: int = 200_000,
    timeout_s: float = 30.0,
) -> float:
    """Autopilot seconds per wall second, from SYSTEM_TIME.time_boot_ms over `window_s`.

    TimeoutError if `timeout_s` passes before the window is full.
    """
    clock = ClockRate(window_s=2 * window_s, min_span_s=window_s)
    state = Readiness(system_id)
    async with asyncio.timeout(timeout_s), connect_probe(address, state) as probe:
        probe.request(system_id, {M.MAVLINK_MSG_ID_SYSTEM_TIME: interval_us})
        async for msg in probe.messages():
            if isinstance(msg, M.MAVLink_system_time_message) and (
                msg.get_srcSystem() == system_id
            ):
                clock.add(probe.arrived_s, msg.time_boot_ms)
                rate = clock.rate
                if rate is not None:
                    return rate
    raise ConnectionError(f"tcp:{address[0]}:{address[1]}: closed before the window was full")
