"""The charge of UAVs whose batteries the ground station accounts for (`charge_source: bridge`).

No autopilot raises its battery on a pad: SITL's pack never charges, and a real
pack charged by a pad the autopilot knows nothing of still reports what it had
at touch-down. For such a UAV the bridge is the authority while it stands on a
charging pad: from touch-down, after the ground rules' landing window, it
integrates the fleet's charge curve (Eq. aircharge, exactly, as the continuous
model does) while the pad charges: a charging depot, or a UGV that drives no
faster than the rules' charging speed limit. Before the UAV takes off, its
executor sets the autopilot's state of charge to that energy
(MAV_CMD_BATTERY_RESET), so telemetry, failsafes and plan agree again.

A charge the autopilots do not see is not seen by the UGV's battery either (SITL's
rover pays nothing for it): the energy the bridge charges a UAV on a UGV, times the
rules' `ugv_charge_efficiency` (Eq. 22), is debited from that UGV's reported energy.

Written by `FleetTelemetry` (touch-down, take-off, every snapshot); read through
`FleetTelemetry.energy_j`, so the planner and the executors see one energy.
"""

from __future__ import annotations

from dataclasses import dataclass

from planner.model.problem import PlanningModel

__all__ = ["ChargeLedger", "OnPad"]


@dataclass
class OnPad:
    """A bridge-charged UAV standing on `host` since mission time `since_s`."""

    host: str
    since_s: float
    energy_j: float  # the believed energy at `at_s`
    at_s: float


class ChargeLedger:
    """Believed energies of the bridge-charged UAVs on the ground (one event loop; no locks)."""

    def __init__(self, model: PlanningModel, bridge_charged: frozenset[str]) -> None:
        self.model = model
        self.bridge_charged = bridge_charged
        self._on_pad: dict[str, OnPad] = {}
        self._delivered: dict[str, float] = {}  # per UGV: what it has paid for those charges

    def touched_down(self, uav: str, host: str | None, t: float, energy_j: float) -> None:
        """`uav` is on the ground at mission time `t` with `energy_j` (its telemetry's)."""
        if uav in self.bridge_charged and host is not None:
            self._on_pad[uav] = OnPad(host, t, energy_j, t)

    def took_off(self, uav: str) -> None:
        self._on_pad.pop(uav, None)

    def on_pad(self, uav: str) -> OnPad | None:
        return self._on_pad.get(uav)

    def advance(self, t: float, ugv_speed_mps: dict[str, float]) -> None:
        """Charge every UAV on a charging pad up to mission time `t`.

        The UGVs' ground speeds decide whether a UGV's pad charges over the interval
        (taken as constant since the last call: snapshots come at several Hz).
        """
        for uav, pad in self._on_pad.items():
            start = max(pad.at_s, pad.since_s + self.model.rules.landing_time_s)
            if t > start and self._charges(pad.host, ugv_speed_mps):
                before = pad.energy_j
                pad.energy_j = self.model.uav(uav).spec.charged(pad.energy_j, t - start)
                if pad.host in ugv_speed_mps:
                    paid = (pad.energy_j - before) * self.model.rules.ugv_charge_efficiency
                    self._delivered[pad.host] = self._delivered.get(pad.host, 0.0) + paid
            pad.at_s = max(pad.at_s, t)

    def delivered_j(self, ugv: str) -> float:
        """What UGV `ugv` has paid, by the model, for the charges the bridge accounts for."""
        return self._delivered.get(ugv, 0.0)

    def energy_j(self, uav: str) -> float | None:
        """The believed energy of a bridge-charged UAV on a pad; None if the bridge does not
        account for it now (in the air, or its vehicle reports its own charge)."""
        pad = self._on_pad.get(uav)
        return None if pad is None else pad.energy_j

    def _charges(self, host: str, ugv_speed_mps: dict[str, float]) -> bool:
        if host in ugv_speed_mps:
            limit = self.model.rules.ugv_max_speed_charging_mps
            return limit is None or ugv_speed_mps[host] <= limit
        for depot in self.model.world.depots:
            if depot.id == host:
                return depot.charges_uavs
        return False
