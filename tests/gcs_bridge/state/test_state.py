"""Telemetry -> the planner's state: placements, the mission clock, sites, pad windows."""

from __future__ import annotations

from dataclasses import replace

import pytest

from gcs_bridge.mavlink import Telemetry
from gcs_bridge.state.clock import MissionClock
from gcs_bridge.state.placement import place_of
from gcs_bridge.state.sites import SiteTracker
from gcs_bridge.state.telemetry import FleetTelemetry
from gcs_bridge.state.waiting import Waiter
from planner.model.plan import TaskSitePoint
from planner.model.problem import PlanningModel
from tests.gcs_bridge.helpers import tel
from vehicle_models.fleet import FleetConfig


@pytest.mark.parametrize("uav_xy", [(1010.2, 13400.1), (1010.01, 13400.0), (1009.6, 13400.0)])
def test_uav_on_a_depot_where_a_ugv_stands_is_on_the_depot(mavlink_fleet: FleetConfig, uav_xy):
    """A UAV standing on depot B next to the UGV is on B's pad (the mock seats it there at the
    start), even when rounding puts it a centimetre nearer the UGV."""
    latest = {"uav1": tel("uav1", *uav_xy), "ugv1": tel("ugv1", 1010.01, 13400.0)}
    place = place_of(PlanningModel.from_fleet(mavlink_fleet), latest["uav1"], latest)
    assert (place.airborne, place.host, place.host_kind) == (False, "B", "depot")
    landed_on_ugv = place_of(
        PlanningModel.from_fleet(mavlink_fleet), latest["uav1"], latest, prefer="ugv1"
    )
    assert landed_on_ugv.host == "ugv1"


@pytest.mark.parametrize(("dist", "host"), [(29.0, "ugv1"), (31.0, None)])
def test_ugv_host_within_the_dock_radius(mavlink_fleet: FleetConfig, dist: float, host):
    """Off the depots, a UAV on the ground is on the UGV only within the dock radius (30 m)."""
    latest = {"uav1": tel("uav1", 5000.0 + dist, 10000.0), "ugv1": tel("ugv1", 5000.0, 10000.0)}
    assert place_of(PlanningModel.from_fleet(mavlink_fleet), latest["uav1"], latest).host == host


def test_system_state_puts_a_docked_uav_on_its_ugv(mavlink_fleet: FleetConfig):
    """x: a UAV on the UGV stands at the UGV's position; the UGV's flag counts it (Table I)."""
    latest = {
        "uav1": tel("uav1", 5010.0, 10000.0),
        "uav2": tel("uav2", 7000.0, 9000.0, air=True),
        "ugv1": tel("ugv1", 5000.0, 10000.0),
    }
    telemetry = FleetTelemetry(PlanningModel.from_fleet(mavlink_fleet), Waiter(1.0))
    for vid, snap in latest.items():
        telemetry.update(vid, snap)
    x = telemetry.system_state()
    uav1, uav2, ugv = x.vehicle("uav1"), x.vehicle("uav2"), x.vehicle("ugv1")
    assert (uav1.x, uav1.y, uav1.host, uav1.airborne) == (5000.0, 10000.0, "ugv1", False)
    assert uav2.airborne and uav2.host is None
    assert ugv.docked == 1 and x.t == 0.0


def test_mission_clock_is_each_vehicles_own_clock_from_the_start():
    """Mission time is a vehicle's time_boot_s minus its own clock at the start."""
    clock = MissionClock()
    start = {"a": tel("a", 0, 0, t=100.0), "b": tel("b", 0, 0, t=7.0)}
    clock.start(start)
    later = {"a": tel("a", 0, 0, t=160.0), "b": tel("b", 0, 0, t=70.0)}
    assert clock.of(later["a"]) == 60.0 and clock.of(later["b"]) == 63.0
    assert clock.now(later) == 63.0


def test_sites_are_visited_within_the_radius_once():
    """A site counts as visited the first time a position comes within 50 m, by that vehicle."""
    tracker = SiteTracker([TaskSitePoint("s1", 0.0, 0.0), TaskSitePoint("s2", 500.0, 0.0)], 50.0)
    assert tracker.update("uav1", 1.0, 50.5, 0.0) == []
    assert tracker.update("uav1", 2.0, 49.9, 0.0) == ["s1"]
    assert tracker.update("uav2", 3.0, 0.0, 0.0) == []
    assert tracker.visited["s1"] == (2.0, "uav1") and not tracker.done
    assert [s.id for s in tracker.left()] == ["s2"]


SEATING = [
    # (UGV position, UGV velocity, where uav1 touches down)
    ((5000.0, 10000.0), 0.0, (5029.0, 10000.0)),  # within the dock radius: on the UGV
    ((5000.0, 10000.0), 0.0, (5031.0, 10000.0)),  # beyond it: off-pad
    ((5000.0, 10000.0), 4.0, (5020.0, 10000.0)),  # a UGV driving by takes it on board too
    ((1030.0, 13400.0), 0.0, (1022.0, 13400.0)),  # depot B 12 m away, the UGV 8 m: the UGV
    ((1030.0, 13400.0), 0.0, (1012.0, 13400.0)),  # depot B 2 m away, the UGV 18 m: the depot
    ((1010.0, 13400.0), 0.0, (1010.0, 13400.0)),  # UGV parked on the depot: the depot's pad
]


@pytest.mark.parametrize("rules", ["paper", "strict", "no depot charges"])
@pytest.mark.parametrize(("ugv_xy", "ugv_v", "spot"), SEATING)
def test_placement_agrees_with_where_the_mock_seats_a_landing_uav(
    mavlink_fleet: FleetConfig, rules: str, ugv_xy, ugv_v: float, spot
):
    """place_of decides the host the mock's world gives a UAV at touch-down (nearest, depot on a
    tie, no UGV faster than the docking speed limit; a depot that does not charge has pads)."""
    from sitl_mock import World

    fleet = mavlink_fleet
    if rules == "strict":
        strict = fleet.rules.model_copy(update={"ugv_max_speed_docking_mps": 1.0})
        fleet = fleet.model_copy(update={"rules": strict})
    if rules == "no depot charges":
        depots = [d.model_copy(update={"charges_uavs": False}) for d in fleet.depots]
        fleet = fleet.model_copy(update={"depots": depots})
    world = World(fleet)
    uav, ugv = world.vehicles["uav1"], world.vehicles["ugv1"]
    world.takeoff("uav1", 5.0)
    world.step(5.0)
    uav.x, uav.y = spot
    ugv.x, ugv.y = ugv_xy
    if ugv_v:
        world.goto("ugv1", ugv_xy[0] + 1000.0, ugv_xy[1], 0.0, ugv_v)
    world.land("uav1")
    while not uav.on_ground:
        ugv.x, ugv.y = ugv_xy  # hold the UGV where the case puts it, at its speed
        world.step(0.05)
    seated = uav.docked_on or (uav.site.split(":", 1)[1] if uav.site else None)
    latest = {
        "uav1": tel("uav1", *spot),
        "ugv1": replace(tel("ugv1", *ugv_xy), ground_speed_mps=ugv_v),
    }
    assert place_of(PlanningModel.from_fleet(fleet), latest["uav1"], latest).host == seated


def test_start_placement_agrees_with_the_mock_through_telemetry_rounding(
    mavlink_fleet: FleetConfig,
):
    """At the start every UAV is on depot B's pad in the mock; the bridge, reading positions
    rounded to 1e-7 degree (GLOBAL_POSITION_INT), puts it there too, not on the UGV beside it."""
    from sitl_mock import World
    from vehicle_models.geo import LocalFrame

    world = World(mavlink_fleet)
    frame = LocalFrame(mavlink_fleet.origin.lat, mavlink_fleet.origin.lon, 0.0)

    def seen(vid: str) -> Telemetry:
        v = world.vehicles[vid]
        lat, lon, _ = frame.to_geodetic(v.x, v.y)
        x, y, _ = frame.to_local(round(lat, 7), round(lon, 7))
        return tel(vid, x, y)

    latest = {v.id: seen(v.id) for v in mavlink_fleet.vehicles}
    for v in mavlink_fleet.uavs:
        assert world.vehicles[v.id].site == "depot:B"
        assert place_of(PlanningModel.from_fleet(mavlink_fleet), latest[v.id], latest).host == "B"


def test_a_landing_under_way_holds_the_replan_until_its_window_ends(mavlink_fleet: FleetConfig):
    """Ground rules with a 30-s landing: from a touch-down at 10 s the window runs to 40 s."""
    from gcs_bridge.publishing.mqtt import NullPublisher
    from gcs_bridge.session import LiveState
    from planner.model.world import World
    from vehicle_models.geo import LocalFrame

    rules = mavlink_fleet.rules.model_copy(update={"landing_time_s": 30.0})
    fleet = mavlink_fleet.model_copy(update={"rules": rules})
    frame = LocalFrame(fleet.origin.lat, fleet.origin.lon, 0.0)
    hub = LiveState(fleet, World.from_fleet(fleet), frame, 1.0, NullPublisher())

    def at(t: float) -> None:
        hub.telemetry.latest = {v.id: tel(v.id, 1010.0, 13400.0, t=t) for v in fleet.vehicles}

    at(0.0)
    hub.telemetry.clock.start(hub.telemetry.latest)
    assert not hub.pads.landing_under_way()
    at(10.0)
    hub.pads.touched_down("uav1")
    at(39.0)
    assert hub.pads.landing_under_way()
    at(40.5)
    assert not hub.pads.landing_under_way()
