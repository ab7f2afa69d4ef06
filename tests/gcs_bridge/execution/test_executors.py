"""The leg executors against the mock over TCP: departures, landings on a parked UGV, holds."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import math
from collections.abc import AsyncIterator

import pytest

from gcs_bridge.execution import ExecutionContext, UavExecutor, UgvExecutor, to_wire
from gcs_bridge.mavlink import Vehicle, open_vehicle
from gcs_bridge.missions.items import MAV_CMD_NAV_LOITER_UNLIM, VehicleMissions
from gcs_bridge.missions.legs import plan_to_missions
from gcs_bridge.publishing.mqtt import NullPublisher
from gcs_bridge.records.executed import Sample
from gcs_bridge.session import LiveState
from gcs_bridge.state.plans import ActivePlan
from planner.continuous.implementation import simulate
from planner.continuous.verify import verify
from planner.model.plan import Breakpoint, Plan, TaskSitePoint, VehiclePlan
from planner.model.problem import PlanningModel
from planner.model.world import World
from sitl_mock import MockFleet
from tests.gcs_bridge.helpers import (
    B,
    P,
    late_ugv_plan,
    rendezvous_plan,
    transfer_plan,
    two_vehicle_plan,
)
from vehicle_models.fleet import FleetConfig
from vehicle_models.geo import LocalFrame

SPEEDUP = 20.0


@contextlib.asynccontextmanager
async def live_hub(
    fleet: FleetConfig,
) -> AsyncIterator[tuple[LiveState, dict[str, Vehicle], MockFleet]]:
    """The mock in-process, a Vehicle per fleet vehicle, and a LiveState fed by their telemetry."""
    frame = LocalFrame(fleet.origin.lat, fleet.origin.lon, fleet.origin.alt)
    async with (
        MockFleet(fleet, speedup=SPEEDUP, base_port=0) as mock,
        contextlib.AsyncExitStack() as stack,
    ):
        vehicles = {
            v.id: await stack.enter_async_context(
                open_vehicle(fleet, v.id, connection=mock.connection(v.id), heartbeat_timeout=2.0)
            )
            for v in fleet.vehicles
        }
        hub = LiveState(fleet, World.from_fleet(fleet), frame, SPEEDUP, NullPublisher())

        async def feed(vid: str, vehicle: Vehicle) -> None:
            async for t in vehicle.telemetry():
                hub.update(vid, t)

        tasks = [asyncio.create_task(feed(vid, v)) for vid, v in vehicles.items()]
        try:
            await hub.waiter.until(
                lambda: (
                    len(hub.telemetry.latest) == 3
                    and all(
                        t.x is not None and t.battery.energy_j is not None
                        for t in hub.telemetry.latest.values()
                    )
                ),
                60.0,
            )
            hub.telemetry.clock.start(hub.telemetry.latest)
            for v in fleet.uavs:
                hub.telemetry.settle(v.id)
            yield hub, vehicles, mock
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)


@contextlib.asynccontextmanager
async def executing(
    hub: LiveState,
    vehicles: dict[str, Vehicle],
    plan: Plan,
    ids: tuple[str, ...] = ("uav1", "uav2", "ugv1"),
) -> AsyncIterator[tuple[list[asyncio.Task[None]], list[str]]]:
    """The executors of `ids` flying `plan` (adopted as version 1): their tasks and the vehicles
    that got uploads. On leaving they are stopped, and none of them may have failed."""
    missions = plan_to_missions(plan, hub.fleet, hub.frame, world=hub.world)
    uploads: list[str] = []

    def executor(vid: str) -> UavExecutor | UgvExecutor:
        cls = UavExecutor if hub.telemetry.types[vid] == "uav" else UgvExecutor
        return cls(ExecutionContext.of(hub), vehicles[vid], lambda v, items: uploads.append(v))

    executors = [executor(vid) for vid in ids]
    hub.plans.adopt(ActivePlan(plan, 0.0, missions, 1, frozenset(missions)))
    tasks = [asyncio.create_task(e.run()) for e in executors]
    try:
        yield tasks, uploads
    finally:
        for task in tasks:
            task.cancel()
        results = await asyncio.gather(*tasks, return_exceptions=True)
    errors = [r for r in results if not isinstance(r, asyncio.CancelledError | type(None))]
    assert not errors, errors


def test_to_wire_keeps_every_field(mavlink_fleet: FleetConfig):
    """Planned items become the MAVLink layer's items with the same command, frame and values."""
    frame = LocalFrame(mavlink_fleet.origin.lat, mavlink_fleet.origin.lon, 0.0)
    missions = plan_to_missions(rendezvous_plan(mavlink_fleet), mavlink_fleet, frame)
    planned = missions["uav1"].legs[0].items
    wire = to_wire(planned)
    assert [w.command for w in wire] == [p.command for p in planned]
    assert planned[-1].command == MAV_CMD_NAV_LOITER_UNLIM
    for w, p in zip(wire, planned, strict=True):
        assert (w.p1, w.p2, w.lat, w.lon, w.alt) == (p.p1, p.p2, p.lat, p.lon, p.alt)


@pytest.mark.timeout(240)
async def test_uav_lands_on_the_parked_ugv_which_waits_for_it(mavlink_fleet: FleetConfig):
    """Departure not before the plan's, landing only on the parked UGV, release after both."""
    fleet = mavlink_fleet
    plan = rendezvous_plan(fleet)
    async with live_hub(fleet) as (hub, vehicles, mock):
        released: list[float] = []
        async with executing(hub, vehicles, plan) as (tasks, uploads):
            await hub.waiter.until(
                lambda: hub.activity.phase("ugv1") == "parked (end)" or _failed(tasks), 1500.0
            )
            released.append(hub.telemetry.now())
        world = mock.world
        # The mock's own view: uav1 sits on the UGV's pad, the UGV is at P.
        assert world.vehicles["uav1"].docked_on == "ugv1"
        assert math.dist((world.vehicles["ugv1"].x, world.vehicles["ugv1"].y), P) < 15.0
        assert sorted(uploads) == ["uav1", "ugv1"]  # uav2 has no leg to fly
        samples = hub.recorder.samples("uav1")
        first_air = min(s.t for s in samples if s.mode in ("move", "hover"))
        assert first_air >= 100.0 - 2.0  # not before the planned departure
        # Landing happened with the UGV already parked under it.
        ugv_at = {round(s.t): (s.x, s.y) for s in hub.recorder.samples("ugv1")}
        docked = min(s.t for s in samples if s.mode == "dock" and s.host == "ugv1")
        near = [ugv_at[k] for k in ugv_at if abs(k - docked) <= 2]
        assert near and all(math.dist(p, P) < 15.0 for p in near)
        assert released[0] >= 600.0  # the hold's planned release
        assert hub.sites.visited["B06"][1] == "uav1"  # P is road B's sample B06


async def fly_plan(fleet: FleetConfig, plan: Plan) -> tuple[LiveState, MockFleet, list[str], float]:
    """Run the three executors on `plan` until the UGV is parked at its end.

    Returns the hub, the mock, the vehicles that got uploads, and the UGV's release time.
    """
    async with live_hub(fleet) as (hub, vehicles, mock):
        async with executing(hub, vehicles, plan) as (tasks, uploads):
            await hub.waiter.until(
                lambda: hub.activity.phase("ugv1") == "parked (end)" or _failed(tasks), 1500.0
            )
            released = hub.telemetry.now()
        return hub, mock, sorted(uploads), released


def record_report(hub: LiveState, fleet: FleetConfig) -> list[str]:
    """The executed record's violations, its coverage time taken from its own implementation."""
    record = hub.recorder.to_plan(task_sites=[])
    cov = simulate(record, PlanningModel.from_fleet(fleet, hub.world)).coverage_time_s
    record = dataclasses.replace(record, coverage_time_s=cov)
    return [str(v) for v in verify(record, PlanningModel.from_fleet(fleet, hub.world)).violations]


def landed_waits(hub: LiveState) -> list[tuple[float, float, float]]:
    """(start, end, energy used) of uav1's landed stretches at P, from its record samples."""
    out: list[tuple[float, float, float]] = []
    run: list[Sample] = []
    for s in [*hub.recorder.samples("uav1"), None]:
        if s is not None and s.mode == "landed" and math.dist((s.x, s.y), P) < 15.0:
            run.append(s)
            continue
        if run:
            out.append((run[0].t, run[-1].t, run[0].energy_j - run[-1].energy_j))
            run = []
    return out


@pytest.mark.timeout(240)
async def test_planned_transfer_waits_landed_and_hops_once_the_ugv_is_parked(
    mavlink_fleet: FleetConfig,
):
    """A `landed` -> `dock` transfer: the hop departs only when the UGV is parked at P."""
    fleet = mavlink_fleet
    hub, mock, uploads, released = await fly_plan(fleet, transfer_plan(fleet))
    assert mock.world.vehicles["uav1"].docked_on == "ugv1"
    assert uploads == ["uav1", "uav1", "ugv1"]  # the leg to P, then the hop
    (start, end, used), *_ = landed_waits(hub)
    assert end - start > 60.0 and used <= 100.0  # 0 W on the ground (hJ resolution)
    samples = hub.recorder.samples("uav1")
    docked = min(s.t for s in samples if s.mode == "dock" and s.host == "ugv1")
    ugv_still = [s for s in hub.recorder.samples("ugv1") if s.mode == "wait" and s.t < docked]
    assert ugv_still and math.dist((ugv_still[-1].x, ugv_still[-1].y), P) < 15.0
    assert released >= 600.0
    assert record_report(hub, fleet) == []


@pytest.mark.timeout(240)
async def test_uav_early_for_a_late_ugv_lands_and_waits_instead_of_hovering(
    mavlink_fleet: FleetConfig,
):
    """Off-pad landings allowed: the UGV is late, uav1 lands at P, waits at 0 W, then hops."""
    fleet = mavlink_fleet
    assert fleet.rules.off_pad_landing
    hub, mock, uploads, _ = await fly_plan(fleet, late_ugv_plan(fleet))
    assert mock.world.vehicles["uav1"].docked_on == "ugv1"
    assert uploads == ["uav1", "uav1", "ugv1"]  # the leg, then the hop
    (start, end, used), *_ = landed_waits(hub)
    assert end - start > 30.0 and used <= 100.0
    assert record_report(hub, fleet) == []


@pytest.mark.timeout(240)
async def test_uav_early_for_a_late_ugv_hovers_where_off_pad_landing_is_forbidden(
    mavlink_fleet: FleetConfig,
):
    """The same plan under rules without off-pad landings: uav1 hovers until the UGV is there."""
    fleet = mavlink_fleet.model_copy(
        update={"rules": mavlink_fleet.rules.model_copy(update={"off_pad_landing": False})}
    )
    hub, mock, uploads, _ = await fly_plan(fleet, late_ugv_plan(fleet))
    assert mock.world.vehicles["uav1"].docked_on == "ugv1"
    assert uploads == ["uav1", "ugv1"]
    samples = hub.recorder.samples("uav1")
    assert not [s for s in samples if s.mode == "landed"]
    hovering = [s for s in samples if s.mode == "hover" and math.dist((s.x, s.y), P) < 15.0]
    assert hovering and hovering[-1].t - hovering[0].t > 30.0


@pytest.mark.timeout(240)
async def test_uav_landed_for_a_ugv_that_no_longer_comes_asks_for_a_replan(
    mavlink_fleet: FleetConfig,
):
    """The UGV's mission has no hold for uav1 (a newer plan's): uav1 lands at P, does not wait
    for it, and asks for a replan; the wait does not hold up the adoption of plans meanwhile."""
    fleet = mavlink_fleet
    plan = late_ugv_plan(fleet)
    async with live_hub(fleet) as (hub, vehicles, _mock):
        missions = dict(plan_to_missions(plan, fleet, hub.frame, world=hub.world))
        elsewhere = two_vehicle_plan(
            fleet,
            (Breakpoint(0, *B, "wait"), Breakpoint(600, *B, "end")),
            plan.vehicle("uav2").timeline,  # uav1's part is not used
            feasible=False,  # site P is never visited
        )
        missions["ugv1"] = plan_to_missions(elsewhere, fleet, hub.frame, world=hub.world)["ugv1"]
        executors = [
            UavExecutor(ExecutionContext.of(hub), vehicles["uav1"], lambda vid, items: None),
            UgvExecutor(ExecutionContext.of(hub), vehicles["ugv1"], lambda vid, items: None),
        ]
        hub.plans.adopt(ActivePlan(plan, 0.0, missions, 1, frozenset(missions)))
        tasks = [asyncio.create_task(e.run()) for e in executors]
        try:
            await hub.waiter.until(lambda: hub.plans.replan_requested or _failed(tasks), 600.0)
            await hub.waiter.until(
                lambda: hub.activity.phase("uav1") in ("ground", "done") or _failed(tasks), 60
            )
        finally:
            for task in tasks:
                task.cancel()
            results = await asyncio.gather(*tasks, return_exceptions=True)
        errors = [r for r in results if not isinstance(r, asyncio.CancelledError | type(None))]
        assert not errors, errors
        tel = hub.telemetry.latest["uav1"]
        assert not hub.telemetry.airborne("uav1") and hub.telemetry.placement("uav1").host is None
        assert tel.x is not None and tel.y is not None and math.dist((tel.x, tel.y), P) < 15.0
        assert hub.telemetry.now() < 400.0  # it did not wait out the stall guard


@pytest.mark.timeout(240)
async def test_a_leg_planned_from_a_ugv_the_uav_is_not_on_is_not_flown(
    mavlink_fleet: FleetConfig,
):
    """The plan has uav1 ride the UGV from B to P and take off there; uav1 really stayed on
    depot B's pad. When the UGV holds for its take-off 1.2 km away, uav1 does not fly that leg
    from B (its battery was planned for it from P): it stays on the ground and asks for a
    replan, and the UGV does not wait for a take-off that cannot happen."""
    fleet = mavlink_fleet
    plan = two_vehicle_plan(
        fleet,
        (Breakpoint(0, *B, "move"), Breakpoint(300, *P, "wait"), Breakpoint(600, *P, "end")),
        (
            Breakpoint(0, *B, "dock", host="ugv1"),
            Breakpoint(320, *P, "move"),
            Breakpoint(420, *B, "dock", host="B"),
            Breakpoint(600, *B, "end", host="B"),
        ),
    )
    async with live_hub(fleet) as (hub, vehicles, mock):
        assert hub.telemetry.placement("uav1").host == "B"  # where the mock seats it at the start
        async with executing(hub, vehicles, plan, ("uav1", "ugv1")) as (tasks, uploads):
            await hub.waiter.until(lambda: hub.plans.replan_requested or _failed(tasks), 600.0)
            asked_at = hub.telemetry.now()
            await hub.waiter.until(
                lambda: hub.activity.phase("ugv1") == "parked (end)" or _failed(tasks), 900
            )
        assert asked_at >= 300.0  # when the UGV held for the take-off at P
        assert uploads == ["ugv1"] and not hub.telemetry.airborne("uav1")
        assert mock.world.vehicles["uav1"].site == "depot:B"


def _failed(tasks: list[asyncio.Task[None]]) -> bool:
    return any(t.done() for t in tasks)


async def until_phase(
    hub: LiveState,
    tasks: list[asyncio.Task[None]],
    vid: str,
    phases: tuple[str, ...],
    timeout_s: float,
) -> None:
    """Wait until `vid` is in one of `phases` or an executor failed."""
    await hub.waiter.until(lambda: hub.activity.phase(vid) in phases or _failed(tasks), timeout_s)


@pytest.mark.timeout(240)
async def test_single_pad_rules_keep_two_take_offs_from_one_depot_apart(
    mavlink_fleet: FleetConfig,
):
    """Both UAVs are planned to leave depot B half a second apart; with one pad operation at a
    time and 6-s take-offs, uav2 waits for uav1's take-off, so the record keeps them apart."""
    rules = {"single_pad_operations": True, "takeoff_time_s": 6.0, "takeoff_energy_j": 4000.0}
    fleet = mavlink_fleet.model_copy(update={"rules": mavlink_fleet.rules.model_copy(update=rules)})

    def trip(vid: str, lift: float) -> VehiclePlan:
        return VehiclePlan(vid, "uav", 287_700.0, (
            Breakpoint(0, *B, "dock", host="B"),
            Breakpoint(lift, *B, "move"),
            Breakpoint(lift + 100, *P, "move"),
            Breakpoint(lift + 200, *B, "dock", host="B"),
            Breakpoint(400, *B, "end", host="B"),
        ))  # fmt: skip

    ugv = VehiclePlan("ugv1", "ugv", 25_010_000.0, (Breakpoint(0, *B, "wait"),
                                                    Breakpoint(400, *B, "end")))  # fmt: skip
    plan = Plan("arl-corridor", fleet.origin.lat, fleet.origin.lon, (TaskSitePoint("P", *P),),
                (trip("uav1", 6.0), trip("uav2", 6.5), ugv), 400.0, 106.0)  # fmt: skip
    async with live_hub(fleet) as (hub, vehicles, _):
        async with executing(hub, vehicles, plan, ("uav1", "uav2")) as (tasks, _uploads):
            await hub.waiter.until(
                lambda: (
                    all(hub.activity.phase(u) == "done" for u in ("uav1", "uav2")) or _failed(tasks)
                ),
                1500.0,
            )
        first_air = {
            u: min(s.t for s in hub.recorder.samples(u) if s.mode in ("move", "hover"))
            for u in ("uav1", "uav2")
        }
        assert first_air["uav2"] - first_air["uav1"] >= 6.0
        assert not [v for v in record_report(hub, fleet) if "overlaps" in v]


Q = (1200.0, 12700.0)  # another point on road B, 490 m from P


async def run_rendezvous(
    hub: LiveState,
    vehicles: dict[str, Vehicle],
    plan: Plan,
    missions: dict[str, VehicleMissions],
    **patience: float,
) -> list[asyncio.Task[None]]:
    """uav1's and ugv1's executors on `missions` (uav2 stays put), started."""
    uav = UavExecutor(
        ExecutionContext.of(hub), vehicles["uav1"], lambda v, i: None, stall_s=patience["stall_s"]
    )
    ugv = UgvExecutor(
        ExecutionContext.of(hub),
        vehicles["ugv1"],
        lambda v, i: None,
        patience_s=patience["patience_s"],
    )
    hub.plans.adopt(ActivePlan(plan, 0.0, missions, 1, frozenset(missions)))
    return [asyncio.create_task(uav.run()), asyncio.create_task(ugv.run())]


@pytest.mark.timeout(240)
async def test_a_ugv_does_not_hold_for_a_uav_that_gave_up_on_it(mavlink_fleet: FleetConfig):
    """ugv1 holds at P for uav1's landing while uav1, whose missions meet it at Q, lands there,
    waits and gives up: the UGV hears it, leaves its hold, and the plan is marked stale, where
    before both waited for each other for ever."""
    fleet = mavlink_fleet
    plan = rendezvous_plan(fleet)
    async with live_hub(fleet) as (hub, vehicles, _mock):
        missions = dict(plan_to_missions(plan, fleet, hub.frame, world=hub.world))
        at_q = two_vehicle_plan(  # the same rendezvous, moved to Q
            fleet,
            (Breakpoint(0, *B, "move"), Breakpoint(300, *Q, "wait"), Breakpoint(600, *Q, "end")),
            (
                Breakpoint(0, *B, "dock", host="B"),
                Breakpoint(100, *B, "move"),
                Breakpoint(250, *Q, "hover"),
                Breakpoint(300, *Q, "dock", host="ugv1"),
                Breakpoint(600, *Q, "end", host="ugv1"),
            ),
            feasible=False,  # site P is never visited
        )
        missions["uav1"] = plan_to_missions(at_q, fleet, hub.frame, world=hub.world)["uav1"]
        tasks = await run_rendezvous(hub, vehicles, plan, missions, stall_s=60.0, patience_s=1e6)
        try:
            await until_phase(hub, tasks, "ugv1", ("parked (end)",), 900.0)
        finally:
            for task in tasks:
                task.cancel()
            results = await asyncio.gather(*tasks, return_exceptions=True)
        assert not [r for r in results if not isinstance(r, asyncio.CancelledError | type(None))]
        assert hub.rendezvous.abandoned(1, "ugv1", "uav1")
        assert hub.plans.stale is not None and "not coming" in hub.plans.stale
        tel = hub.telemetry.latest["uav1"]
        assert tel.x is not None and tel.y is not None and math.dist((tel.x, tel.y), Q) < 15.0
        assert hub.rendezvous.passed("ugv1")  # it released the hold at P


@pytest.mark.timeout(240)
async def test_a_ugv_gives_up_on_a_uav_that_stays_on_the_ground_elsewhere(
    mavlink_fleet: FleetConfig,
):
    """ugv1 holds at P for uav1, which never leaves depot B: past the hold's release time and
    the UGV's patience it leaves, says so, and marks the plan stale."""
    fleet = mavlink_fleet
    plan = rendezvous_plan(fleet)
    async with live_hub(fleet) as (hub, vehicles, _mock):
        missions = dict(plan_to_missions(plan, fleet, hub.frame, world=hub.world))
        stays = two_vehicle_plan(
            fleet, plan.vehicle("ugv1").timeline, plan.vehicle("uav2").timeline
        )
        missions["uav1"] = plan_to_missions(stays, fleet, hub.frame, world=hub.world)["uav1"]
        tasks = await run_rendezvous(hub, vehicles, plan, missions, stall_s=1e6, patience_s=60.0)
        try:
            await until_phase(hub, tasks, "ugv1", ("parked (end)",), 1200.0)
            left_at = hub.telemetry.now()
        finally:
            for task in tasks:
                task.cancel()
            results = await asyncio.gather(*tasks, return_exceptions=True)
        assert not [r for r in results if not isinstance(r, asyncio.CancelledError | type(None))]
        assert hub.rendezvous.abandoned(1, "ugv1", "uav1")
        assert hub.plans.stale is not None and "gave up waiting for uav1" in hub.plans.stale
        assert left_at >= 600.0 + 60.0  # not before the release time and the patience
        assert hub.telemetry.placement("uav1").host == "B"
