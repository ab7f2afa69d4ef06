"""From telemetry to the executed record's samples and the published telemetry stream.

A sample is taken when a battery report arrives: its energy is then at least as
fresh as the position and time it is paired with, so the record never believes
in more energy than the battery had (the verifier's belief check, plan format).
Samples are taken at most every `SAMPLE_EVERY_S` of mission time, and at once
when a vehicle's mode hint or host changes, or a UAV starts or ends a climb from
or a descent to the ground (EXTENDED_SYS_STATE's landed state).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any, Protocol

from gcs_bridge.mavlink import BatteryState, LandedState, Telemetry
from gcs_bridge.records.executed import ExecutedRecorder
from gcs_bridge.records.timeline import Vertical
from gcs_bridge.state.events import Activity
from gcs_bridge.state.placement import ModeHint, Placement, mode_hint
from gcs_bridge.state.telemetry import FleetTelemetry
from gcs_bridge.state.waiting import Waiter

__all__ = ["SAMPLE_EVERY_S", "RecordSampler", "TelemetrySink"]

log = logging.getLogger(__name__)

SAMPLE_EVERY_S = 0.5  # executed-record samples at most this often (BATTERY_STATUS is 1 Hz)
# EXTENDED_SYS_STATE's landed states of a climb from and a descent to the ground.
_VERTICAL: dict[LandedState, Vertical] = {LandedState.TAKEOFF: "up", LandedState.LANDING: "down"}


class TelemetrySink(Protocol):
    """Where each vehicle's telemetry is published (the MQTT publisher)."""

    def telemetry(self, vehicle_id: str, data: Mapping[str, Any]) -> bool: ...


class RecordSampler:
    """Samples each vehicle's telemetry into the executed record and the telemetry stream."""

    def __init__(
        self,
        telemetry: FleetTelemetry,
        recorder: ExecutedRecorder,
        activity: Activity,
        sink: TelemetrySink,
        waiter: Waiter,
    ) -> None:
        self.telemetry = telemetry
        self.recorder = recorder
        self.activity = activity
        self.sink = sink
        self.waiter = waiter
        self._last_sample: dict[str, tuple[float, ModeHint, str | None, Vertical | None]] = {}
        self._last_battery: dict[str, BatteryState] = {}
        self._closing: set[str] = set()  # vehicles whose next battery report closes the record

    def observe(self, vid: str, t: float, x: float, y: float, tel: Telemetry) -> None:
        """A position measured at mission time `t`: sample it if due, publish it."""
        kind = self.telemetry.types[vid]
        place = None if kind == "ugv" else self.telemetry.placement(vid)
        hint, host = mode_hint(kind, tel, place)
        vertical = _VERTICAL.get(tel.landed_state) if kind == "uav" else None
        fresh = tel.battery is not self._last_battery.get(vid)
        self._last_battery[vid] = tel.battery
        last = self._last_sample.get(vid)
        energy = self._energy(vid, tel)
        due = last is None or t - last[0] >= SAMPLE_EVERY_S or (hint, host, vertical) != last[1:]
        due = due or vid in self._closing
        if fresh and due and energy is not None:
            self.recorder.add(vid, t, x, y, energy, hint, host, vertical)
            self._last_sample[vid] = (t, hint, host, vertical)
            self._closing.discard(vid)
        if due:
            self.sink.telemetry(vid, self.telemetry_json(vid, t, tel, place))

    def _energy(self, vid: str, tel: Telemetry) -> float | None:
        """What the vehicle reports, or what the bridge has charged it to on a pad (a UGV's,
        less what it paid for those charges)."""
        ledger = self.telemetry.ledger
        believed = ledger.energy_j(vid)
        if believed is not None:
            return believed
        e = tel.battery.energy_j
        return None if e is None else e - ledger.delivered_j(vid)

    def telemetry_json(
        self, vid: str, t: float, tel: Telemetry, place: Placement | None
    ) -> dict[str, Any]:
        return {
            "mission_time_s": round(t, 2),
            "x": tel.x,
            "y": tel.y,
            "lat": tel.lat,
            "lon": tel.lon,
            "alt": tel.relative_alt,
            "energy_j": self._energy(vid, tel),
            "charge_state": tel.battery.charge_state.name,
            "mode": tel.mode,
            "armed": tel.armed,
            "landed_state": tel.landed_state.name,
            "ground_speed_mps": tel.ground_speed_mps,
            "mission_current": tel.mission_current,
            "host": None if place is None else place.host,
            "phase": self.activity.phase(vid),
            "leg": self.activity.leg(vid),
        }

    async def final_samples(self, timeout_s: float) -> None:
        """One more record sample of every linked vehicle, paired with a battery report sent
        after now: the executed record then reaches the telemetry that ended the mission (the
        last site can be reached between two 1-Hz samples). Gives up after `timeout_s`
        vehicle seconds."""
        tm = self.telemetry
        self._closing = {a.id for a in tm.model.agents if a.id not in tm.lost}
        try:
            await self.waiter.until(lambda: not self._closing, timeout_s)
        except TimeoutError:
            log.warning("no closing sample from %s", ", ".join(sorted(self._closing)))
        self._closing = set()
