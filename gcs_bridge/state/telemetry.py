"""The fleet as its telemetry shows it: latest snapshots, mission time, pads, links.

Telemetry -> the paper's state x = [p_x, p_y, e, f per vehicle, gamma], live.
Written by the link feeds (`update`, `link_lost`, `link_restored`) and, for the
pad a UAV stands on, by its executor at touch-down and take-off (`settle`,
`took_off`); read by everyone.
"""

from __future__ import annotations

import math

from gcs_bridge.mavlink import Telemetry
from gcs_bridge.state.charge import ChargeLedger
from gcs_bridge.state.clock import MissionClock
from gcs_bridge.state.placement import MOVING_MPS, Placement, is_airborne, place_of
from gcs_bridge.state.waiting import Waiter
from planner.model.problem import PlanningModel
from planner.model.transition import SystemState, VehicleState

__all__ = ["TAKEOVER_MODES", "FleetTelemetry"]

# Modes an autopilot switches to by itself in a failsafe (ArduPilot's and PX4's names): while a
# vehicle is in one, it flies the autopilot's plan, not ours, and the bridge does not fight it.
TAKEOVER_MODES = frozenset(
    {"RTL", "SMART_RTL", "AUTO_RTL", "LAND", "BRAKE", "QLAND", "QRTL", "AUTO.RTL", "AUTO.LAND"}
)


class FleetTelemetry:
    """Latest telemetry of every vehicle, the mission clock, the pad each UAV is on, links."""

    def __init__(
        self, model: PlanningModel, waiter: Waiter, ledger: ChargeLedger | None = None
    ) -> None:
        self.model = model
        self.waiter = waiter
        self.ledger = ledger if ledger is not None else ChargeLedger(model, frozenset())
        self.latest: dict[str, Telemetry] = {}
        self.clock = MissionClock()
        self.types = {a.id: a.type for a in model.agents}
        self.hosts: dict[str, str | None] = {}  # UAV on the ground -> the pad decided at touchdown
        self.lost: set[str] = set()
        self.lost_since: dict[str, float] = {}
        self.taken_over: dict[str, str] = {}  # vehicle -> the mode its autopilot chose itself

    def update(self, vehicle_id: str, tel: Telemetry) -> None:
        self.latest[vehicle_id] = tel
        down = self.types[vehicle_id] == "uav" and not is_airborne(tel) and not tel.armed
        if down and vehicle_id in self.taken_over:
            del self.taken_over[vehicle_id]  # down and disarmed: ours to command again
        speeds = {u.id: self.latest[u.id].ground_speed_mps or 0.0 for u in self.model.ugvs
                  if u.id in self.latest}  # fmt: skip
        self.ledger.advance(self.now(), speeds)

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
            if kind == "ugv" and host is not None and self._left_behind(tel, host):
                return Placement(False, None, None)
            return Placement(False, host, kind)
        return place_of(self.model, tel, self.latest)

    def _left_behind(self, tel: Telemetry, ugv: str) -> bool:
        """A UAV no UGV carries (`rules.ugv_carries_uavs: false`, SITL) stays where it landed:
        once its UGV is beyond the dock radius it is no longer on that UGV."""
        if self.model.rules.ugv_carries_uavs:
            return False
        g = self.latest.get(ugv)
        if g is None or g.x is None or g.y is None or tel.x is None or tel.y is None:
            return False
        return math.dist((g.x, g.y), (tel.x, tel.y)) > self.model.world.dock_radius_m

    def settle(self, vehicle_id: str, prefer: str | None = None) -> Placement:
        """A UAV touched down (or stands at the start): decide and keep its pad."""
        place = place_of(self.model, self.latest[vehicle_id], self.latest, prefer=prefer)
        self.hosts[vehicle_id] = place.host
        energy = self.latest[vehicle_id].battery.energy_j
        if energy is not None:
            self.ledger.touched_down(vehicle_id, place.host, self.now(), energy)
        return place

    def took_off(self, vehicle_id: str) -> None:
        self.hosts.pop(vehicle_id, None)
        self.ledger.took_off(vehicle_id)

    def placements(self) -> dict[str, Placement]:
        return {a.id: self.placement(a.id) for a in self.model.uavs}

    def airborne(self, vehicle_id: str) -> bool:
        return is_airborne(self.latest[vehicle_id])

    def still(self, vehicle_id: str) -> bool:
        tel = self.latest.get(vehicle_id)
        return tel is not None and (tel.ground_speed_mps or 0.0) < MOVING_MPS

    def energy_j(self, vehicle_id: str) -> float:
        """The vehicle's energy: what it reports, or, on a pad whose charge the bridge
        accounts for (`ChargeLedger`), what the bridge has charged it to; a UGV's, less what
        it paid for those charges."""
        believed = self.ledger.energy_j(vehicle_id)
        if believed is not None:
            return believed
        e = self.latest[vehicle_id].battery.energy_j
        return -math.inf if e is None else e - self.ledger.delivered_j(vehicle_id)

    # The autopilot's own decisions ------------------------------------------------------------

    def autopilot_mode(self, vehicle_id: str, mode: str, requested: bool) -> bool:
        """The vehicle's mode changed to `mode`; True if its autopilot took over by itself
        (a failsafe mode the bridge did not ask for). A mode the bridge asks for hands it
        back; a UAV is handed back once it is down and disarmed."""
        if requested:
            self.taken_over.pop(vehicle_id, None)
            return False
        if mode in TAKEOVER_MODES:
            self.taken_over[vehicle_id] = mode
            self.waiter.poke()
            return True
        return False

    # Links --------------------------------------------------------------------------------

    def link_lost(self, vehicle_id: str) -> None:
        self.lost.add(vehicle_id)
        self.lost_since[vehicle_id] = self.now()
        self.waiter.poke()

    def link_restored(self, vehicle_id: str) -> None:
        self.lost.discard(vehicle_id)
        self.lost_since.pop(vehicle_id, None)
        self.waiter.poke()

    def _energy_or_zero(self, vehicle_id: str) -> float:
        e = self.energy_j(vehicle_id)
        return 0.0 if e == -math.inf else e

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
            energy = min(v.capacity_j, max(0.0, self._energy_or_zero(v.id)))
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
