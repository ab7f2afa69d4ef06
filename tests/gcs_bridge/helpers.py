"""Shared helpers of the bridge tests: hand-made plans and telemetry snapshots."""

from __future__ import annotations

import dataclasses

from gcs_bridge.mavlink import BatteryState, LandedState, Telemetry
from planner.continuous.implementation import simulate
from planner.continuous.verify import verify
from planner.model.plan import Breakpoint, Plan, TaskSitePoint, VehiclePlan
from planner.model.problem import PlanningModel
from planner.model.world import World
from vehicle_models.fleet import FleetConfig

B = (1010.0, 13400.0)  # depot B, where everyone starts
P = (1360.0, 12250.0)  # a point on road B, 1.2 km from the depot


def rendezvous_plan(fleet: FleetConfig) -> Plan:
    """uav1 leaves B at t=100, waits over P for the UGV, docks on it at 300; released at 600."""
    return two_vehicle_plan(
        fleet,
        (Breakpoint(0, *B, "move"), Breakpoint(300, *P, "wait"), Breakpoint(600, *P, "end")),
        (
            Breakpoint(0, *B, "dock", host="B"),
            Breakpoint(100, *B, "move"),
            Breakpoint(250, *P, "hover"),
            Breakpoint(300, *P, "dock", host="ugv1"),
            Breakpoint(600, *P, "end", host="ugv1"),
        ),
    )


def transfer_plan(fleet: FleetConfig) -> Plan:
    """uav1 lands at P at 180 and waits there; the UGV parks at P at 300 and takes it on board."""
    return two_vehicle_plan(
        fleet,
        (
            Breakpoint(0, *B, "wait"),
            Breakpoint(30, *B, "move"),
            Breakpoint(300, *P, "wait"),
            Breakpoint(600, *P, "end"),
        ),
        (
            Breakpoint(0, *B, "dock", host="B"),
            Breakpoint(100, *B, "move"),
            Breakpoint(180, *P, "landed"),
            Breakpoint(300, *P, "dock", host="ugv1"),
            Breakpoint(600, *P, "end", host="ugv1"),
        ),
    )


def late_ugv_plan(fleet: FleetConfig) -> Plan:
    """uav1 meets the UGV at P at 180, but the UGV would need 6.7 m/s: it is 1.5 min late."""
    return two_vehicle_plan(
        fleet,
        (Breakpoint(0, *B, "move"), Breakpoint(180, *P, "wait"), Breakpoint(600, *P, "end")),
        (
            Breakpoint(0, *B, "dock", host="B"),
            Breakpoint(100, *B, "move"),
            Breakpoint(180, *P, "dock", host="ugv1"),
            Breakpoint(600, *P, "end", host="ugv1"),
        ),
        feasible=False,
    )


def two_vehicle_plan(
    fleet: FleetConfig,
    ugv_timeline: tuple[Breakpoint, ...],
    uav1_timeline: tuple[Breakpoint, ...],
    *,
    feasible: bool = True,
) -> Plan:
    """A plan for ugv1 and uav1 (uav2 stays on depot B), with its coverage time."""
    ugv = VehiclePlan("ugv1", "ugv", 25_010_000.0, ugv_timeline)
    uav1 = VehiclePlan("uav1", "uav", 287_700.0, uav1_timeline)
    uav2 = VehiclePlan(
        "uav2",
        "uav",
        287_700.0,
        (Breakpoint(0, *B, "dock", host="B"), Breakpoint(600, *B, "end", host="B")),
    )
    sites = (TaskSitePoint("P", *P),)
    vehicles = (uav1, uav2, ugv)
    plan = Plan("arl-corridor", fleet.origin.lat, fleet.origin.lon, sites, vehicles, 600.0, None)
    world = World.from_fleet(fleet)
    plan = dataclasses.replace(
        plan, coverage_time_s=simulate(plan, PlanningModel.from_fleet(fleet, world)).coverage_time_s
    )
    assert verify(plan, PlanningModel.from_fleet(fleet, world)).ok == feasible
    return plan


def tel(vid: str, x: float, y: float, *, air: bool = False, t: float = 10.0) -> Telemetry:
    """A snapshot at (x, y), on the ground or in the air, with 1 kJ and clock `t`."""
    return Telemetry(
        vid,
        time_boot_s=t,
        x=x,
        y=y,
        landed_state=LandedState.IN_AIR if air else LandedState.ON_GROUND,
        battery=BatteryState(energy_j=1000.0),
    )
