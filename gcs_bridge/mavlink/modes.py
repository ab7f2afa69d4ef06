"""Mode changes, told apart: the ones the bridge asked for and the ones the autopilot made.

An autopilot changes mode by itself when a failsafe fires (ArduCopter: "GCS Failsafe"
then RTL; a battery failsafe's LAND), at a mission's end (ArduRover: HOLD), or when
another ground station commands it. `ModeWatch` remembers the mode the bridge last
requested, or implied with a command (MISSION_START: AUTO, NAV_LAND: LAND,
DO_REPOSITION: GUIDED), and labels every change HEARTBEAT shows against it.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ModeChange", "ModeWatch"]

UNKNOWN_MODE = "UNKNOWN"  # Telemetry.mode before the first HEARTBEAT


@dataclass(frozen=True, slots=True)
class ModeChange:
    """HEARTBEAT's mode went from `old` to `new`; `requested`: the bridge asked for `new`.

    `t` is the event loop time of the HEARTBEAT that showed it.
    """

    old: str
    new: str
    requested: bool
    t: float


class ModeWatch:
    """The mode the bridge expects, and the changes seen against it."""

    def __init__(self) -> None:
        self.requested: str | None = None

    def expect(self, mode: str | None) -> None:
        """The bridge asks for `mode` (a flavour's canonical name; None: nothing known)."""
        if mode is not None:
            self.requested = mode

    def change(self, old: str, new: str, t: float) -> ModeChange | None:
        """The change from `old` to `new`, None for the first mode heard or no change."""
        if old in (new, UNKNOWN_MODE):
            return None
        return ModeChange(old, new, new == self.requested, t)
