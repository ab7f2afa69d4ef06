"""The simulated world: point-mass vehicles, batteries, depots and UGV pads.

`World.step(dt)` is pure and deterministic: no I/O, no clocks, no randomness.
Autopilots steer vehicles through `goto` / `takeoff` / `land` / `hold`; the
world moves them, integrates energy by the paper's power curves and decides
docking, pad allocation and charging.

A UAV docked on a UGV rides along with it, unless the fleet's rules say UGVs do not
carry UAVs (`rules.ugv_carries_uavs: false`, as in ArduPilot SITL, where two simulations
do not touch): then it stays where it landed, and once the UGV has driven beyond the dock
radius it stands on the ground off-pad and no longer charges.

Energy per step is exact for the piecewise-constant motion the world models:
a leg that ends inside a step is charged Pe(v) up to the arrival instant and
Pe(0) (hover, or the UGV's idle draw) after it.

One module, over 500 lines: every vehicle's motion, energy and docking is
advanced by the same step, which must see them all.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock.items import LandedState
from vehicle_models.fleet import FleetConfig, Vehicle
from vehicle_models.power import ChargeCurve, UavPowerCurve, UgvPowerCurve

__all__ = [
    "BatteryModel",
    "EventKind",
    "Guidance",
    "Kinematics",
    "LandedState",
    "SimVehicle",
    "World",
    "WorldEvent",
]


class EventKind(enum.Enum):
    TOOK_OFF = "took_off"
    LANDED = "landed"
    DOCKED = "docked"
    LEFT_BEHIND = "left_behind"
    CHARGING = "charging"
    FORCED_LANDING = "forced_landing"
    UGV_EMPTY = "ugv_empty"
    BATTERY_FAULT = "battery_fault"


@dataclass(frozen=True, slots=True)
class WorldEvent:
    t: float
    vehicle_id: str
    kind: EventKind
    text: str


@dataclass(frozen=True, slots=True)
class Kinematics:
    """Fixed vertical rates (ArduCopter's WPNAV_SPEED_UP / _DN defaults)."""

    climb_mps: float = 2.5
    descent_mps: float = 1.5


@dataclass(frozen=True, slots=True)
class BatteryModel:
    """A linear state-of-charge voltage model: V = v_empty + (v_full - v_empty) SoC."""

    v_empty: float
    v_full: float
    chemistry: int  # MAV_BATTERY_TYPE

    def voltage(self, soc: float) -> float:
        return self.v_empty + (self.v_full - self.v_empty) * min(1.0, max(0.0, soc))

    def charge_c(self, battery_j: float, soc_from: float, soc_to: float) -> float:
        """Coulombs drawn taking the pack from `soc_from` down to `soc_to`: the integral
        of dE / V(SoC), which is what `World` counts as energy is spent."""
        a, b = self.v_empty, self.v_full - self.v_empty
        if b == 0.0:
            return battery_j * (soc_from - soc_to) / a
        return battery_j / b * math.log((a + b * soc_from) / (a + b * soc_to))


UAV_BATTERY = BatteryModel(v_empty=19.8, v_full=25.2, chemistry=mavlink.MAV_BATTERY_TYPE_LIPO)
# 13S Li-ion (3.0-4.2 V a cell), 48 V class; reported as LIFE (LiFePO4), as it always was.
UGV_BATTERY = BatteryModel(v_empty=39.0, v_full=54.6, chemistry=mavlink.MAV_BATTERY_TYPE_LIFE)


@dataclass(slots=True)
class Guidance:
    """Where the autopilot wants the vehicle: a point, a speed, and whether to land there."""

    x: float
    y: float
    z: float
    speed_mps: float
    land: bool = False


@dataclass(slots=True)
class SimVehicle:
    """The physical state of one vehicle (local ENU metres, joules, watts)."""

    id: str
    kind: str  # "uav" or "ugv"
    battery_j: float
    max_speed_mps: float
    battery: BatteryModel
    x: float
    y: float
    z: float = 0.0
    energy_j: float = 0.0
    landed_state: LandedState = LandedState.ON_GROUND
    guidance: Guidance | None = None
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    heading_deg: float = 0.0
    power_w: float = 0.0  # battery output at the end of the last step (negative: charging)
    charge_power_w: float = 0.0  # power delivered into this UAV's battery
    consumed_c: float = 0.0  # charge drawn, coulombs (negative when charged back)
    docked_on: str | None = None
    site: str | None = None  # charging site key: "depot:<id>" or "ugv:<id>"
    stranded: bool = False  # forced landing on an empty battery: never charges there
    empty: bool = False
    pads: int = 0
    leg_speed_mps: float = 0.0
    # The ground rules' windows (FleetConfig.rules; planner/implementation.py models them
    # as the first and last seconds of a ground segment, in which nothing charges):
    charge_from_s: float = 0.0  # no charge before this time: the landing window
    takeoff_at_s: float | None = None  # a take-off waiting out its window on the pad

    @property
    def is_uav(self) -> bool:
        return self.kind == "uav"

    @property
    def soc(self) -> float:
        return self.energy_j / self.battery_j

    @property
    def ground_speed_mps(self) -> float:
        return math.hypot(self.vx, self.vy)

    @property
    def charging(self) -> bool:
        return self.charge_power_w > 0.0

    @property
    def on_ground(self) -> bool:
        return self.landed_state == LandedState.ON_GROUND

    def at_target(self, tolerance_m: float = 0.01) -> bool:
        g = self.guidance
        if g is None:
            return True
        return math.hypot(g.x - self.x, g.y - self.y) <= tolerance_m and (
            g.land or abs(g.z - self.z) <= tolerance_m
        )


@dataclass(slots=True)
class _Site:
    """A place that charges UAVs: a depot or a UGV, with `pads` (None: unlimited)."""

    key: str
    pads: int | None
    queue: list[str] = field(default_factory=list)  # first come, first served

    def holds_pad(self, vehicle_id: str) -> bool:
        if vehicle_id not in self.queue:
            return False
        return self.pads is None or self.queue.index(vehicle_id) < self.pads


class World:
    """Every vehicle, depot and pad of one fleet file, advanced by `step(dt)`."""

    def __init__(self, config: FleetConfig, kinematics: Kinematics | None = None) -> None:
        self.config = config
        self.kinematics = kinematics or Kinematics()
        self.t = 0.0
        self.vehicles: dict[str, SimVehicle] = {}
        self._uav_power: dict[str, UavPowerCurve] = {}
        self._charge: dict[str, ChargeCurve] = {}
        self._ugv_power: dict[str, UgvPowerCurve] = {}
        self._sites: dict[str, _Site] = {}
        self._events: list[WorldEvent] = []
        # Every depot has pads to land on (a plan may end a UAV on one, docked); only those
        # with charges_uavs charge.
        self._no_charge: set[str] = set()
        for depot in config.depots:
            self._sites[f"depot:{depot.id}"] = _Site(f"depot:{depot.id}", depot.uav_pads)
            if not depot.charges_uavs:
                self._no_charge.add(f"depot:{depot.id}")
        for v in config.vehicles:
            self._add(v)
        for v in config.uavs:
            self._seat_at_start(self.vehicles[v.id], v)

    def _add(self, v: Vehicle) -> None:
        x, y = self.config.start_xy(v)
        sim = SimVehicle(
            id=v.id,
            kind=v.type,
            battery_j=v.battery_j,
            max_speed_mps=v.max_speed_mps,
            battery=UAV_BATTERY if v.type == "uav" else UGV_BATTERY,
            x=x,
            y=y,
            energy_j=v.energy0_j,
            pads=v.pads,
        )
        self.vehicles[v.id] = sim
        if v.type == "uav":
            spec = self.config.uav_spec(v)
            self._uav_power[v.id] = spec.power
            self._charge[v.id] = spec.charge
        else:
            self._ugv_power[v.id] = self.config.ugv_spec(v).power
            self._sites[f"ugv:{v.id}"] = _Site(f"ugv:{v.id}", v.pads)
        sim.power_w = self._idle_power(sim)

    def _seat_at_start(self, uav: SimVehicle, v: Vehicle) -> None:
        # A UAV that starts at a depot is on that depot's pad, even if a UGV starts there too.
        key = f"depot:{v.start}" if isinstance(v.start, str) else None
        if key is not None and key in self._sites:
            self._sites[key].queue.append(uav.id)
            uav.site = key
        else:
            self._settle(uav)

    # Commands from the autopilots -----------------------------------------

    def goto(self, vehicle_id: str, x: float, y: float, z: float, speed_mps: float) -> None:
        v = self.vehicles[vehicle_id]
        if v.stranded:
            return  # a forced landing cannot be overridden
        if not v.is_uav:
            z = 0.0
        v.guidance = Guidance(x, y, z, min(speed_mps, v.max_speed_mps))

    def hold(self, vehicle_id: str) -> None:
        """Stop where it is; on the ground this also cancels a take-off still in its window."""
        v = self.vehicles[vehicle_id]
        if v.stranded:
            return
        if v.on_ground:
            v.guidance = None
            v.takeoff_at_s = None
        else:
            v.guidance = Guidance(v.x, v.y, v.z, 0.0)

    def takeoff(self, vehicle_id: str, altitude_m: float) -> None:
        """Leave the ground (or the UGV's deck) and climb vertically to `altitude_m`.

        Under ground rules with a take-off time the UAV first spends `takeoff_time_s`
        on its pad, holding it and not charging (the spool-up), then lifts off.
        """
        v = self.vehicles[vehicle_id]
        if not v.is_uav or v.empty or not v.on_ground or v.takeoff_at_s is not None:
            return
        rules = self.config.rules
        v.energy_j = max(0.0, v.energy_j - rules.takeoff_energy_j)
        v.guidance = Guidance(v.x, v.y, max(altitude_m, 0.5), 0.0)
        if rules.takeoff_time_s > 0.0:
            v.takeoff_at_s = self.t + rules.takeoff_time_s
            return
        self._lift(v)

    def _lift(self, v: SimVehicle) -> None:
        v.takeoff_at_s = None
        self._leave_site(v)
        v.landed_state = LandedState.TAKEOFF
        self._emit(v, EventKind.TOOK_OFF, "Takeoff")

    def land(
        self,
        vehicle_id: str,
        x: float | None = None,
        y: float | None = None,
        speed_mps: float | None = None,
    ) -> None:
        """Fly to (x, y) at the current altitude, then descend and touch down."""
        v = self.vehicles[vehicle_id]
        if not v.is_uav:
            return
        if v.on_ground:
            self.hold(vehicle_id)  # a take-off still on its pad is called off
            return
        speed = speed_mps if speed_mps is not None else v.max_speed_mps
        tx = v.x if x is None else x
        ty = v.y if y is None else y
        v.guidance = Guidance(tx, ty, 0.0, min(speed, v.max_speed_mps), land=True)
        v.landed_state = LandedState.LANDING

    def set_charge(self, vehicle_id: str, soc: float) -> None:
        """The pack holds `soc` of its capacity now, charge drawn as if spent from full."""
        v = self.vehicles[vehicle_id]
        soc = min(1.0, max(0.0, soc))
        v.energy_j = soc * v.battery_j
        v.consumed_c = v.battery.charge_c(v.battery_j, 1.0, soc)

    def drain(self, vehicle_id: str, energy_j: float, reason: str = "battery fault") -> None:
        """A sudden loss of stored energy (the battery fault knob)."""
        v = self.vehicles[vehicle_id]
        v.energy_j = max(0.0, v.energy_j - energy_j)
        self._emit(v, EventKind.BATTERY_FAULT, f"Battery: {reason}")

    # Queries ----------------------------------------------------------------

    def drain_events(self) -> list[WorldEvent]:
        events, self._events = self._events, []
        return events

    def pad_holders(self, site_key: str) -> list[str]:
        site = self._sites[site_key]
        return [vid for vid in site.queue if site.holds_pad(vid)]

    # The step -------------------------------------------------------------

    def step(self, dt: float) -> None:
        """Advance every vehicle by `dt` seconds: motion, energy, docking, charging."""
        if dt <= 0.0:
            return
        for v in self.vehicles.values():
            if not v.is_uav:
                self._step_ugv(v, dt)
        for v in self.vehicles.values():
            if v.is_uav:
                self._step_uav(v, dt)
        for v in self.vehicles.values():
            if v.is_uav:
                self._charge_uav(v, dt)
        for v in self.vehicles.values():
            v.power_w = self._instant_power(v)
        self.t += dt

    def _move_xy(self, v: SimVehicle, g: Guidance, dt: float) -> float:
        """Move toward the guidance point; return the time spent moving within `dt`."""
        dx, dy = g.x - v.x, g.y - v.y
        dist = math.hypot(dx, dy)
        speed = min(g.speed_mps, v.max_speed_mps)
        if dist <= 1e-9 or speed <= 0.0:
            v.vx = v.vy = 0.0
            if dist <= 1e-9:
                v.x, v.y = g.x, g.y
            return 0.0
        t_move = min(dt, dist / speed)
        ux, uy = dx / dist, dy / dist
        if t_move < dt:
            v.x, v.y = g.x, g.y
            v.vx = v.vy = 0.0
        else:
            v.x += ux * speed * dt
            v.y += uy * speed * dt
            v.vx, v.vy = ux * speed, uy * speed
        v.heading_deg = math.degrees(math.atan2(ux, uy)) % 360.0
        v.leg_speed_mps = speed
        return t_move

    def _step_ugv(self, v: SimVehicle, dt: float) -> None:
        curve = self._ugv_power[v.id]
        g = v.guidance
        t_move = 0.0 if g is None or v.empty else self._move_xy(v, g, dt)
        if g is None or v.empty:
            v.vx = v.vy = 0.0
        # Eq. (gndpower): Pe_g(v) while moving, the idle 200 W for the rest of the step.
        used = curve.power_w(v.leg_speed_mps) * t_move + curve.power_w(0.0) * (dt - t_move)
        self._spend(v, used, dt)
        if v.energy_j <= 0.0 and not v.empty:
            v.empty = True
            v.guidance = None
            v.vx = v.vy = 0.0
            self._emit(v, EventKind.UGV_EMPTY, "Battery empty: vehicle stopped")

    def _step_uav(self, v: SimVehicle, dt: float) -> None:
        if v.on_ground and v.takeoff_at_s is not None and self.t >= v.takeoff_at_s - 1e-9:
            self._lift(v)
        if v.on_ground:
            v.vx = v.vy = v.vz = 0.0
            self._follow_carrier(v)
            return
        g = v.guidance or Guidance(v.x, v.y, v.z, 0.0)
        z0 = v.z
        t_move = self._move_xy(v, g, dt)
        k = self.kinematics
        if g.land:
            # Land: arrive over the point first, then descend for the rest of the step.
            if math.hypot(g.x - v.x, g.y - v.y) <= 1e-9:
                v.z = max(0.0, v.z - k.descent_mps * (dt - t_move))
        elif g.z > v.z:
            v.z = min(g.z, v.z + k.climb_mps * dt)
        else:
            v.z = max(g.z, v.z - k.descent_mps * dt)
        v.vz = (v.z - z0) / dt
        # Eq. (airpower): Pe_a(v) at the ground speed flown, Pe_a(0) hovering or climbing.
        curve = self._uav_power[v.id]
        used = curve.power_w(v.leg_speed_mps) * t_move + curve.hover_w() * (dt - t_move)
        self._spend(v, used, dt)
        if v.landed_state == LandedState.TAKEOFF and v.z >= g.z - 1e-6:
            v.landed_state = LandedState.IN_AIR
        if g.land and v.z <= 0.0:
            self._touch_down(v, self.t + dt)
        elif v.energy_j <= 0.0 and not v.empty:
            v.empty = v.stranded = True
            self.land(v.id)
            self._emit(v, EventKind.FORCED_LANDING, "Battery empty: forced landing")

    def _spend(self, v: SimVehicle, energy_j: float, dt: float) -> None:
        spent = min(energy_j, v.energy_j)
        v.energy_j -= spent
        v.consumed_c += spent / v.battery.voltage(v.soc)

    def _touch_down(self, v: SimVehicle, t: float) -> None:
        v.z = 0.0
        v.vx = v.vy = v.vz = 0.0
        v.guidance = None
        v.landed_state = LandedState.ON_GROUND
        rules = self.config.rules
        v.energy_j = max(0.0, v.energy_j - rules.landing_energy_j)
        v.charge_from_s = t + rules.landing_time_s
        self._emit(v, EventKind.LANDED, "Landed")
        self._settle(v)

    def _settle(self, v: SimVehicle) -> None:
        """Dock on the nearest UGV or depot within dock_radius_m; a tie goes to the depot."""
        if v.stranded:
            return
        rules = self.config.rules
        best: tuple[float, int, str] | None = None
        for key, site in self._sites.items():
            kind, ident = key.split(":", 1)
            if kind == "depot":
                d = self.config.depot(ident)
                dist, rank = math.hypot(d.x - v.x, d.y - v.y), 0
            else:
                ugv = self.vehicles[ident]
                slow = rules.ugv_max_speed_docking_mps
                if slow is not None and ugv.ground_speed_mps > slow:
                    continue
                dist, rank = math.hypot(ugv.x - v.x, ugv.y - v.y), 1
            if dist <= rules.dock_radius_m and (best is None or (dist, rank) < best[:2]):
                best = (dist, rank, site.key)
        if best is None:
            return
        site = self._sites[best[2]]
        site.queue.append(v.id)
        v.site = site.key
        if site.key.startswith("ugv:"):
            v.docked_on = site.key[4:]
            self._follow_carrier(v)
            self._emit(v, EventKind.DOCKED, f"Docked on {v.docked_on}")

    def _leave_site(self, v: SimVehicle) -> None:
        if v.site is not None:
            self._sites[v.site].queue.remove(v.id)
        v.site = None
        v.docked_on = None
        v.charge_power_w = 0.0

    def _follow_carrier(self, v: SimVehicle) -> None:
        if v.docked_on is None:
            return
        ugv = self.vehicles[v.docked_on]
        rules = self.config.rules
        if rules.ugv_carries_uavs:
            v.x, v.y = ugv.x, ugv.y
            v.vx, v.vy = ugv.vx, ugv.vy
            return
        # Not carried (SITL): it stays where it landed; a UGV gone beyond the dock radius
        # leaves it on the ground off-pad, where it no longer charges.
        v.vx = v.vy = 0.0
        if math.hypot(ugv.x - v.x, ugv.y - v.y) > rules.dock_radius_m:
            host = v.docked_on
            self._leave_site(v)
            self._emit(v, EventKind.LEFT_BEHIND, f"Left behind: {host} drove away")

    def _charge_uav(self, v: SimVehicle, dt: float) -> None:
        was_charging = v.charging
        v.charge_power_w = 0.0
        if v.site is None or not v.on_ground or v.stranded or v.takeoff_at_s is not None:
            return
        if v.site in self._no_charge:
            return
        if not self._sites[v.site].holds_pad(v.id):
            return
        # The landing window charges nothing; a step it ends in charges for the rest.
        span = min(dt, self.t + dt - v.charge_from_s)
        if span <= 0.0:
            return
        curve = self._charge[v.id]
        carrier = self.vehicles[v.docked_on] if v.docked_on else None
        rules = self.config.rules
        if carrier is not None:
            limit = rules.ugv_max_speed_charging_mps
            if carrier.empty or (limit is not None and carrier.ground_speed_mps > limit):
                return
        # Eq. (aircharge), integrated exactly over the step.
        gain = min(v.battery_j, curve.energy_after(v.energy_j, span)) - v.energy_j
        if carrier is not None:
            # Eq. (22): the docked UAV's gain is paid by the UGV, times the efficiency factor.
            eff = rules.ugv_charge_efficiency
            gain = min(gain, carrier.energy_j / eff)
            self._spend(carrier, eff * gain, dt)
        if gain <= 0.0:
            return
        v.energy_j += gain
        v.consumed_c -= gain / v.battery.voltage(v.soc)
        v.charge_power_w = gain / dt
        if not was_charging:
            self._emit(v, EventKind.CHARGING, "Charging")

    def _idle_power(self, v: SimVehicle) -> float:
        if v.is_uav:
            return 0.0
        return 0.0 if v.empty else self._ugv_power[v.id].power_w(0.0)

    def _instant_power(self, v: SimVehicle) -> float:
        """Battery output now: draw minus charge received, plus charge delivered (UGV)."""
        if v.is_uav:
            if v.on_ground:
                return -v.charge_power_w
            return self._uav_power[v.id].power_w(v.ground_speed_mps)
        if v.empty:
            return 0.0
        p = self._ugv_power[v.id].power_w(v.ground_speed_mps)
        eff = self.config.rules.ugv_charge_efficiency
        for uav in self.vehicles.values():
            if uav.docked_on == v.id:
                p += eff * uav.charge_power_w
        return p

    def _emit(self, v: SimVehicle, kind: EventKind, text: str) -> None:
        self._events.append(WorldEvent(self.t, v.id, kind, text))
