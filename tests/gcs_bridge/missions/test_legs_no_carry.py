"""Missions of a plan that honours `rules.ugv_carries_uavs: false`: the UGV leaves only after
the UAV docked on it has taken off."""

from __future__ import annotations

import math

from gcs_bridge.missions.items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_WAYPOINT,
)
from gcs_bridge.missions.legs import plan_to_missions
from planner.continuous.verify import verify
from planner.model.plan import Plan, VehiclePlan
from planner.model.problem import PlanningModel
from tests.gcs_bridge.missions.test_legs import P1, ROAD_B1, B, bp, commands, frame_of, local
from tests.paths import ROOT
from vehicle_models.fleet import FleetConfig, load_fleet


def _no_carry_fleet() -> FleetConfig:
    fleet = load_fleet(ROOT / "configs" / "fleet.yaml")
    rules = fleet.rules.model_copy(update={"ugv_carries_uavs": False})
    return fleet.model_copy(update={"rules": rules})


def _parked_plan() -> Plan:
    """ugv1 drives B -> P1 and parks 300-900 s; uav1 lands on it at 400 s, charges, takes off
    at 800 s and lands on B; ugv1 drives on to ROAD_B1 by 1200 s. uav2 stays on B."""
    hover = (2000.0, 13400.0)
    ugv = VehiclePlan(
        "ugv1",
        "ugv",
        25_010_000.0,
        (bp(0, B, "move"), bp(300, P1, "wait"), bp(900, P1, "move"), bp(1200, ROAD_B1, "end")),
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
            bp(800, P1, "move"),
            bp(900, B, "dock", "B"),
            bp(1200, B, "end", "B"),
        ),
    )
    uav2 = VehiclePlan("uav2", "uav", 287_700.0, (bp(0, B, "dock", "B"), bp(1200, B, "end", "B")))
    return Plan("arl-corridor", 39.5, -76.7, (), (ugv, uav1, uav2), 1200.0, 0.0)


def test_the_ugv_is_released_only_after_the_take_off() -> None:
    """The landing hold's release waits for the take-off's hold, at the same place: nothing
    between them moves the UGV, and its drive on comes after the UAV has taken off."""
    fleet = _no_carry_fleet()
    plan = _parked_plan()
    report = verify(plan, PlanningModel.from_fleet(fleet))
    assert report.ok, report.violations  # the plan honours the rule
    frame = frame_of(fleet)
    missions = plan_to_missions(plan, fleet, frame)
    ugv = missions["ugv1"]
    (leg,) = ugv.legs
    land, takeoff = ugv.holds
    assert (land.t_s, land.landing, land.release_after_s) == (400.0, ("uav1",), 800.0)
    assert (takeoff.t_s, takeoff.departing, takeoff.release_after_s) == (800.0, ("uav1",), 900.0)
    for hold in (land, takeoff):
        assert leg.items[hold.seq].command == MAV_CMD_NAV_LOITER_UNLIM
        assert math.dist((hold.x, hold.y), P1) < 1e-6
    between = leg.items[land.seq + 1 : takeoff.seq]
    assert MAV_CMD_DO_CHANGE_SPEED not in commands(between)
    assert all(math.dist(local(frame, i), P1) < 0.05 for i in between)
    after = [i for i in leg.items[takeoff.seq + 1 :] if i.command == MAV_CMD_NAV_WAYPOINT]
    assert math.dist(local(frame, after[-1]), ROAD_B1) < 0.05
    takes_off = missions["uav1"][1]
    assert (takes_off.takes_off_from, takes_off.depart_after_s) == ("ugv1", 800.0)
    assert takes_off.takeoff is not None and takes_off.takeoff.t_s == takeoff.t_s
