"""The outcomes of starting ArduPilot SITL, each its own type.

A SITL folder that is not there (`ArdupilotNotFound`) and a fleet that cannot
be mapped onto instances (`SitlConfigError`) are bad input, found before any
process starts; an instance that never became ready (`SitlNotReady`) is not
one that died (`SitlExited`, at start-up or later): the first says what the
probe last saw, the second carries the tail of the instance's log.
"""

from __future__ import annotations

__all__ = [
    "ArdupilotNotFound",
    "SitlConfigError",
    "SitlError",
    "SitlExited",
    "SitlInstanceError",
    "SitlNotReady",
]


class SitlError(Exception):
    """Base of every error of the SITL harness."""


class ArdupilotNotFound(SitlError):
    """A SITL folder that was asked for (argument or environment) is missing or incomplete."""


class SitlConfigError(SitlError, ValueError):
    """The fleet cannot be run as SITL instances (instance clash, bad speedup, ...)."""


class SitlInstanceError(SitlError):
    """One instance failed (did not come up, or ended); `vehicle_id` names it."""

    def __init__(self, vehicle_id: str, message: str) -> None:
        super().__init__(f"{vehicle_id}: {message}")
        self.vehicle_id = vehicle_id


class SitlNotReady(SitlInstanceError):
    """The instance ran but was not ready to arm within the timeout; `last_seen` says why."""

    def __init__(self, vehicle_id: str, timeout_s: float, last_seen: str) -> None:
        super().__init__(vehicle_id, f"not ready within {timeout_s:g} s; last saw {last_seen}")
        self.last_seen = last_seen


class SitlExited(SitlInstanceError):
    """The instance's process ended (during start-up, or while it should have been running);
    `log_tail` is the end of its log."""

    def __init__(self, vehicle_id: str, returncode: int, log_tail: str) -> None:
        super().__init__(vehicle_id, f"SITL exited with {returncode}: {log_tail}")
        self.returncode = returncode
        self.log_tail = log_tail
