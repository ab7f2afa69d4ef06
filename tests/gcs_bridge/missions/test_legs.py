"""Plan -> missions: UAV legs between ground phases, one UGV mission with holds at rendezvous."""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace

import pytest

from gcs_bridge.missions.items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_DELAY,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_MISSION,
    MissionItem,
    VehicleMissions,
    mission_digest,
    missions_changed,
)
from gcs_bridge.missions.legs import plan_to_missions
from planner.anytime.iterative import iterative_plan
from planner.continuous.implementation import simulate
from planner.model.plan import Breakpoint, Mode, Plan, VehiclePlan
from planner.model.problem import PlanningModel, PlanningProblem
from planner.model.world import World
from planner.solvers.api import Budget
from planner.solvers.registry import make_solvers
from tests.paths import ROOT
from vehicle_models.fleet import FleetConfig, load_fleet
from vehicle_models.geo import LocalFrame

CONFIGS = ROOT / "configs"
NAV = {MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_TAKEOFF}
B = (1010.0, 13400.0)  # depot B of configs/fleet.yaml
ROAD_B1 = (1360.0, 12250.0)  # the first vertex of road B after the depot
P1 = (0.5 * (B[0] + ROAD_B1[0]), 0.5 * (B[1] + ROAD_B1[1]))  # 601 m down the road


def frame_of(fleet: FleetConfig) -> LocalFrame:
    return LocalFrame(fleet.origin.lat, fleet.origin.lon, fleet.origin.alt)


def local(frame: LocalFrame, item: MissionItem) -> tuple[float, float]:
    x, y, _ = frame.to_local(item.lat, item.lon)
    return (x, y)


def bp(t: float, xy: tuple[float, float], mode: Mode, host: str | None = None) -> Breakpoint:
    return Breakpoint(t=t, x=xy[0], y=xy[1], mode=mode, host=host)


@pytest.fixture(scope="module")
def fleet() -> FleetConfig:
    return load_fleet(CONFIGS / "fleet.yaml")


@pytest.fixture(scope="module")
def real_plan(fleet: FleetConfig) -> Plan:
    """A TDO plan of the reference scenario (UAV landings off-pad, on depots and on the UGV)."""
    result = iterative_plan(
        PlanningProblem.from_fleet(fleet), make_solvers(["tdo"]), Budget.seconds(5)
    )
    return result.plan


@pytest.fixture(scope="module")
def real(real_plan: Plan, fleet: FleetConfig) -> dict[str, VehicleMissions]:
    return plan_to_missions(real_plan, fleet, frame_of(fleet))


@pytest.fixture(scope="module")
def hand_plan() -> Plan:
    """uav1 hovers, lands on the parked UGV, rides it, takes off from it and lands on B.

    ugv1 drives B -> P1 (2 m/s), waits 300-600 s, drives on to ROAD_B1 by 900 s.
    uav2 stays on depot B throughout.
    """
    ugv_at_800 = (P1[0] + (ROAD_B1[0] - P1[0]) * 2 / 3, P1[1] + (ROAD_B1[1] - P1[1]) * 2 / 3)
    hover = (2000.0, 13400.0)
    ugv = VehiclePlan(
        "ugv1",
        "ugv",
        25_010_000.0,
        (bp(0, B, "move"), bp(300, P1, "wait"), bp(600, P1, "move"), bp(900, ROAD_B1, "end")),
    )
    uav1 = VehiclePlan(
        "uav1",
        "uav",
        287_700.0,
        (
            bp(0, B, "move"),
            bp(100, hover, "hover"),
            bp(200, hover, "move"),
            bp(400, P1, "dock", "ugv1"),
            bp(800, ugv_at_800, "move"),
            bp(900, B, "dock", "B"),
            bp(1000, B, "end", "B"),
        ),
    )
    uav2 = VehiclePlan("uav2", "uav", 287_700.0, (bp(0, B, "dock", "B"), bp(1000, B, "end", "B")))
    return Plan("arl-corridor", 39.5, -76.7, (), (ugv, uav1, uav2), 1000.0, None)


@pytest.fixture(scope="module")
def hand(hand_plan: Plan, fleet: FleetConfig) -> dict[str, VehicleMissions]:
    return plan_to_missions(hand_plan, fleet, frame_of(fleet))


def commands(items: tuple[MissionItem, ...]) -> list[int]:
    return [i.command for i in items]


# Hand-built plan: exact items ------------------------------------------------------


def test_hover_becomes_loiter_time_and_ugv_landing_ends_in_loiter_unlim(
    hand: dict[str, VehicleMissions], fleet: FleetConfig
) -> None:
    """Leg 0: take-off, speed, waypoint, 100 s LOITER_TIME, speed, WAYPOINT + LOITER_UNLIM."""
    leg = hand["uav1"][0]
    assert commands(leg.items) == [
        MAV_CMD_NAV_TAKEOFF,
        MAV_CMD_DO_CHANGE_SPEED,
        MAV_CMD_NAV_WAYPOINT,
        MAV_CMD_NAV_LOITER_TIME,
        MAV_CMD_DO_CHANGE_SPEED,
        MAV_CMD_NAV_WAYPOINT,
        MAV_CMD_NAV_LOITER_UNLIM,
    ]
    assert leg.items[3].p1 == 100.0
    assert leg.items[1].p2 == pytest.approx(9.9, abs=1e-3)
    assert leg.lands_on == "ugv1" and leg.takes_off_from == "B"
    assert leg.rendezvous is not None
    assert (leg.rendezvous.ugv, leg.rendezvous.t_s) == ("ugv1", 400.0)
    assert math.dist((leg.rendezvous.x, leg.rendezvous.y), P1) < 1e-6
    frame = frame_of(fleet)
    for item in leg.items[-2:]:
        assert math.dist(local(frame, item), P1) < 0.05


def test_take_off_from_the_ugv_and_land_on_the_depot(
    hand: dict[str, VehicleMissions], fleet: FleetConfig
) -> None:
    """Leg 1 departs at the dock's end from the UGV's position and ends with NAV_LAND on B."""
    leg = hand["uav1"][1]
    assert commands(leg.items) == [MAV_CMD_NAV_TAKEOFF, MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_LAND]
    assert (leg.depart_after_s, leg.takes_off_from, leg.lands_on) == (800.0, "ugv1", "B")
    assert leg.takeoff is not None and leg.takeoff.t_s == 800.0
    assert leg.rendezvous is None
    frame = frame_of(fleet)
    assert math.dist(local(frame, leg.items[-1]), B) < 0.05
    assert math.dist(local(frame, leg.items[0]), (leg.takeoff.x, leg.takeoff.y)) < 0.05


def test_ugv_mission_parks_for_every_rendezvous(hand: dict[str, VehicleMissions]) -> None:
    """The UGV waits with NAV_DELAY, then holds (LOITER_UNLIM) for the landing and the take-off."""
    ugv = hand["ugv1"]
    (leg,) = ugv.legs
    assert commands(leg.items) == [
        MAV_CMD_DO_CHANGE_SPEED,
        MAV_CMD_NAV_WAYPOINT,  # P1 at 300 s
        MAV_CMD_NAV_WAYPOINT,
        MAV_CMD_NAV_DELAY,  # 300-400 s
        MAV_CMD_NAV_WAYPOINT,
        MAV_CMD_NAV_LOITER_UNLIM,  # uav1 lands at 400 s; planned release 600 s
        MAV_CMD_NAV_WAYPOINT,  # where uav1 takes off at 800 s
        MAV_CMD_NAV_WAYPOINT,
        MAV_CMD_NAV_LOITER_UNLIM,
        MAV_CMD_NAV_WAYPOINT,  # ROAD_B1
    ]
    assert leg.items[3].p1 == 100.0 and leg.items[3].frame == MAV_FRAME_MISSION
    land, takeoff = ugv.holds
    assert (land.seq, land.t_s, land.release_after_s, land.landing) == (5, 400.0, 600.0, ("uav1",))
    assert (takeoff.seq, takeoff.t_s, takeoff.departing) == (8, 800.0, ("uav1",))
    for hold in ugv.holds:
        assert leg.items[hold.seq].command == MAV_CMD_NAV_LOITER_UNLIM


def test_a_uav_that_never_flies_has_no_legs(hand: dict[str, VehicleMissions]) -> None:
    """uav2 stays docked on B: nothing to upload."""
    assert len(hand["uav2"]) == 0


def test_from_t_drops_flown_legs_and_starts_the_ugv_where_it_is(
    hand_plan: Plan, fleet: FleetConfig
) -> None:
    """At 450 s uav1 rides the UGV: its only leg is the 800 s take-off; the UGV waits 150 s."""
    m = plan_to_missions(hand_plan, fleet, frame_of(fleet), from_t=450.0)
    assert [leg.depart_after_s for leg in m["uav1"]] == [800.0]
    ugv = m["ugv1"]
    assert commands(ugv[0].items)[:2] == [MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_DELAY]
    assert ugv[0].items[1].p1 == 150.0
    assert [h.t_s for h in ugv.holds] == [800.0]


def test_from_t_in_flight_cuts_the_leg_without_a_take_off(
    hand_plan: Plan, fleet: FleetConfig
) -> None:
    """At 150 s uav1 hovers: the leg resumes with the remaining 50 s of hover, no TAKEOFF."""
    m = plan_to_missions(hand_plan, fleet, frame_of(fleet), from_t=150.0)
    leg = m["uav1"][0]
    assert leg.airborne and leg.depart_after_s == 150.0 and leg.takes_off_from is None
    assert commands(leg.items)[0] == MAV_CMD_NAV_LOITER_TIME
    assert leg.items[0].p1 == 50.0


# A real plan: properties ------------------------------------------------------------


def test_every_uav_leg_takes_off_and_ends_landing_or_holding_over_a_ugv(
    real: dict[str, VehicleMissions], fleet: FleetConfig
) -> None:
    """A leg ends with NAV_LAND (depot, off-pad) or with WAYPOINT + LOITER_UNLIM (a UGV)."""
    ugvs = {v.id for v in fleet.ugvs}
    legs = [leg for v in fleet.uavs for leg in real[v.id]]
    assert legs
    for leg in legs:
        assert leg.items[0].command == MAV_CMD_NAV_TAKEOFF
        if leg.lands_on in ugvs:
            assert commands(leg.items)[-2:] == [MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_UNLIM]
            assert MAV_CMD_NAV_LAND not in commands(leg.items)
            assert leg.rendezvous is not None and leg.rendezvous.ugv == leg.lands_on
        else:
            assert leg.items[-1].command == MAV_CMD_NAV_LAND
            assert commands(leg.items).count(MAV_CMD_NAV_LAND) == 1


def test_depot_landings_are_at_the_depot(
    real: dict[str, VehicleMissions], fleet: FleetConfig
) -> None:
    """NAV_LAND on a depot uses the depot's own coordinates."""
    frame = frame_of(fleet)
    depots = {d.id: (d.x, d.y) for d in fleet.depots}
    landings = [leg for v in fleet.uavs for leg in real[v.id] if leg.lands_on in depots]
    assert landings
    for leg in landings:
        assert math.dist(local(frame, leg.items[-1]), depots[str(leg.lands_on)]) < 0.05


def test_each_ugv_rendezvous_is_a_hold_at_the_same_place_and_time(
    real: dict[str, VehicleMissions], fleet: FleetConfig
) -> None:
    """Every UAV landing on / take-off from a UGV has a UGV hold where the UAV hovers."""
    frame = frame_of(fleet)
    for v in fleet.uavs:
        for leg in real[v.id]:
            for rdv, role in ((leg.rendezvous, "landing"), (leg.takeoff, "departing")):
                if rdv is None:
                    continue
                ugv = real[rdv.ugv]
                hold = next(h for h in ugv.holds if abs(h.t_s - rdv.t_s) <= 1.0)
                assert v.id in getattr(hold, role)
                loiter = ugv[0].items[hold.seq]
                assert loiter.command == MAV_CMD_NAV_LOITER_UNLIM
                assert math.dist(local(frame, loiter), (rdv.x, rdv.y)) < 0.05


def test_speeds_are_ground_speeds_within_the_vehicle_max(
    real: dict[str, VehicleMissions], fleet: FleetConfig
) -> None:
    """DO_CHANGE_SPEED: p1 = 1 (ground speed), 0 < p2 <= max speed, throttle unchanged."""
    for vid, vm in real.items():
        vmax = fleet.vehicle(vid).max_speed_mps
        for leg in vm:
            for i in leg.items:
                if i.command == MAV_CMD_DO_CHANGE_SPEED:
                    assert i.p1 == 1.0 and 0.0 < i.p2 <= vmax and i.p3 == -1.0


def test_uav_altitudes_are_the_cruise_altitude(
    real: dict[str, VehicleMissions], fleet: FleetConfig
) -> None:
    """Navigation items fly at the UAV's cruise altitude relative to home, each UAV in its own
    layer 10 m above the one before (30 m, 40 m); NAV_LAND has alt 0."""
    assert [fleet.cruise_alt_m(v) for v in fleet.uavs] == [30.0, 40.0]
    for v in fleet.uavs:
        for leg in real[v.id]:
            for i in leg.items:
                if i.command in NAV:
                    alt = fleet.cruise_alt_m(v)
                    assert (i.frame, i.alt) == (MAV_FRAME_GLOBAL_RELATIVE_ALT, alt)
                elif i.command == MAV_CMD_NAV_LAND:
                    assert i.alt == 0.0


def test_departures_follow_the_plan_and_its_energies(
    real_plan: Plan, real: dict[str, VehicleMissions], fleet: FleetConfig
) -> None:
    """Legs depart in time order; depart_energy_j is the re-simulated energy then."""
    sim = simulate(real_plan, PlanningModel.from_fleet(fleet, World.from_fleet(fleet)))
    for v in fleet.uavs:
        times = [leg.depart_after_s for leg in real[v.id]]
        assert times == sorted(times)
        for leg in real[v.id]:
            assert leg.depart_energy_j == pytest.approx(sim.energy_at(v.id, leg.depart_after_s))


def test_ugv_waypoints_follow_every_planned_road_vertex(
    real_plan: Plan, real: dict[str, VehicleMissions], fleet: FleetConfig
) -> None:
    """Each UGV breakpoint after t = 0 is a waypoint, in order; every waypoint is on the road."""
    frame, world = frame_of(fleet), World.from_fleet(fleet)
    for v in fleet.ugvs:
        wps = [local(frame, i) for i in real[v.id][0].items if i.command == MAV_CMD_NAV_WAYPOINT]
        for p in wps:
            assert world.roads.distance_to_road(*p) <= fleet.rules.road_tolerance_m
        k = 0
        for b in real_plan.vehicle(v.id).timeline[1:]:
            while k < len(wps) and math.dist(wps[k], (b.x, b.y)) > 0.05:
                k += 1
            assert k < len(wps), f"breakpoint at t={b.t} is not a waypoint"


def test_missions_are_deterministic_and_changes_are_per_vehicle(
    real_plan: Plan, real: dict[str, VehicleMissions], fleet: FleetConfig
) -> None:
    """Re-deriving gives no change; moving one UAV's waypoint changes only that UAV."""
    frame = frame_of(fleet)
    assert missions_changed(real, plan_to_missions(real_plan, fleet, frame)) == set()
    uav = fleet.uavs[0].id
    vp = real_plan.vehicle(uav)
    k = next(i for i, b in enumerate(vp.timeline) if i and vp.timeline[i - 1].mode == "move")
    moved = list(vp.timeline)
    moved[k] = replace(moved[k], x=moved[k].x + 20.0)
    vehicles = tuple(replace(v, timeline=tuple(moved)) if v.id == uav else v
                     for v in real_plan.vehicles)  # fmt: skip
    changed = plan_to_missions(replace(real_plan, vehicles=vehicles), fleet, frame)
    assert missions_changed(real, changed) == {uav}
    assert missions_changed(real, {k: v for k, v in real.items() if k != uav}) == {uav}


def test_mission_digest_is_stable() -> None:
    """The digest depends on the items only, and is the same in every process."""
    items = (
        MissionItem(MAV_CMD_NAV_TAKEOFF, 3, 0, 0, 0, 0, 39.5, -76.7, 30.0),
        MissionItem(MAV_CMD_NAV_LAND, 3, 0, 0, 0, 0, 39.51, -76.7, 0.0),
    )
    as_floats = tuple(replace(i, p1=0.0, alt=float(i.alt)) for i in items)
    assert mission_digest(items) == mission_digest(as_floats)
    assert mission_digest(items) != mission_digest(items[::-1])
    assert mission_digest(items) == "3f6a48fa326c109a"


def test_missions_module_does_not_import_pymavlink() -> None:
    """Mission items are plain data: the MAVLink layer alone depends on pymavlink."""
    code = "import sys, gcs_bridge.missions.legs; print('pymavlink' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_mission_ids_are_mavlink_common_ids() -> None:
    """The pymavlink-free ids of `gcs_bridge.missions.items` are MAVLink common's own."""
    from pymavlink.dialects.v20 import common

    from gcs_bridge.missions import items

    names = [n for n in items.__all__ if n.startswith(("MAV_CMD_", "MAV_FRAME_"))]
    assert names and {n: getattr(items, n) for n in names} == {n: getattr(common, n) for n in names}
