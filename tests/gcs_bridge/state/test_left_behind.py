"""`rules.ugv_carries_uavs: false`: a UAV whose UGV drove beyond the dock radius is off it."""

from __future__ import annotations

import pytest

from gcs_bridge.state.telemetry import FleetTelemetry
from gcs_bridge.state.waiting import Waiter
from planner.model.problem import PlanningModel
from tests.gcs_bridge.helpers import tel
from vehicle_models.fleet import FleetConfig


def _telemetry(fleet: FleetConfig, carries: bool) -> FleetTelemetry:
    rules = fleet.rules.model_copy(update={"ugv_carries_uavs": carries})
    model = PlanningModel.from_fleet(fleet.model_copy(update={"rules": rules}))
    telemetry = FleetTelemetry(model, Waiter(1.0))
    for vid, snap in {
        "uav1": tel("uav1", 5010.0, 10000.0),
        "uav2": tel("uav2", 7000.0, 9000.0, air=True),
        "ugv1": tel("ugv1", 5000.0, 10000.0),
    }.items():
        telemetry.update(vid, snap)
    assert telemetry.settle("uav1").host == "ugv1"  # touched down on the UGV
    return telemetry


@pytest.mark.parametrize(("ugv_x", "host"), [(5025.0, "ugv1"), (5050.0, None)])
def test_a_uav_is_off_its_ugv_once_the_ugv_is_beyond_the_dock_radius(
    mavlink_fleet: FleetConfig, ugv_x: float, host: str | None
) -> None:
    """Under the rule the UAV stays where it landed: 15 m from the UGV it is still on it, 40 m
    away it stands on the ground off-pad (host None), and the state says so."""
    telemetry = _telemetry(mavlink_fleet, carries=False)
    telemetry.update("ugv1", tel("ugv1", ugv_x, 10000.0))
    place = telemetry.placement("uav1")
    assert (place.airborne, place.host) == (False, host)
    assert place.host_kind == ("ugv" if host else None)
    x = telemetry.system_state()
    uav1 = x.vehicle("uav1")
    assert uav1.host == host and x.vehicle("ugv1").docked == (1 if host else 0)
    if host is None:
        assert (uav1.x, uav1.y) == (5010.0, 10000.0)  # where it landed, not where the UGV is


def test_by_default_the_host_decided_at_touchdown_stays(mavlink_fleet: FleetConfig) -> None:
    """Without the rule the UGV carries the UAV: its host stays the UGV wherever the UGV goes."""
    telemetry = _telemetry(mavlink_fleet, carries=True)
    telemetry.update("ugv1", tel("ugv1", 5050.0, 10000.0))
    assert telemetry.placement("uav1").host == "ugv1"
