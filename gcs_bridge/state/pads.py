"""One landing or take-off at a time on a host (the ground rules' single-pad operations).

Written by the UAV executors (a touch-down, a take-off under way); read by them
before they come down or lift off, and by the replanning loop, which plans only
once no UAV is inside its landing window.
"""

from __future__ import annotations

import math

from gcs_bridge.mavlink import LandedState
from gcs_bridge.state.telemetry import FleetTelemetry
from planner.model.world import World

__all__ = ["DESCENT_RADIUS_M", "PAD_SLOP_S", "PadSchedule"]

# Under single-pad rules a host's landings and take-offs are kept apart by this much more
# than their windows: the record, sampled at ~1 Hz, places a take-off up to a sample late
# and a landing up to a sample early (gcs_bridge/records/timeline.py).
PAD_SLOP_S = 1.5
DESCENT_RADIUS_M = 60.0  # a UAV coming down this close to a host is landing on it


class PadSchedule:
    """When each host's pads are busy, and when each UAV last touched down."""

    def __init__(self, telemetry: FleetTelemetry, world: World, landing_time_s: float) -> None:
        self.telemetry = telemetry
        self.world = world
        self.landing_time_s = landing_time_s
        self._busy: dict[str, float] = {}  # host -> mission time its pads are free again
        self._landed_at: dict[str, float] = {}  # UAV -> mission time of its last touch-down

    def free(self, host: str, for_uav: str) -> bool:
        """No landing or take-off of another UAV on `host` is under way (single-pad rules)."""
        tm = self.telemetry
        if tm.now() < self._busy.get(host, -math.inf):
            return False
        hx, hy = self._host_xy(host)
        for v in tm.model.uavs:
            tel = tm.latest.get(v.id)
            if v.id == for_uav or tel is None or tel.x is None or tel.y is None:
                continue
            coming_down = tel.landed_state is LandedState.LANDING
            if coming_down and math.hypot(tel.x - hx, tel.y - hy) <= DESCENT_RADIUS_M:
                return False
        return True

    def touched_down(self, uav: str) -> None:
        """A UAV's touch-down now: its landing window (ground rules) runs from here."""
        self._landed_at[uav] = self.telemetry.now()

    def landing_under_way(self) -> bool:
        """Some UAV touched down less than the rules' landing time ago."""
        now = self.telemetry.now()
        return any(now < t + self.landing_time_s for t in self._landed_at.values())

    def busy_until(self, host: str, until_s: float) -> None:
        """A landing or take-off on `host` keeps its pads busy until mission time `until_s`."""
        self._busy[host] = max(self._busy.get(host, -math.inf), until_s)

    def _host_xy(self, host: str) -> tuple[float, float]:
        tel = self.telemetry.latest.get(host)
        if tel is not None and tel.x is not None and tel.y is not None:
            return (tel.x, tel.y)
        d = self.world.depot(host)
        return (d.x, d.y)
