"""Whether a new plan fits the fleet now, and when an incumbent is stale."""

from __future__ import annotations

import pytest

from tests.gcs_bridge.helpers import tel
from vehicle_models.fleet import FleetConfig


@pytest.mark.parametrize(
    ("uav_late", "ugv_late", "lag_s", "missed"),
    [(True, False, 400.0, True), (True, False, 200.0, False), (True, True, 400.0, False),
     (False, False, 400.0, False)],
)  # fmt: skip
def test_a_late_uav_is_not_sent_to_a_rendezvous_the_ugv_has_passed(
    mavlink_fleet: FleetConfig, uav_late: bool, ugv_late: bool, lag_s: float, missed: bool
):
    """uav1 meets the UGV at plan time 300: adopting the plan 400 s in, with uav1 starting from
    plan time 0 and the UGV from the lag (which drops its hold), would strand uav1."""
    from gcs_bridge.missions.legs import plan_to_missions
    from gcs_bridge.replanning.adoption import Fit, missed_rendezvous
    from tests.gcs_bridge.helpers import rendezvous_plan
    from vehicle_models.geo import LocalFrame

    frame = LocalFrame(mavlink_fleet.origin.lat, mavlink_fleet.origin.lon, 0.0)
    missions = plan_to_missions(rendezvous_plan(mavlink_fleet), mavlink_fleet, frame)
    fits = {
        "uav1": Fit(True, from_plan_start=uav_late),
        "uav2": Fit(True),
        "ugv1": Fit(True, from_plan_start=ugv_late),
    }
    reason = missed_rendezvous(fits, missions, lag_s)
    assert (reason is not None) == missed
    if missed:
        assert reason is not None and reason.startswith("uav1 would meet ugv1 at plan time 300")


@pytest.mark.parametrize(
    ("uav2_host", "ugv_xy", "stale"),
    [("B", (1360.0, 12250.0), True), ("B", (1010.0, 13400.0), False),
     ("ugv1", (1360.0, 12250.0), False), (None, (1360.0, 12250.0), False)],
)  # fmt: skip
def test_an_incumbent_with_a_uav_on_a_ugv_it_is_not_on_is_stale(
    mavlink_fleet: FleetConfig, uav2_host: str | None, ugv_xy, stale: bool
):
    """The plan has uav2 ride ugv1 from depot B; uav2 still stands on B and the UGV is 1.2 km
    away: the plan cannot be flown any more. On the UGV, or with the UGV still at B, it can;
    off-pad (waiting for a late UGV) is left to the execution gates."""
    from gcs_bridge.publishing.mqtt import NullPublisher
    from gcs_bridge.replanning.adoption import stale_hosts
    from gcs_bridge.session import LiveState
    from planner.model.plan import Breakpoint, Plan, VehiclePlan
    from planner.model.world import World
    from vehicle_models.geo import LocalFrame

    b, p = (1010.0, 13400.0), (1360.0, 12250.0)
    ugv = VehiclePlan("ugv1", "ugv", 25e6, (Breakpoint(0, *b, "move"), Breakpoint(300, *p, "end")))
    on_b = (Breakpoint(0, *b, "dock", host="B"), Breakpoint(300, *b, "end", host="B"))
    riding = (Breakpoint(0, *b, "dock", host="ugv1"), Breakpoint(300, *p, "end", host="ugv1"))
    uav1 = VehiclePlan("uav1", "uav", 287_700.0, on_b)
    uav2 = VehiclePlan("uav2", "uav", 287_700.0, riding)
    plan = Plan("arl-corridor", 39.5, -76.7, (), (uav1, uav2, ugv), 300.0, None)
    frame = LocalFrame(mavlink_fleet.origin.lat, mavlink_fleet.origin.lon, 0.0)
    hub = LiveState(mavlink_fleet, World.from_fleet(mavlink_fleet), frame, 1.0, NullPublisher())
    uav2_xy = ugv_xy if uav2_host == "ugv1" else b
    hub.telemetry.latest = {
        "uav1": tel("uav1", *b),
        "uav2": tel("uav2", *uav2_xy),
        "ugv1": tel("ugv1", *ugv_xy),
    }
    hub.telemetry.hosts = {"uav1": "B", "uav2": uav2_host}
    reason = stale_hosts(hub, plan, 300.0)
    assert (reason is not None) == stale, reason


def test_an_incumbent_flying_a_uav_from_a_ugv_it_never_boarded_is_stale(
    mavlink_fleet: FleetConfig,
):
    """Past its planned take-off the plan has uav2 in the air, off the UGV it was to ride;
    uav2 still stands on depot B: the plan is stale all the same."""
    from gcs_bridge.publishing.mqtt import NullPublisher
    from gcs_bridge.replanning.adoption import stale_hosts
    from gcs_bridge.session import LiveState
    from planner.model.plan import Breakpoint, Plan, VehiclePlan
    from planner.model.world import World
    from vehicle_models.geo import LocalFrame

    b, p = (1010.0, 13400.0), (1360.0, 12250.0)
    ugv = VehiclePlan("ugv1", "ugv", 25e6, (Breakpoint(0, *b, "move"), Breakpoint(300, *p, "end")))
    on_b = (Breakpoint(0, *b, "dock", host="B"), Breakpoint(400, *b, "end", host="B"))
    rides_then_flies = (
        Breakpoint(0, *b, "dock", host="ugv1"),
        Breakpoint(300, *p, "move"),
        Breakpoint(400, *b, "end", host="B"),
    )
    uav1 = VehiclePlan("uav1", "uav", 287_700.0, on_b)
    uav2 = VehiclePlan("uav2", "uav", 287_700.0, rides_then_flies)
    plan = Plan("arl-corridor", 39.5, -76.7, (), (uav1, uav2, ugv), 400.0, None)
    frame = LocalFrame(mavlink_fleet.origin.lat, mavlink_fleet.origin.lon, 0.0)
    hub = LiveState(mavlink_fleet, World.from_fleet(mavlink_fleet), frame, 1.0, NullPublisher())
    hub.telemetry.latest = {
        "uav1": tel("uav1", *b),
        "uav2": tel("uav2", *b),
        "ugv1": tel("ugv1", *p),
    }
    hub.telemetry.hosts = {"uav1": "B", "uav2": "B"}
    assert stale_hosts(hub, plan, 350.0) is not None
    hub.telemetry.hosts["uav2"] = "ugv1"  # had it boarded, the late take-off is the gates' business
    hub.telemetry.latest["uav2"] = tel("uav2", *p)
    assert stale_hosts(hub, plan, 350.0) is None


def test_a_uav_the_plan_sends_off_at_once_fits_from_the_plan_start(mavlink_fleet: FleetConfig):
    """uav1 stands charged on depot B and the new plan has it take off at t = 0 (its timeline
    opens with the flight, no ground segment): adopted 60 s after the request it is still
    on B, where the plan starts it, so the plan fits from its start; before, its host at
    t = 0 read as none and every such plan was refused ("on the ground, not where planned")."""
    from gcs_bridge.publishing.mqtt import NullPublisher
    from gcs_bridge.replanning.adoption import fit
    from gcs_bridge.session import LiveState
    from planner.model.plan import Breakpoint, Plan, VehiclePlan
    from planner.model.world import World
    from vehicle_models.geo import LocalFrame

    b, p = (1010.0, 13400.0), (1360.0, 12250.0)
    ugv = VehiclePlan("ugv1", "ugv", 25e6, (Breakpoint(0, *b, "wait"), Breakpoint(300, *b, "end")))
    off = (
        Breakpoint(0, *b, "move"),
        Breakpoint(200, *p, "move"),
        Breakpoint(300, *b, "end", host="B"),
    )
    stays = (Breakpoint(0, *b, "dock", host="B"), Breakpoint(300, *b, "end", host="B"))
    uavs = (
        VehiclePlan("uav1", "uav", 287_700.0, off),
        VehiclePlan("uav2", "uav", 287_700.0, stays),
    )
    plan = Plan("arl-corridor", 39.5, -76.7, (), (*uavs, ugv), 300.0, None)
    frame = LocalFrame(mavlink_fleet.origin.lat, mavlink_fleet.origin.lon, 0.0)
    hub = LiveState(mavlink_fleet, World.from_fleet(mavlink_fleet), frame, 1.0, NullPublisher())
    hub.telemetry.latest = {v: tel(v, *b) for v in ("uav1", "uav2", "ugv1")}
    hub.telemetry.hosts = {"uav1": "B", "uav2": "B"}
    fits = fit(hub, plan, 60.0)
    assert fits["uav1"].ok and fits["uav1"].from_plan_start, fits["uav1"].reason
    assert fits["uav2"].ok and not fits["uav2"].from_plan_start
