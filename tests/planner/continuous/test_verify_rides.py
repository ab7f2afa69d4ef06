"""`rules.ugv_carries_uavs: false`: a UGV stands still while a UAV is docked on it (`ride`)."""

from __future__ import annotations

from dataclasses import replace

import pytest

from planner.continuous.implementation import simulate
from planner.continuous.verify import VerificationReport, ViolationKind, verify
from planner.model.plan import VehiclePlan
from planner.model.problem import PlanningModel
from planner.model.world import World
from tests.planner.continuous.test_verify import (
    CORNER,
    NORTH,
    D,
    base_vehicles,
    bp,
    plan_of,
    tiny_fleet,
    vp,
)

K = ViolationKind


def _verify(vehicles: dict[str, VehiclePlan], *, carries: bool) -> VerificationReport:
    fleet = tiny_fleet(ugv_carries_uavs=carries)
    world = World.from_fleet(fleet)
    model = PlanningModel.from_fleet(fleet, world)
    draft = plan_of(vehicles, world)
    sim = simulate(draft, model)
    plan = replace(draft, coverage_time_s=sim.coverage_time_s, mission_time_s=sim.mission_time_s)
    return verify(plan, model)


def _parked_dock() -> dict[str, VehiclePlan]:
    """ugv1 waits at D while uav1 takes off from it, then drives to the corner, where uav1
    lands on it after it has parked."""
    return {
        **base_vehicles(),
        "ugv1": vp(
            "ugv1",
            bp(0, D, "wait"),
            bp(100, D, "move"),
            bp(350, CORNER, "wait"),
            bp(400, CORNER, "end"),
        ),
        "uav1": vp(
            "uav1",
            bp(0, D, "dock", "ugv1"),
            bp(100, D, "move"),
            bp(200, NORTH, "move"),
            bp(350, CORNER, "dock", "ugv1"),
            bp(400, CORNER, "end"),
            energy=150_000.0,
        ),
    }


def test_ride_fails_under_the_rule_and_passes_without_it() -> None:
    """The base plan carries uav1 on ugv1 from D to the corner: a `ride` only under the rule."""
    assert _verify(base_vehicles(), carries=True).ok
    report = _verify(base_vehicles(), carries=False)
    assert report.kinds() == {K.RIDE}
    (v,) = report.violations
    assert v.vehicle == "uav1" and v.t == 0.0
    assert "1000.0 m" in v.message


def test_dock_on_a_parked_ugv_passes() -> None:
    """Taking off from a UGV before it drives on, and landing on it once it has parked, pass."""
    report = _verify(_parked_dock(), carries=False)
    assert report.ok, [str(v) for v in report.violations]


def test_ugv_leaving_before_the_take_off_is_a_ride() -> None:
    """The UGV drives off 5 s before the UAV docked on it takes off: a ride, from then."""
    plan = _parked_dock()
    ugv = plan["ugv1"]
    early = replace(
        ugv, timeline=(ugv.timeline[0], replace(ugv.timeline[1], t=95.0), *ugv.timeline[2:])
    )
    report = _verify({**plan, "ugv1": early}, carries=False)
    assert report.kinds() == {K.RIDE}
    assert report.violations[0].t == 95.0


def test_rest_after_the_end_keeps_the_ugv_parked() -> None:
    """A UAV whose timeline ends docked on a UGV rests on it: the UGV driving on is a ride."""
    plan = _parked_dock()
    uav1 = plan["uav1"]
    ends_early = replace(
        uav1,
        timeline=(
            *uav1.timeline[:3],
            bp(300, (1100, 300), "dock", "ugv1"),
            bp(320, (1100, 300), "end"),
        ),
    )
    ugv = vp(
        "ugv1",
        bp(0, D, "wait"),
        bp(100, D, "move"),
        bp(300, (1100, 300), "wait"),
        bp(330, (1100, 300), "move"),
        bp(400, CORNER, "end"),
    )
    report = _verify({**plan, "uav1": ends_early, "ugv1": ugv}, carries=False)
    assert K.RIDE in report.kinds()
    (ride,) = [v for v in report.violations if v.kind is K.RIDE]
    assert ride.t == 330.0
    assert K.RIDE not in _verify({**plan, "uav1": ends_early, "ugv1": ugv}, carries=True).kinds()


@pytest.mark.parametrize(("creep_m", "ok"), [(0.5, True), (5.0, True), (12.0, False)])
def test_a_ugv_holding_its_place_is_parked(creep_m: float, ok: bool) -> None:
    """A UGV settling 5 m under a docked UAV (a rover holding a loiter point) is parked; 12 m
    is a ride (the tolerance is RIDE_TOL_M, 10 m)."""
    plan = _parked_dock()
    ugv = plan["ugv1"]
    creeping = replace(
        ugv,
        timeline=(
            bp(0, D, "move"),
            bp(50, (D[0] + creep_m, D[1]), "wait"),
            bp(100, (D[0] + creep_m, D[1]), "move"),
            *ugv.timeline[2:],
        ),
    )
    report = _verify({**plan, "ugv1": creeping}, carries=False)
    assert (K.RIDE not in report.kinds()) is ok
