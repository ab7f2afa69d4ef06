"""Seeded, reproducible fault knobs: loss, latency, link cuts, upload rejection, battery drops,
a slow position estimate after boot and failsafes that change mode.

Every random decision comes from a `random.Random` seeded from the fleet seed,
the vehicle's system id and the decision's purpose, so two runs with the same
seed and the same traffic drop the same packets.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field

__all__ = ["BatteryDrop", "Failsafe", "FaultConfig", "FaultModel"]


@dataclass(frozen=True, slots=True)
class BatteryDrop:
    """At simulated time `at_s`, the battery suddenly loses `fraction` of its capacity."""

    at_s: float
    fraction: float

    def __post_init__(self) -> None:
        if not 0.0 <= self.fraction <= 1.0:
            raise ValueError(f"BatteryDrop.fraction: must be in [0, 1], got {self.fraction}")


@dataclass(frozen=True, slots=True)
class Failsafe:
    """At simulated time `at_s` a failsafe switches the vehicle to `mode` (e.g. "RTL",
    "LAND"), saying "<reason> Failsafe" as ArduPilot does (4.5.7 SITL: "GCS Failsafe")."""

    at_s: float
    mode: str
    reason: str = "GCS"

    def __post_init__(self) -> None:
        if not self.mode or not self.reason:
            raise ValueError("Failsafe: mode and reason must not be empty")


@dataclass(frozen=True, slots=True)
class FaultConfig:
    """Fault knobs of one vehicle's link and battery; the defaults are a perfect vehicle.

    `loss_in` drops packets the vehicle receives, `loss_out` packets it sends.
    `latency_s` delays each direction by that much wall-clock time.
    `link_cut` = (t0, t1) drops everything in both directions for simulated t0 <= t < t1.
    `reject_upload` is the probability that a MISSION_COUNT is refused with MAV_MISSION_ERROR.
    `ekf_ready_s`: no position estimate (no GPS fix, EKF flags 0xa7, pre-arm failing) before
    this simulated time, and arming refused meanwhile, as ArduPilot just after boot.
    `failsafes`: mode changes the vehicle makes by itself.
    """

    loss_in: float = 0.0
    loss_out: float = 0.0
    latency_s: float = 0.0
    link_cut: tuple[float, float] | None = None
    reject_upload: float = 0.0
    battery_drops: tuple[BatteryDrop, ...] = ()
    ekf_ready_s: float = 0.0
    failsafes: tuple[Failsafe, ...] = ()

    def __post_init__(self) -> None:
        for name in ("loss_in", "loss_out", "reject_upload"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"FaultConfig.{name}: must be a probability in [0, 1], got {p}")
        if self.latency_s < 0.0:
            raise ValueError(f"FaultConfig.latency_s: must be >= 0, got {self.latency_s}")
        if self.link_cut is not None and self.link_cut[1] < self.link_cut[0]:
            raise ValueError("FaultConfig.link_cut: t1 must not precede t0")
        if self.ekf_ready_s < 0.0:
            raise ValueError(f"FaultConfig.ekf_ready_s: must be >= 0, got {self.ekf_ready_s}")

    @property
    def lossy(self) -> bool:
        return self.loss_in > 0 or self.loss_out > 0 or self.link_cut is not None


@dataclass(slots=True)
class FaultModel:
    """The fault decisions of one vehicle, drawn from independent seeded streams."""

    config: FaultConfig
    seed: int
    system_id: int
    _rng_in: random.Random = field(init=False)
    _rng_out: random.Random = field(init=False)
    _rng_upload: random.Random = field(init=False)
    _pending_drops: list[BatteryDrop] = field(init=False)
    _pending_failsafes: list[Failsafe] = field(init=False)

    def __post_init__(self) -> None:
        base = (self.seed * 1_000_003 + self.system_id) * 4
        self._rng_in = random.Random(base)
        self._rng_out = random.Random(base + 1)
        self._rng_upload = random.Random(base + 2)
        self._pending_drops = sorted(self.config.battery_drops, key=lambda d: d.at_s)
        self._pending_failsafes = sorted(self.config.failsafes, key=lambda f: f.at_s)

    def _cut(self, t: float) -> bool:
        cut = self.config.link_cut
        return cut is not None and cut[0] <= t < cut[1]

    def drop_inbound(self, t: float) -> bool:
        """Whether the packet the vehicle receives at simulated time `t` is lost."""
        p = self.config.loss_in
        return self._cut(t) or (p > 0.0 and self._rng_in.random() < p)

    def drop_outbound(self, t: float) -> bool:
        """Whether the packet the vehicle sends at simulated time `t` is lost."""
        p = self.config.loss_out
        return self._cut(t) or (p > 0.0 and self._rng_out.random() < p)

    def reject_upload(self) -> bool:
        p = self.config.reject_upload
        return p > 0.0 and self._rng_upload.random() < p

    def due_battery_drops(self, t: float) -> list[BatteryDrop]:
        """The battery drops whose time has come, each returned once."""
        due = [d for d in self._pending_drops if d.at_s <= t]
        if due:
            self._pending_drops = self._pending_drops[len(due) :]
        return due

    def due_failsafes(self, t: float) -> list[Failsafe]:
        """The failsafes whose time has come, each returned once."""
        due = [f for f in self._pending_failsafes if f.at_s <= t]
        if due:
            self._pending_failsafes = self._pending_failsafes[len(due) :]
        return due
