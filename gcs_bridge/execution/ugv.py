"""The UGV executor: one mission along the road, parked at each hold until its UAVs are done.

The UGV flies one mission; at each NAV_LOITER_UNLIM hold it waits until the
UAVs of that rendezvous have landed on it or taken off from it and the
planned release time has come, then MISSION_SET_CURRENT (as
MAV_CMD_DO_SET_MISSION_CURRENT) moves it on. A UGV whose mission changed in a
new plan gets it re-uploaded and restarted. It does not wait for the take-off
of a UAV that is not on it (a plan that thought it was, `live.stale_hosts`):
that UAV cannot take off from here. The holds it has passed are kept
on the `RendezvousBoard`, so a UAV waiting for it knows whether it is still
coming.
"""

from __future__ import annotations

import logging
import math

from gcs_bridge.execution.base import (
    AT_POINT_M,
    ExecutionContext,
    ExecutionError,
    OnUpload,
    VehicleExecutor,
)
from gcs_bridge.mavlink import Vehicle
from gcs_bridge.missions.items import Hold
from gcs_bridge.missions.items import MissionItem as PlannedItem

__all__ = ["UgvExecutor"]

log = logging.getLogger(__name__)

# Vehicle seconds past a hold's planned release that a UGV waits for a UAV standing on the
# ground elsewhere (a UAV in the air is on its way: its own battery bounds that wait).
HOLD_PATIENCE_S = 600.0
TAKEN_OVER_S = 1800.0  # vehicle seconds a UGV its autopilot drives waits for a plan to take it back


class UgvExecutor(VehicleExecutor):
    """Drives the UGV's mission and parks it at each hold until its UAVs are done."""

    def __init__(
        self,
        ctx: ExecutionContext,
        vehicle: Vehicle,
        on_upload: OnUpload,
        *,
        patience_s: float = HOLD_PATIENCE_S,
    ) -> None:
        super().__init__(ctx, vehicle, on_upload)
        self.patience_s = patience_s
        self.items: tuple[PlannedItem, ...] = ()
        self.holds: tuple[Hold, ...] = ()
        self._skipped: set[str] = set()  # departing UAVs it has stopped waiting for

    def _sync(self) -> bool:
        new = self._take_new_plan()
        if new is None:
            return False
        active, vm = new
        changed = self.id in active.changed or not self.items
        if vm is not None and vm.legs and changed:
            self.items, self.holds = vm.legs[0].items, vm.holds
            self.ctx.rendezvous.new_mission(self.id)
        elif vm is not None:
            self.holds = vm.holds  # same items; the hold times are the new plan's
        return changed and bool(self.items)

    async def run(self) -> None:
        await self.until(lambda: self._new_plan() is not None)
        while True:
            if self._sync():
                await self._start()
            if self.id in self.telemetry.taken_over:
                await self._autopilot_drives()
                continue
            await self.until(
                lambda: (
                    self._new_plan() is not None
                    or self.id in self.telemetry.taken_over
                    or self._at_hold() is not None
                    or (self._complete() and self.ctx.rendezvous.parked.get(self.id) != "end")
                )
            )
            if self._new_plan() is not None or self.id in self.telemetry.taken_over:
                continue
            hold = self._at_hold()
            if hold is not None:
                await self._serve(hold)
            elif self._complete():
                self.ctx.rendezvous.park(self.id, "end")
                self.ctx.activity.set(self.id, "parked (end)")

    async def _autopilot_drives(self) -> None:
        """Its autopilot took over (a failsafe RTL): command nothing until the next plan, whose
        mission start hands the vehicle back."""
        mode = self.telemetry.taken_over.get(self.id, "?")
        self.ctx.activity.set(self.id, f"driven by its autopilot ({mode})")
        try:
            await self.until(
                lambda: self._new_plan() is not None or self.id not in self.telemetry.taken_over,
                TAKEN_OVER_S,
            )
        except TimeoutError as exc:
            raise ExecutionError(
                f"{self.id}: driven by its autopilot ({mode}) for {TAKEN_OVER_S:g} s, no plan"
            ) from exc

    async def _start(self) -> None:
        self.ctx.rendezvous.park(self.id, None)
        self.ctx.activity.set(self.id, "starting", "1/1")
        await self._upload(self.items, "1/1")
        await self._set_current(0)
        if not self.tel.armed:
            await self._retrying("arm", lambda: self.vehicle.arm())
        await self._retrying("mission start", lambda: self.vehicle.start_mission())
        self.ctx.activity.set(self.id, "driving")

    def _at_hold(self) -> Hold | None:
        for h in self.holds:
            if h.seq in self.ctx.rendezvous.passed(self.id) or self.tel.mission_current != h.seq:
                continue
            if self._dist(h.x, h.y) <= AT_POINT_M and self._still():
                return h
        return None

    def _complete(self) -> bool:
        if not self.items or self.tel.mission_current != len(self.items) - 1:
            return False
        last = self.items[-1]
        x, y, _ = self.ctx.frame.to_local(last.lat, last.lon)
        return self._dist(x, y) <= AT_POINT_M and self._still()

    def _released(self, hold: Hold) -> bool:
        for uav in hold.landing:
            if self._left(uav, hold):
                continue  # it gave up on us, or we on it: nobody waits for a side that left
            if self.telemetry.airborne(uav) or self.telemetry.placement(uav).host != self.id:
                return False
        for uav in hold.departing:
            if not self._aboard(uav) or self._left(uav, hold):
                continue  # on the ground elsewhere: it cannot take off from here
            if not self.telemetry.airborne(uav) or self.ctx.activity.phase(uav) != "flying":
                return False
        return self.telemetry.now() >= self.t0 + hold.release_after_s

    def _left(self, uav: str, hold: Hold) -> bool:
        """`uav` and this UGV no longer meet at `hold`: it gave up on the rendezvous, or it
        stands on the ground, not on us, `patience_s` past the hold's release time."""
        board = self.ctx.rendezvous
        if board.abandoned(self.version, self.id, uav):
            return True
        if self.telemetry.airborne(uav) or self.telemetry.placement(uav).host == self.id:
            return False  # on its way (its own battery bounds that wait), or here
        if self.telemetry.now() < self.t0 + hold.release_after_s + self.patience_s:
            return False
        why = f"{self.id} gave up waiting for {uav}, which stays on the ground elsewhere"
        log.warning("%s", why)
        board.abandon(self.version, self.id, uav)
        self.ctx.events.event("rendezvous_abandoned", vehicle=self.id, other=uav, reason=why)
        self.ctx.plans.request_replan(why, stale=True)
        return True

    def _aboard(self, uav: str) -> bool:
        """In the air (it may have just left), on this UGV, or standing within its dock radius."""
        if self.telemetry.airborne(uav) or self.telemetry.placement(uav).host == self.id:
            return True
        u, me = self.telemetry.latest[uav], self.tel
        if u.x is None or u.y is None or me.x is None or me.y is None:
            return True  # no position: keep waiting, as before
        near = math.dist((u.x, u.y), (me.x, me.y)) <= self.ctx.fleet.rules.dock_radius_m
        if not near and uav not in self._skipped:
            self._skipped.add(uav)
            log.warning("%s: %s is to take off from it but is not on it; not waiting", self.id, uav)
        return near

    async def _serve(self, hold: Hold) -> None:
        """Parked at a hold: wait for its UAVs and its release time, then move on."""
        self.ctx.rendezvous.park(self.id, hold)
        who = ",".join((*hold.landing, *hold.departing))
        self.ctx.activity.set(self.id, f"parked for {who}")
        self.ctx.events.event(
            "hold", vehicle=self.id, landing=list(hold.landing), departing=list(hold.departing)
        )
        await self.until(lambda: self._new_plan() is not None or self._released(hold))
        if self._new_plan() is not None:
            return
        self.ctx.rendezvous.release(self.id, hold.seq)
        self.ctx.rendezvous.park(self.id, None)
        await self._set_current(hold.seq + 1)
        self.ctx.activity.set(self.id, "driving")
        self.ctx.events.event("release", vehicle=self.id, seq=hold.seq)
