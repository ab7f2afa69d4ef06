"""The outcomes of talking to a vehicle, each its own type.

A rejection (the vehicle answered "no") is not a timeout (it never answered),
and neither is a lost link (it stopped sending heartbeats): callers retry a
timeout, report a rejection, and wait for the link to come back.
"""

from __future__ import annotations

__all__ = [
    "CommandError",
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
]


class MavlinkError(Exception):
    """Base of every error of the bridge's MAVLink layer."""


class ConnectionStringError(MavlinkError, ValueError):
    """A connection string the bridge cannot use; the message names it."""


class TransportUnavailable(MavlinkError):
    """The transport cannot be opened on this machine (e.g. serial without pyserial)."""


class LinkLost(MavlinkError):
    """The vehicle stopped sending heartbeats (or the link closed) while we waited for it."""


class HeartbeatTimeout(MavlinkError, TimeoutError):
    """No heartbeat from the vehicle arrived in time."""


class CommandError(MavlinkError):
    """A COMMAND_LONG / COMMAND_INT did not succeed."""


class CommandRejected(CommandError):
    """The vehicle answered the command with a COMMAND_ACK result other than ACCEPTED."""

    def __init__(self, command: int, result: int) -> None:
        self.command = command
        self.result = result
        super().__init__(f"command {command} rejected: {_name(result)}")


class CommandTimeout(CommandError, TimeoutError):
    """No COMMAND_ACK arrived after every attempt."""

    def __init__(self, command: int, attempts: int) -> None:
        self.command = command
        self.attempts = attempts
        super().__init__(f"command {command}: no COMMAND_ACK after {attempts} attempts")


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
        super().__init__(f"mission rejected: {_name(result)}")


class MissionTimeout(MissionError, TimeoutError):
    """A step of the mission protocol got no answer after every retry."""


class MissionMismatch(MissionError):
    """The mission downloaded to confirm an upload differs from what was uploaded."""


def _name(value: int) -> str:
    name = getattr(value, "name", None)
    return f"{name} ({int(value)})" if name else str(value)
