"""The fleet as its telemetry shows it: latest snapshots, mission time, pads, links.

Telemetry -> the paper's state x = [p_x, p_y, e, f per vehicle, gamma], live.
Written by the link feeds (`update`, `link_lost`, `link_restored`) and, for the
pad a UAV stands on, by its executor at touch-down and take-off (`settle`,
`took_off`); read by everyone.
"""

from __future__ import annotations

import math

from gcs_bridge.mavlink import Telemetry
from gcs_bridge.state.clock import MissionClock
from gcs_bridge.state.placement import MOVING_MPS, Placement, is_airborne, place_of
from gcs_bridge.state.waiting import Waiter
from planner.model.problem import PlanningModel
from planner.model.transition import SystemState, VehicleState

__all__ = ["FleetTelemetry"]


class FleetTelemetry:
    """Latest telemetry of every vehicle, the mission clock, the pad each UAV is on, links."""

    def __init__(self, model: PlanningModel, waiter: Waiter) -> None:
        self.model = model
        self.waiter = waiter
        self.latest: dict[str, Telemetry] = {}
        self.clock = MissionClock()
        self.types = {a.id: a.type for a in model.agents}
        self.hosts: dict[str, str | None] = {}  # UAV on the ground -> the pad decided at touchdown
        self.lost: set[str] = set()
        self.lost_since: dict[str, float] = {}

    def update(self, vehicle_id: str, tel: Telemetry) -> None:
        self.latest[vehicle_id] = tel

    def now(self) -> float:
        return self.clock.now(self.latest)

    # Where the UAVs are -----------------------------------------------------------------

    def placement(self, vehicle_id: str) -> Placement:
        """In the air, or on the pad decided at touchdown (`settle`), or by proximity."""
        tel = self.latest[vehicle_id]
        if is_airborne(tel):
            return Placement(True, None, None)
        if vehicle_id in self.hosts:
            host = self.hosts[vehicle_id]
            kind = None if host is None else ("ugv" if self.types.get(host) == "ugv" else "depot")
            return Placement(False, host, kind)
        return place_of(self.model, tel, self.latest)

    def settle(self, vehicle_id: str, prefer: str | None = None) -> Placement:
        """A UAV touched down (or stands at the start): decide and keep its pad."""
        place = place_of(self.model, self.latest[vehicle_id], self.latest, prefer=prefer)
        self.hosts[vehicle_id] = place.host
        return place

    def took_off(self, vehicle_id: str) -> None:
        self.hosts.pop(vehicle_id, None)

    def placements(self) -> dict[str, Placement]:
        return {a.id: self.placement(a.id) for a in self.model.uavs}

    def airborne(self, vehicle_id: str) -> bool:
        return is_airborne(self.latest[vehicle_id])

    def still(self, vehicle_id: str) -> bool:
        tel = self.latest.get(vehicle_id)
        return tel is not None and (tel.ground_speed_mps or 0.0) < MOVING_MPS

    def energy_j(self, vehicle_id: str) -> float:
        e = self.latest[vehicle_id].battery.energy_j
        return -math.inf if e is None else e

    # Links --------------------------------------------------------------------------------

    def link_lost(self, vehicle_id: str) -> None:
        self.lost.add(vehicle_id)
        self.lost_since[vehicle_id] = self.now()
        self.waiter.poke()

    def link_restored(self, vehicle_id: str) -> None:
        self.lost.discard(vehicle_id)
        self.lost_since.pop(vehicle_id, None)
        self.waiter.poke()

    # The planner's state ------------------------------------------------------------------

    def system_state(self) -> SystemState:
        """x = [x_1, ..., x_J, gamma] from the latest telemetry and the UAVs' placements.

        Re-based to gamma = 0. A UAV on a UGV stands where the UGV is (plan-format
        rule 3); a UGV's flag f is the number of UAVs on it (Table I). Energies are
        clamped to [0, capacity].
        """
        places = self.placements()
        states = []
        for v in self.model.agents:
            tel = self.latest[v.id]
            if tel.x is None or tel.y is None:
                raise ValueError(f"{v.id}: no position reported yet")
            energy = min(v.capacity_j, max(0.0, tel.battery.energy_j or 0.0))
            x, y = tel.x, tel.y
            if v.type == "ugv":
                docked = sum(1 for p in places.values() if p.host == v.id)
                states.append(VehicleState(v.id, "ugv", x, y, energy, docked=docked))
                continue
            p = places[v.id]
            if p.host_kind == "ugv" and p.host is not None:
                host = self.latest[p.host]
                x, y = host.x or x, host.y or y
            states.append(VehicleState(v.id, "uav", x, y, energy, host=p.host, airborne=p.airborne))
        return SystemState(tuple(states), 0.0)
