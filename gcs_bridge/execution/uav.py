"""The UAV executor: a UAV's legs between dockings.

A UAV leg (issue 5, item 6): wait on the pad until the planned departure (mission
time) and the planned departure energy (the bridge owns the charge: it watches
the battery rise), and, taking off from a UGV, until the UGV is parked for it;
then upload the leg, GUIDED, arm, set the current item to the take-off and
MISSION_START (ArduCopter switches to AUTO and takes off into the mission).
The leg ends when the UAV is on the ground again (ArduCopter disarms itself
after landing), or, for a leg that ends on a UGV, hovering over the rendezvous
(NAV_LOITER_UNLIM): the bridge lands it with MAV_CMD_NAV_LAND only once the
UGV is within `RENDEZVOUS_M` and standing still, because a GCS cannot guide a
landing on a moving target.

A UAV that arrives before the UGV: where the fleet's rules allow off-pad
landings, it lands at the rendezvous and waits there at 0 W (plan format
`landed`) instead of hovering at Pe_a(0) = 241 W, and once the UGV is parked
for it, hops onto it (NAV_TAKEOFF to `HOP_ALT_M`, NAV_LAND on the UGV). It
does not come down while the UGV is driving up within reach of the touch-down:
the mock, like a deck, seats a UAV that touches down within the dock radius
(30 m) of a UGV on that UGV, and a landing on a moving UGV is what the bridge
avoids; it hovers those few seconds instead and lands on the parked UGV. Under
rules without off-pad landings it hovers, and lands where it is below
`HOVER_FLOOR` of its battery. A leg the plan starts from the ground next to a
rendezvous (a `landed` -> `dock` transfer) is such a hop too, and departs
only once the UGV is parked for it. Waiting on the ground costs nothing, so
it does not hold up replanning (`live.busy`): a new plan ends the wait, and so
does a UGV mission that no longer holds for the UAV (or `STALL_S`), which asks
for a replan.

The UGV's executor is `gcs_bridge.execution.ugv`; what both share, `gcs_bridge.execution.base`.

A new plan (`PlanBoard.active` with a higher version) replaces the legs still to
fly. A UAV in the air whose missions changed gets its new current leg (cut at
the adoption time, no take-off) uploaded and restarted at item 0; a UGV whose
mission changed gets it re-uploaded and restarted. `live.py` only adopts a plan
when no landing or take-off is under way, so these switches happen in plain
flight or on the ground.
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Sequence

from gcs_bridge.execution.base import (
    AT_POINT_M,
    ExecutionContext,
    ExecutionError,
    OnUpload,
    VehicleExecutor,
)
from gcs_bridge.execution.departure import HOP_RANGE_M, DepartureGate
from gcs_bridge.execution.energy_gate import DIVERT_AFTER_S, EnergyGate, commanded_speed
from gcs_bridge.mavlink import Vehicle
from gcs_bridge.missions.items import MAV_CMD_NAV_LOITER_UNLIM, Leg, Rendezvous
from gcs_bridge.missions.items import MissionItem as PlannedItem
from gcs_bridge.missions.legs import hop_mission
from gcs_bridge.state.pads import PAD_SLOP_S
from vehicle_models.fleet import Depot

__all__ = ["UavExecutor"]

log = logging.getLogger(__name__)

RENDEZVOUS_M = 10.0  # the UGV must be this close under a UAV waiting to land on it
HOVER_FLOOR = 0.08  # of capacity: a UAV waiting in the air for a UGV lands below this
HOP_ALT_M = 10.0  # a hop from the ground onto a parked UGV climbs this high
DESCENT_MPS = 1.5  # ArduCopter's WPNAV_SPEED_DN default (the mock descends at it too)
ARRIVAL_MARGIN_S = 10.0
STALL_S = 1800.0  # vehicle seconds past the planned rendezvous before a landed UAV gives up
TAKEOFF_S = 120.0  # vehicle seconds allowed for leaving the ground after MISSION_START
LANDING_S = 600.0  # vehicle seconds allowed for a commanded landing
AUTOPILOT_FLIES_S = 3600.0  # vehicle seconds a failsafe flight may take before the run gives up
PAD_WAIT_S = 300.0  # vehicle seconds a take-off or landing waits for a busy pad (single-pad rules)


class UavExecutor(VehicleExecutor):
    """Flies a UAV's legs, one mission each, and lands it on parked UGVs."""

    def __init__(
        self,
        ctx: ExecutionContext,
        vehicle: Vehicle,
        on_upload: OnUpload,
        *,
        stall_s: float = STALL_S,
    ) -> None:
        super().__init__(ctx, vehicle, on_upload)
        self.stall_s = stall_s
        self.capacity = ctx.fleet.vehicle(self.id).battery_j
        reserve = ctx.fleet.reserve_j(ctx.fleet.vehicle(self.id))
        self._gate = EnergyGate(self.id, ctx.model, ctx.energy, ctx.frame, reserve)
        self._departure = DepartureGate(ctx, self.id, self.capacity)
        self._short_since: float | None = None  # mission time the forecast fell below reserve
        self.legs: list[Leg] = []
        self.flown = 0
        self.uploaded: tuple[PlannedItem, ...] = ()

    def _sync(self) -> bool:
        """Take the legs of a newly adopted plan; True if our missions changed in it."""
        new = self._take_new_plan()
        if new is None:
            return False
        active, vm = new
        self.legs = list(vm.legs) if vm is not None else []
        return self.id in active.changed

    def _leg_name(self) -> str:
        return f"{self.flown + 1}/{self.flown + len(self.legs)}" if self.legs else f"{self.flown}/-"

    async def run(self) -> None:
        while True:
            self.ctx.activity.set(self.id, "ground" if self.legs else "done", self._leg_name())
            await self.until(lambda: self._new_plan() is not None or bool(self.legs))
            self._sync()
            if not self.legs:
                continue
            leg = self.legs[0]
            if leg.airborne:  # the plan thinks we fly; we stand: nothing to start from here
                log.warning("%s: plan has leg %d in the air; waiting", self.id, leg.index)
                self.legs.pop(0)
                continue
            if self._departure.already_aboard(leg):
                log.info("%s: already on %s; leg %d (a hop onto it) is not flown",
                         self.id, leg.lands_on, leg.index)  # fmt: skip
                self.legs.pop(0)
                continue
            if not await self._depart(leg):
                continue
            flown = await self._fly(leg)
            self.flown += 1
            if self.legs and self.legs[0] is flown:
                self.legs.pop(0)

    # Departure -------------------------------------------------------------------

    async def _depart(self, leg: Leg) -> bool:
        """Wait for the departure, then upload and start the leg; False if a new plan came."""
        self.ctx.activity.set(self.id, "ground", self._leg_name())
        await self.until(
            lambda: (
                self._new_plan() is not None or self._departure.ready(leg, self.version, self.t0)
            )
        )
        if self._new_plan() is not None:
            return False
        hop = self._departure.hop_target(leg)
        items = leg.items if hop is None else self._hop_items(hop.ugv)
        await self._launch(items)
        self.ctx.activity.set(self.id, "flying")
        return True

    async def _launch(self, items: Sequence[PlannedItem]) -> None:
        """Upload a mission that starts with a take-off, arm and start it, wait until airborne."""
        self.ctx.activity.set(self.id, "departing")
        host = self.telemetry.placement(self.id).host
        await self._upload(items, self._leg_name())
        self.uploaded = tuple(items)
        await self._set_charge()
        await self._retrying("GUIDED", lambda: self.vehicle.set_mode("GUIDED"))
        await self._retrying("arm", lambda: self.vehicle.arm())
        await self._set_current(0)
        rules = self.ctx.fleet.rules
        pad = host if rules.single_pad_operations else None  # one take-off at a time from it
        if pad is not None:
            await self._pad_turn(pad)
            self.ctx.pads.busy_until(pad, self.telemetry.now() + rules.takeoff_time_s + PAD_SLOP_S)
        await self._retrying("mission start", lambda: self.vehicle.start_mission())
        await self.until(lambda: self.telemetry.airborne(self.id), TAKEOFF_S)
        if pad is not None:
            self.ctx.pads.busy_until(pad, self.telemetry.now() + PAD_SLOP_S)
        self.telemetry.took_off(self.id)
        self.ctx.events.event(
            "takeoff",
            vehicle=self.id,
            leg=self._leg_name(),
            energy_j=round(self.telemetry.energy_j(self.id)),
        )

    async def _set_charge(self) -> None:
        """A UAV whose charge the bridge accounts for leaves with the autopilot told what it
        has (MAV_CMD_BATTERY_RESET), so its own battery reports and failsafes agree with the
        plan's energy; rounded down to 0.1 % of capacity."""
        believed = self.telemetry.ledger.energy_j(self.id)
        if believed is None:
            return
        pct = max(0.0, min(100.0, math.floor(1000.0 * believed / self.capacity) / 10.0))
        await self._retrying(
            "battery state of charge", lambda: self.vehicle.set_battery_remaining(pct)
        )
        self.ctx.events.event("battery_set", vehicle=self.id, percent=pct, energy_j=round(believed))

    async def _pad_turn(self, host: str) -> None:
        """Single-pad rules: wait until no other UAV lands on or takes off from `host`."""
        if self.ctx.pads.free(host, self.id):
            return
        self.ctx.activity.set(self.id, f"waiting for the pad on {host}")
        try:
            await self.until(lambda: self.ctx.pads.free(host, self.id), PAD_WAIT_S)
        except TimeoutError:
            log.warning("%s: %s stayed busy for %g s; going on", self.id, host, PAD_WAIT_S)

    def _touched_down(self, host: str | None) -> None:
        """A landing on `host`: its window runs, and keeps the pads busy (single-pad rules)."""
        self.ctx.pads.touched_down(self.id)
        rules = self.ctx.fleet.rules
        if host is not None and rules.single_pad_operations:
            self.ctx.pads.busy_until(host, self.telemetry.now() + rules.landing_time_s + PAD_SLOP_S)

    def _hop_items(self, ugv: str) -> tuple[PlannedItem, ...]:
        here, pad = self.tel, self.telemetry.latest[ugv]
        start = (here.lat or 0.0, here.lon or 0.0)
        return hop_mission(start, (pad.lat or start[0], pad.lon or start[1]), HOP_ALT_M)

    # Flight ------------------------------------------------------------------------

    def _at_loiter(self, leg: Leg) -> bool:
        r = leg.rendezvous
        if r is None or not self.uploaded or self.tel.mission_current != len(self.uploaded) - 1:
            return False
        if self.uploaded[-1].command != MAV_CMD_NAV_LOITER_UNLIM:
            return False  # a hop lands by itself
        return self._dist(r.x, r.y) <= AT_POINT_M

    def _leg_event(self, leg: Leg) -> bool:
        return (
            not self.telemetry.airborne(self.id)
            or self._at_loiter(leg)
            or self._new_plan() is not None
            or self.id in self.telemetry.taken_over
            or self._energy_due()
        )

    def _energy_due(self) -> bool:
        """The forecast arrival energy fell below the reserve (first time on this leg), or
        stayed there `DIVERT_AFTER_S` without a new plan: something to do."""
        tel = self.tel
        self.ctx.energy.commanded(self.id, commanded_speed(self.uploaded, tel.mission_current))
        forecast = self._gate.forecast(tel, self.telemetry.energy_j(self.id), self.uploaded)
        if not self._gate.short(forecast):
            return False
        now = self.telemetry.now()
        if self._short_since is None:
            return True
        return now >= self._short_since + DIVERT_AFTER_S

    async def _energy_short(self) -> None:
        """Ask for a plan that fits the battery as it is; failing one in time, divert."""
        tel, energy = self.tel, self.telemetry.energy_j(self.id)
        forecast = self._gate.forecast(tel, energy, self.uploaded)
        arrival = round(forecast.arrival_j) if forecast is not None else None
        if self._short_since is None:
            self._short_since = self.telemetry.now()
            why = f"{self.id} would end its leg with {arrival} J, below its reserve"
            self.ctx.events.event("energy_short", vehicle=self.id, arrival_j=arrival,
                                  reserve_j=round(self._gate.reserve_j))  # fmt: skip
            self.ctx.plans.request_replan(why, stale=True)
            return
        depot = self._gate.nearest_pad(tel, energy)
        where = (tel.lat or 0.0, tel.lon or 0.0) if depot is None else self._latlon(depot)
        self.ctx.events.event("diverted", vehicle=self.id, host=None if depot is None else depot.id,
                              energy_j=round(energy))  # fmt: skip
        self.ctx.activity.set(self.id, "landing")
        await self._land(where)
        self.ctx.plans.request_replan(f"{self.id} diverted to land", stale=True)

    def _latlon(self, depot: Depot) -> tuple[float, float]:
        lat, lon, _ = self.ctx.frame.to_geodetic(depot.x, depot.y)
        return (lat, lon)

    async def _fly(self, leg: Leg) -> Leg:
        """Fly `leg` to its landing; the leg flown last (a new plan may have replaced it)."""
        self._short_since = None
        while True:
            await self.until(functools.partial(self._leg_event, leg))
            if not self.telemetry.airborne(self.id):
                break
            if self.id in self.telemetry.taken_over:
                await self._autopilot_flies()
                break
            if self._new_plan() is not None:
                self._short_since = None
                leg = await self._switch_in_air(leg)
                continue
            if self._energy_due():
                await self._energy_short()
                continue
            await self._land_on_ugv(leg)
            break
        await self._landed(leg)
        return leg

    async def _autopilot_flies(self) -> None:
        """Its autopilot took over (a failsafe RTL or LAND): leave it be until it is down."""
        mode = self.telemetry.taken_over.get(self.id, "?")
        self.ctx.activity.set(self.id, f"flown by its autopilot ({mode})")
        try:
            await self.until(lambda: not self.telemetry.airborne(self.id), AUTOPILOT_FLIES_S)
        except TimeoutError as exc:
            raise ExecutionError(
                f"{self.id}: still flown by its autopilot ({mode}) after {AUTOPILOT_FLIES_S:g} s"
            ) from exc

    async def _switch_in_air(self, leg: Leg) -> Leg:
        """A new plan while flying: upload its current leg if ours changed, else keep flying."""
        changed = self._sync()
        head = self.legs[0] if self.legs else None
        if head is None or not head.airborne:
            log.warning("%s: new plan has no leg in the air for us; finishing this one", self.id)
            self.legs.insert(0, leg)
            return leg
        if changed:
            await self._upload(head.items, self._leg_name())
            self.uploaded = head.items
            await self._set_current(0)
            if self.tel.mode != "AUTO":
                await self._retrying("mission start", lambda: self.vehicle.start_mission())
        return head

    # Rendezvous ----------------------------------------------------------------------

    def _ugv_here(self, r: Rendezvous) -> bool:
        u = self.telemetry.latest[r.ugv]
        if u.x is None or u.y is None:
            return False
        return self._dist(u.x, u.y) <= RENDEZVOUS_M and self._still(r.ugv)

    def _ugv_arriving(self, r: Rendezvous) -> bool:
        """The UGV drives within reach of a touch-down at the rendezvous before it would end.

        Coming down then would have the UAV seated on a moving UGV (the dock radius rule).
        """
        u = self.telemetry.latest[r.ugv]
        if u.x is None or u.y is None or self._still(r.ugv):
            return False
        fleet = self.ctx.fleet
        descent_s = fleet.cruise_alt_m(fleet.vehicle(self.id)) / DESCENT_MPS
        vmax = self.ctx.fleet.vehicle(r.ugv).max_speed_mps
        reach = self.ctx.fleet.rules.dock_radius_m + vmax * (descent_s + ARRIVAL_MARGIN_S)
        return math.dist((u.x, u.y), (r.x, r.y)) <= reach

    def _running_low(self) -> bool:
        # Hovering for a UGV that does not come must not empty the battery: below this
        # floor the UAV lands where it is, and the next replan starts from there.
        return self.telemetry.energy_j(self.id) <= HOVER_FLOOR * self.capacity

    def _coming(self, r: Rendezvous) -> bool:
        """The UGV's mission still holds for us (or ends) at the rendezvous, and it has not
        given up on us."""
        if self.ctx.rendezvous.abandoned(self.version, r.ugv, self.id):
            return False
        active = self.ctx.plans.active
        vm = None if active is None else active.missions.get(r.ugv)
        if vm is None or not vm.legs or not vm.legs[0].items:
            return False
        released = self.ctx.rendezvous.passed(r.ugv)
        if any(self.id in h.landing and h.seq not in released for h in vm.holds):
            return True
        last = vm.legs[0].items[-1]
        x, y, _ = self.ctx.frame.to_local(last.lat, last.lon)
        return math.dist((x, y), (r.x, r.y)) <= HOP_RANGE_M

    async def _land_on_ugv(self, leg: Leg) -> None:
        r = leg.rendezvous
        if r is None:
            return
        self.ctx.activity.set(self.id, "waiting for " + r.ugv)
        off_pad = self.ctx.fleet.rules.off_pad_landing

        def may_land_off_pad() -> bool:
            return off_pad and not self._ugv_arriving(r)

        def ugv_gave_up() -> bool:
            return self.ctx.rendezvous.abandoned(self.version, r.ugv, self.id)

        await self.until(
            lambda: self._ugv_here(r) or self._running_low() or may_land_off_pad() or ugv_gave_up()
        )
        if self._ugv_here(r):
            if self.ctx.fleet.rules.single_pad_operations:
                await self._pad_turn(r.ugv)
            self.ctx.activity.set(self.id, "landing")
            u = self.telemetry.latest[r.ugv]
            await self._land((u.lat or r.lat, u.lon or r.lon))
        elif off_pad:
            await self._wait_on_ground(r)
        else:
            self.ctx.events.event(
                "landed_waiting",
                vehicle=self.id,
                ugv=r.ugv,
                energy_j=round(self.telemetry.energy_j(self.id)),
            )
            tel = self.telemetry.latest[self.id]
            await self._land((tel.lat or r.lat, tel.lon or r.lon))
            self._give_up(r, f"{self.id} landed where it was, not on {r.ugv}")

    async def _land(self, at: tuple[float, float]) -> None:
        await self._retrying("land", lambda: self.vehicle.land_at(*at))
        await self.until(lambda: not self.telemetry.airborne(self.id), LANDING_S)

    async def _wait_on_ground(self, r: Rendezvous) -> None:
        """Land at the rendezvous, wait there at 0 W, hop onto the UGV once it is parked for us."""
        self.ctx.events.event(
            "landed_waiting",
            vehicle=self.id,
            ugv=r.ugv,
            energy_j=round(self.telemetry.energy_j(self.id)),
        )
        await self._land((r.lat, r.lon))
        if self.telemetry.settle(self.id, prefer=r.ugv).host == r.ugv:
            self._touched_down(r.ugv)
            return  # the UGV was within the dock radius at touch-down: it took the UAV on board
        # Not "waiting for ...": on the ground the UAV spends nothing, so a better plan may be
        # adopted meanwhile (`live.busy`); the wait ends with it.
        self.ctx.activity.set(self.id, f"landed, waiting for {r.ugv}")
        await self._disarmed()
        deadline = self.t0 + r.t_s + self.stall_s

        def over() -> bool:
            return (
                self._departure.parked_for_us(r)
                or self._new_plan() is not None
                or not self._coming(r)
                or self.telemetry.now() > deadline
            )

        await self.until(over)
        if not self._departure.parked_for_us(r):
            if self._new_plan() is None:
                log.warning("%s: %s is not coming to the rendezvous; replanning", self.id, r.ugv)
                self._give_up(r, f"{r.ugv} is not coming for {self.id}")
            return
        await self._launch(self._hop_items(r.ugv))
        self.ctx.activity.set(self.id, "landing")
        await self.until(lambda: not self.telemetry.airborne(self.id), LANDING_S)

    def _give_up(self, r: Rendezvous, why: str) -> None:
        """Leave the rendezvous for good under this plan: the UGV stops waiting for us, and
        the plan, which has us meet it, is replaced by any plan that fits."""
        self.ctx.rendezvous.abandon(self.version, r.ugv, self.id)
        self.ctx.events.event("rendezvous_abandoned", vehicle=self.id, other=r.ugv, reason=why)
        self.ctx.plans.request_replan(why, stale=True)

    async def _disarmed(self) -> None:
        """ArduCopter disarms itself after landing; disarm it if it does not."""
        if not self.tel.armed:
            return
        try:
            await self.until(lambda: not self.tel.armed, 30.0)
        except TimeoutError:
            await self._retrying("disarm", lambda: self.vehicle.disarm())

    async def _landed(self, leg: Leg) -> None:
        place = self.telemetry.settle(self.id, prefer=leg.lands_on)
        self._touched_down(place.host)
        self.ctx.events.event(
            "dock" if place.host else "landed",
            vehicle=self.id,
            host=place.host,
            energy_j=round(self.telemetry.energy_j(self.id)),
        )
        await self._disarmed()
        if place.host is not None:
            await self._watch_charge(place.host)

    async def _watch_charge(self, host: str) -> None:
        """Report the charge once the battery rises on the pad (briefly; never blocks a leg)."""
        e0 = self.telemetry.energy_j(self.id)
        if e0 >= 0.999 * self.capacity:
            return
        try:
            await self.until(lambda: self.telemetry.energy_j(self.id) > e0 + 1.0, 60.0)
        except TimeoutError:
            return
        self.ctx.events.event("charge", vehicle=self.id, host=host, energy_j=round(e0))
