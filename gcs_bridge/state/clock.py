"""Mission time from each vehicle's own clock, and how fast that clock runs.

`MissionClock` turns each vehicle's own clock (`time_boot_s`) into mission
time, zero when the first plan is made: the mock (and SITL with a speedup)
stamps every message with simulated time, so the mission runs on vehicle
time, never on the wall clock.

`ClockRate` learns the speedup from a vehicle: SITL runs its simulated clock
at `--speedup` times real time, and SYSTEM_TIME (MAVLink #2) reports it in
`time_boot_ms`. Pairing each SYSTEM_TIME with the wall time it arrived gives
samples (wall_s, time_boot_ms); the slope of a least-squares line through the
recent ones is the rate. Arrival jitter only moves points sideways by a
bounded amount, so over a window of seconds the slope is far steadier than
any two-sample ratio. A reboot sends time_boot_ms back towards zero: the
samples before it describe another run and are dropped. Pure: no clock is
read here; the caller passes both times in.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field

from gcs_bridge.mavlink import Telemetry

__all__ = ["ClockRate", "ClockSample", "MissionClock"]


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


@dataclass(frozen=True, slots=True)
class ClockSample:
    wall_s: float
    boot_s: float


class ClockRate:
    """Least-squares rate of the autopilot clock over the last `window_s` wall seconds.

    `rate` is None until the window holds `min_samples` samples spanning at
    least `min_span_s`. A step back in boot time of more than `reorder_s`
    is a reboot (the window restarts); a smaller one is a reordered packet
    (that sample is dropped), as is a sample whose wall time goes back.
    """

    def __init__(
        self,
        *,
        window_s: float = 10.0,
        min_samples: int = 5,
        min_span_s: float = 1.0,
        reorder_s: float = 1.0,
    ) -> None:
        if not (window_s > 0 and min_span_s >= 0 and min_samples >= 2 and reorder_s >= 0):
            raise ValueError("need window_s > 0, min_span_s >= 0, min_samples >= 2, reorder_s >= 0")
        self.window_s = window_s
        self.min_samples = min_samples
        self.min_span_s = min_span_s
        self.reorder_s = reorder_s
        self.resets = 0
        self._samples: deque[ClockSample] = deque()

    def add(self, wall_s: float, time_boot_ms: int) -> None:
        """One SYSTEM_TIME: its `time_boot_ms` and the wall time it arrived."""
        sample = ClockSample(wall_s, time_boot_ms / 1000.0)
        if not (math.isfinite(sample.wall_s) and math.isfinite(sample.boot_s)):
            return
        if self._samples:
            last = self._samples[-1]
            if sample.wall_s < last.wall_s:
                return
            if sample.boot_s < last.boot_s:
                if last.boot_s - sample.boot_s <= self.reorder_s:
                    return
                self._samples.clear()
                self.resets += 1
        self._samples.append(sample)
        while sample.wall_s - self._samples[0].wall_s > self.window_s:
            self._samples.popleft()

    @property
    def samples(self) -> tuple[ClockSample, ...]:
        return tuple(self._samples)

    @property
    def span_s(self) -> float:
        """Wall seconds between the oldest and newest sample in the window."""
        if not self._samples:
            return 0.0
        return self._samples[-1].wall_s - self._samples[0].wall_s

    @property
    def rate(self) -> float | None:
        """Autopilot seconds per wall second, or None while there is too little data."""
        if len(self._samples) < self.min_samples or self.span_s < self.min_span_s:
            return None
        return _slope(self._samples)


def _slope(samples: deque[ClockSample]) -> float | None:
    """Least-squares slope of boot_s on wall_s, on centred values (wall_s may be ~1e6 s)."""
    n = len(samples)
    mean_w = math.fsum(s.wall_s for s in samples) / n
    mean_b = math.fsum(s.boot_s for s in samples) / n
    sxx = math.fsum((s.wall_s - mean_w) ** 2 for s in samples)
    if sxx <= 0.0:
        return None
    sxy = math.fsum((s.wall_s - mean_w) * (s.boot_s - mean_b) for s in samples)
    return sxy / sxx
