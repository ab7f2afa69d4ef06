"""Mission time from each vehicle's own clock.

`MissionClock` turns each vehicle's own clock (`time_boot_s`) into mission
time, zero when the first plan is made: the mock (and SITL with a speedup)
stamps every message with simulated time, so the mission runs on vehicle
time, never on the wall clock.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from gcs_bridge.mavlink import Telemetry

__all__ = ["MissionClock"]


@dataclass
class MissionClock:
    """Mission time of every vehicle: its `time_boot_s` minus its clock at mission start."""

    offsets: dict[str, float] = field(default_factory=dict)

    @property
    def started(self) -> bool:
        return bool(self.offsets)

    def start(self, latest: Mapping[str, Telemetry]) -> None:
        """Zero the clock now; ValueError if a vehicle has not reported its time yet."""
        missing = [vid for vid, t in latest.items() if t.time_boot_s is None]
        if missing:
            raise ValueError(f"no clock from {', '.join(missing)} yet")
        self.offsets = {vid: float(t.time_boot_s or 0.0) for vid, t in latest.items()}

    def of(self, tel: Telemetry) -> float | None:
        """The mission time of a snapshot (None before the start or without a clock)."""
        offset = self.offsets.get(tel.vehicle_id)
        if offset is None or tel.time_boot_s is None:
            return None
        return tel.time_boot_s - offset

    def of_position(self, tel: Telemetry) -> float | None:
        """The mission time its position was measured at: a lost GLOBAL_POSITION_INT leaves
        a position older than the clock that SYSTEM_TIME has moved on."""
        offset = self.offsets.get(tel.vehicle_id)
        boot = tel.position_time_s if tel.position_time_s is not None else tel.time_boot_s
        if offset is None or boot is None:
            return None
        return boot - offset

    def now(self, latest: Mapping[str, Telemetry]) -> float:
        """The latest mission time any vehicle reported (a silent link lags behind)."""
        times = [t for t in (self.of(tel) for tel in latest.values()) if t is not None]
        return max(times, default=0.0)
