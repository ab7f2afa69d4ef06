"""The outcomes of talking to a vehicle, each its own type.

A rejection (the vehicle answered "no") is not a timeout (it never answered),
and neither is a lost link (it stopped sending heartbeats): callers retry a
timeout, report a rejection, and wait for the link to come back.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

# A bad connection string is the grammar's error, shared with the fleet file and the mock: a
# ValueError raised before any MAVLink is spoken, so not a MavlinkError.
from vehicle_models.connection import ConnectionStringError

__all__ = [
    "CommandError",
    "CommandNotConfirmed",
    "CommandRejected",
    "CommandTimeout",
    "ConnectionStringError",
    "HeartbeatTimeout",
    "LinkLost",
    "MavlinkError",
    "MissionError",
    "MissionMismatch",
    "MissionRejected",
    "MissionTimeout",
    "ModeNotSupported",
    "TransportUnavailable",
    "mavlink_name",
    "short_name",
]


class MavlinkError(Exception):
    """Base of every error of the bridge's MAVLink layer."""


class TransportUnavailable(MavlinkError):
    """The transport cannot be opened on this machine (e.g. serial without pyserial)."""


class LinkLost(MavlinkError):
    """The vehicle stopped sending heartbeats (or the link closed) while we waited for it."""


class HeartbeatTimeout(MavlinkError, TimeoutError):
    """No heartbeat from the vehicle arrived in time."""


class CommandError(MavlinkError):
    """A COMMAND_LONG / COMMAND_INT did not succeed."""


class CommandRejected(CommandError):
    """The vehicle answered the command with a COMMAND_ACK result other than ACCEPTED.

    `reason` is what the autopilot said about it in STATUSTEXT around the ACK (ArduPilot
    explains a refused arm with "Arm: ..." / "PreArm: ..." texts), None if it said nothing.
    """

    def __init__(self, command: int, result: int, reason: str | None = None) -> None:
        self.command = command
        self.result = result
        self.reason = reason
        why = f" ({reason})" if reason else ""
        super().__init__(
            f"{short_name('MAV_CMD', command)} rejected: {short_name('MAV_RESULT', result)}{why}"
        )


class CommandNotConfirmed(CommandError, TimeoutError):
    """The vehicle accepted a command, but its telemetry did not show the effect in time.

    SITL acknowledges MAV_CMD_BATTERY_RESET even when it changes nothing, and a copter told to
    fly somewhere may never get there: an ACK alone confirms neither.
    """


class CommandTimeout(CommandError, TimeoutError):
    """No COMMAND_ACK arrived after every attempt (or it stayed IN_PROGRESS too long)."""

    def __init__(self, command: int, attempts: int, *, detail: str | None = None) -> None:
        self.command = command
        self.attempts = attempts
        what = detail or f"no COMMAND_ACK after {attempts} attempts"
        super().__init__(f"{mavlink_name('MAV_CMD', command)}: {what}")


class ModeNotSupported(CommandError, ValueError):
    """The autopilot has no flight mode of that name."""

    def __init__(self, mode: str, autopilot: str) -> None:
        self.mode = mode
        self.autopilot = autopilot
        super().__init__(f"{autopilot} has no mode {mode!r}")


class MissionError(MavlinkError):
    """A mission upload or download did not succeed."""


class MissionRejected(MissionError):
    """The vehicle ended the transfer with a MISSION_ACK result other than ACCEPTED."""

    def __init__(self, result: int) -> None:
        self.result = result
        super().__init__(f"mission rejected: {mavlink_name('MAV_MISSION_RESULT', result)}")


class MissionTimeout(MissionError, TimeoutError):
    """A step of the mission protocol got no answer after every retry."""


class MissionMismatch(MissionError):
    """The mission downloaded to confirm an upload differs from what was uploaded.

    `seq` is the index of the first differing item in the uploaded list (None when the item
    counts differ) and `command` its MAV_CMD.
    """

    def __init__(self, message: str, seq: int | None = None, command: int | None = None) -> None:
        self.seq = seq
        self.command = command
        super().__init__(message)


def mavlink_name(enum: str, value: int) -> str:
    """`value` of MAVLink enum `enum` by its name: "MAV_RESULT_DENIED (2)", "MAV_CMD 31999"."""
    number = int(value)
    entry = mavlink.enums.get(enum, {}).get(number)
    if entry is not None and not entry.name.endswith("_ENUM_END"):
        return f"{entry.name} ({number})"
    name = getattr(value, "name", None)  # a member of ours this pymavlink does not know yet
    return f"{name} ({number})" if name else f"{enum} {number}"


def short_name(enum: str, value: int) -> str:
    """`value` of MAVLink enum `enum` by its bare name: "MAV_RESULT_DENIED", "MAV_CMD 31999"."""
    number = int(value)
    entry = mavlink.enums.get(enum, {}).get(number)
    if entry is not None and not entry.name.endswith("_ENUM_END"):
        return str(entry.name)
    name = getattr(value, "name", None)
    return f"{enum}_{name}" if name else f"{enum} {number}"
