"""Whether a UAV on the ground may start its next leg now, and when it must ask for a new plan.

A leg departs at its planned time once the UAV has its planned departure energy
(where it charges), once the UGV it takes off from is parked for it, and only
from where the plan has it take off. A leg that cannot start where the UAV
stands — on a UGV it is not on, a UGV that left without it, kilometres from its
planned take-off (ArduCopter climbs where it stands, whatever NAV_TAKEOFF says),
a charge that does not progress — is refused: the UAV stays down and asks for
a plan that fits, once per leg. No departure waits for ever on a thing that
will not happen.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_bridge.execution.base import ExecutionContext
from gcs_bridge.missions.items import Leg, Rendezvous

__all__ = ["CHARGE_STALL_S", "ENERGY_TOL", "HOP_RANGE_M", "POSITION_TOL_M", "DepartureGate"]

log = logging.getLogger(__name__)

ENERGY_TOL = 0.003  # of capacity: a departure energy reached within this counts as reached
HOP_RANGE_M = 100.0  # a leg from the ground to a UGV rendezvous this close is a hop
POSITION_TOL_M = 60.0  # a UAV this far from its leg's planned take-off is not where planned
CHARGE_STALL_S = 180.0  # vehicle seconds on a charging pad without a rise: the charge stalled


@dataclass
class _Charging:
    energy_j: float
    since_s: float  # mission time of the last rise


class DepartureGate:
    """The departure conditions of one UAV's legs (see the module docstring)."""

    def __init__(self, ctx: ExecutionContext, uav: str, capacity_j: float) -> None:
        self.ctx = ctx
        self.uav = uav
        self.capacity_j = capacity_j
        self._refused: tuple[int, int] | None = None  # (plan version, leg) it would not start
        self._charging: _Charging | None = None

    def ready(self, leg: Leg, version: int, t0: float) -> bool:
        tm = self.ctx.telemetry
        if t0 + leg.depart_after_s > tm.now():
            return False
        if not self._charged(leg, version):
            return False
        hop = self.hop_target(leg)
        if hop is not None:
            return self.parked_for_us(hop)
        if not self._where_planned(leg, version):
            return False
        ugv = leg.takes_off_from
        if ugv is not None and tm.types.get(ugv) == "ugv":
            if self.ctx.rendezvous.abandoned(version, ugv, self.uav):
                self._refuse(
                    leg, version, f"{ugv} left without {self.uav}, which was to take off from it"
                )
                return False
            return self._aboard(ugv, leg, version) and self.ctx.rendezvous.parked_for(ugv, self.uav)
        return True

    def _dist(self, x: float, y: float) -> float:
        tel = self.ctx.telemetry.latest[self.uav]
        if tel.x is None or tel.y is None:
            return math.inf
        return math.dist((tel.x, tel.y), (x, y))

    def _charged(self, leg: Leg, version: int) -> bool:
        """The planned departure energy, if the UAV charges here: off-pad it cannot gain any,
        and the take-off and landing the model leaves out may have cost it a little. A charge
        that does not rise for CHARGE_STALL_S is refused (the plan counted on it)."""
        tm = self.ctx.telemetry
        need = min(leg.depart_energy_j, self.capacity_j) - ENERGY_TOL * self.capacity_j
        host = tm.placement(self.uav).host
        energy = tm.energy_j(self.uav)
        if host is None or energy >= need:
            self._charging = None
            return True
        now = tm.now()
        if self._charging is None or energy > self._charging.energy_j:
            self._charging = _Charging(energy, now)
            return False
        patience = CHARGE_STALL_S + self.ctx.fleet.rules.landing_time_s
        if now - self._charging.since_s > patience and self._charges_here(host):
            why = f"{self.uav}'s charge on {host} has not risen for {CHARGE_STALL_S:g} s"
            if self._refuse(leg, version, why):
                self.ctx.events.event(
                    "charge_stalled", vehicle=self.uav, host=host, energy_j=round(energy)
                )
        return False

    def _charges_here(self, host: str) -> bool:
        """The pad charges now: a charging depot, or a UGV within the charging speed limit."""
        for depot in self.ctx.model.world.depots:
            if depot.id == host:
                return depot.charges_uavs
        limit = self.ctx.fleet.rules.ugv_max_speed_charging_mps
        speed = self.ctx.telemetry.latest[host].ground_speed_mps or 0.0
        return limit is None or speed <= limit

    def _where_planned(self, leg: Leg, version: int) -> bool:
        """The UAV stands where the leg's NAV_TAKEOFF puts it (ArduCopter ignores that item's
        position and climbs where it is): kilometres off, the leg would start short of its
        battery's reach."""
        first = leg.items[0] if leg.items else None
        if first is None or first.command != mavlink.MAV_CMD_NAV_TAKEOFF:
            return True
        x, y, _ = self.ctx.frame.to_local(first.lat, first.lon)
        gap = self._dist(x, y)
        if gap <= POSITION_TOL_M:
            return True
        self._refuse(
            leg, version, f"{self.uav} is {gap:.0f} m from where its leg {leg.index} takes off"
        )
        return False

    def _aboard(self, ugv: str, leg: Leg, version: int) -> bool:
        """On `ugv`, or standing within its dock radius: a leg planned from it can start here."""
        tm = self.ctx.telemetry
        if tm.placement(self.uav).host == ugv:
            return True
        u, radius = tm.latest[ugv], self.ctx.fleet.rules.dock_radius_m
        if u.x is not None and u.y is not None and self._dist(u.x, u.y) <= radius:
            return True
        self._refuse(
            leg, version, f"{self.uav} is not on {ugv}, which its leg {leg.index} starts on"
        )
        return False

    def _refuse(self, leg: Leg, version: int, why: str) -> bool:
        """This leg cannot start where the UAV stands: say so and ask for a plan that fits,
        once per leg (it waits on the ground meanwhile); True the first time."""
        if self._refused == (version, leg.index):
            return False
        self._refused = (version, leg.index)
        log.warning("%s; replanning", why)
        self.ctx.plans.request_replan(why, stale=True)
        return True

    def already_aboard(self, leg: Leg) -> bool:
        """The leg is a hop onto the UGV the UAV already stands on: nothing to fly.

        The plan hops a UAV that it has land beside a UGV onto it (a `landed` -> `dock`
        transfer); a UAV that came down on the UGV itself, because the UGV was parked when
        it arrived, would take off from the UGV only to land on it again.
        """
        if leg.lands_on is None or self.ctx.telemetry.placement(self.uav).host != leg.lands_on:
            return False
        frame = self.ctx.frame
        points = [frame.to_local(i.lat, i.lon) for i in leg.items if _has_location(i.command)]
        return bool(points) and all(self._dist(x, y) <= HOP_RANGE_M for x, y, _ in points)

    def hop_target(self, leg: Leg) -> Rendezvous | None:
        """The rendezvous of a leg from the ground off-pad to a UGV close by (a hop), or None."""
        r = leg.rendezvous
        if r is None or self.ctx.telemetry.placement(self.uav).host is not None:
            return None
        return r if self._dist(r.x, r.y) <= HOP_RANGE_M else None

    def parked_for_us(self, r: Rendezvous) -> bool:
        u = self.ctx.telemetry.latest[r.ugv]
        if u.x is None or u.y is None or self._dist(u.x, u.y) > HOP_RANGE_M:
            return False
        return self.ctx.rendezvous.parked_for_landing(r.ugv, self.uav)


def _has_location(command: int) -> bool:
    cmd = mavlink.enums["MAV_CMD"].get(command)
    return cmd is not None and bool(cmd.has_location)
