"""A UAV's energy at the end of the leg it flies, forecast from how it flies now.

The plan promised an arrival energy at the paper's power and the planned speed;
the airframe may draw more and fly slower. At every snapshot in flight the gate
forecasts what the battery will hold at the end of the uploaded mission: the
distance left along its remaining waypoints, flown at the commanded speed (or
the slower one it has been seen to reach), at the model's power for that speed
times the vehicle's measured power factor (`EnergyWatch`), plus the landing the
rules charge. When the forecast falls below the vehicle's reserve, the UAV asks
for a plan that fits (the leg's plan is stale); if none is adopted within
`DIVERT_AFTER_S`, it lands at the nearest charging depot it can still reach, or
where it is.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_bridge.mavlink import Telemetry
from gcs_bridge.missions.items import MissionItem as PlannedItem
from gcs_bridge.state.energy import EnergyWatch
from planner.model.problem import PlanningModel
from vehicle_models.fleet import Depot
from vehicle_models.geo import LocalFrame

__all__ = ["DIVERT_AFTER_S", "EnergyGate", "Forecast", "commanded_speed"]

DIVERT_AFTER_S = 60.0  # vehicle seconds a UAV short of energy waits for a plan before diverting
MIN_FORECAST_MPS = 1.0  # a forecast never assumes a crawl slower than this
XY = tuple[float, float]


@dataclass(frozen=True, slots=True)
class Forecast:
    """The energy left at the end of the leg (J), and at what it was forecast."""

    arrival_j: float
    distance_m: float
    speed_mps: float
    power_w: float


def commanded_speed(items: Sequence[PlannedItem], current: int | None) -> float | None:
    """The speed of the last MAV_CMD_DO_CHANGE_SPEED at or before item `current`."""
    if current is None:
        return None
    speed = None
    for item in items[: current + 1]:
        if item.command == mavlink.MAV_CMD_DO_CHANGE_SPEED and item.p2 > 0.0:
            speed = item.p2
    return speed


class EnergyGate:
    """The arrival forecast of one UAV, and the nearest pad it can still reach."""

    def __init__(
        self,
        uav: str,
        model: PlanningModel,
        watch: EnergyWatch,
        frame: LocalFrame,
        reserve_j: float,
    ) -> None:
        self.uav = uav
        self.model = model
        self.watch = watch
        self.frame = frame
        self.reserve_j = reserve_j
        self._local: tuple[Sequence[PlannedItem], list[XY | None]] | None = None

    def _waypoints(self, items: Sequence[PlannedItem], current: int) -> list[XY]:
        """The local positions of the items from `current` on that fly somewhere."""
        if self._local is None or self._local[0] is not items:
            self._local = (items, [self._where(item) for item in items])
        return [p for p in self._local[1][current:] if p is not None]

    def _where(self, item: PlannedItem) -> XY | None:
        cmd = mavlink.enums["MAV_CMD"].get(item.command)
        if cmd is None or not cmd.has_location or item.command == mavlink.MAV_CMD_NAV_TAKEOFF:
            return None
        x, y, _ = self.frame.to_local(item.lat, item.lon)
        return (x, y)

    def forecast(
        self, tel: Telemetry, energy_j: float, items: Sequence[PlannedItem]
    ) -> Forecast | None:
        """What the battery holds at the end of `items` (the uploaded leg), flying on as now;
        None where the snapshot cannot say (no position, no current item)."""
        if tel.x is None or tel.y is None or tel.mission_current is None or not items:
            return None
        path = [(tel.x, tel.y), *self._waypoints(items, tel.mission_current)]
        distance = sum(math.dist(a, b) for a, b in itertools.pairwise(path))
        return self.flying(energy_j, distance, commanded_speed(items, tel.mission_current))

    def flying(self, energy_j: float, distance_m: float, commanded: float | None) -> Forecast:
        """The energy after `distance_m` more, at the speed it will make and its measured power.

        The speed is the commanded one (else the model's top speed), capped by the fastest the
        vehicle has been seen to reach (`EnergyWatch.correction`), never the ground speed of
        this instant: right after a take-off, a turn or a speed change a copter is slow for
        seconds, and a forecast from that would see the battery empty long before it is.
        """
        agent = self.model.uav(self.uav)
        speed = commanded if commanded is not None else agent.max_speed_mps
        correction = self.watch.correction(self.uav)
        if correction is not None and correction.max_speed_mps is not None:
            speed = min(speed, correction.max_speed_mps)
        speed = max(speed, MIN_FORECAST_MPS)
        power = self.watch.power_factor(self.uav) * agent.spec.power.power_w(speed)
        rules = self.model.rules
        landing = rules.landing_energy_j + agent.spec.power.hover_w() * rules.landing_time_s
        arrival = energy_j - power * distance_m / speed - landing
        return Forecast(arrival, distance_m, speed, power)

    def short(self, forecast: Forecast | None) -> bool:
        return forecast is not None and forecast.arrival_j < self.reserve_j

    def nearest_pad(self, tel: Telemetry, energy_j: float) -> Depot | None:
        """The nearest charging depot the UAV reaches above 0 J, flying as it does now."""
        if tel.x is None or tel.y is None:
            return None
        here = (tel.x, tel.y)
        best: tuple[float, Depot] | None = None
        for depot in self.model.world.depots:
            if not depot.charges_uavs:
                continue
            d = math.dist(here, (depot.x, depot.y))
            if self.flying(energy_j, d, None).arrival_j <= 0.0:
                continue
            if best is None or d < best[0]:
                best = (d, depot)
        return None if best is None else best[1]
