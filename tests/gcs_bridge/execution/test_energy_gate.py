"""The in-flight energy forecast: the distance left, at the speed it will make and the power
measured."""

from __future__ import annotations

from dataclasses import replace

import pytest

from gcs_bridge.execution.energy_gate import EnergyGate, commanded_speed
from gcs_bridge.missions.items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MissionItem,
)
from gcs_bridge.state.energy import EnergyWatch
from planner.model.problem import PlanningModel
from tests.gcs_bridge.helpers import tel
from tests.paths import CONFIGS
from vehicle_models.fleet import load_fleet
from vehicle_models.geo import LocalFrame

FLEET = load_fleet(CONFIGS / "fleet.yaml")
MODEL = PlanningModel.from_fleet(FLEET)
FRAME = LocalFrame(FLEET.origin.lat, FLEET.origin.lon, FLEET.origin.alt)
B = (1010.0, 13400.0)


def item(command: int, xy: tuple[float, float] = (0.0, 0.0), p2: float = 0.0) -> MissionItem:
    lat, lon, _ = FRAME.to_geodetic(*xy)
    return MissionItem(command, 3, 0.0, p2, 0.0, 0.0, lat, lon, 30.0)


LEG = (
    item(MAV_CMD_NAV_TAKEOFF, B),
    item(MAV_CMD_DO_CHANGE_SPEED, p2=16.0),
    item(MAV_CMD_NAV_WAYPOINT, (1010.0, 16400.0)),  # 3 km north
    item(MAV_CMD_NAV_LAND, (4010.0, 16400.0)),  # then 3 km east
)


def gate(watch: EnergyWatch | None = None, reserve_j: float = 0.0) -> EnergyGate:
    return EnergyGate("uav1", MODEL, watch or EnergyWatch(MODEL), FRAME, reserve_j)


def test_the_forecast_flies_the_waypoints_left_at_the_commanded_speed() -> None:
    """From the first waypoint's start, 6 km remain; at 16 m/s and the model's power that
    costs Pe_a(16) * 375 s, and the landing costs the rules' landing energy."""
    snap = replace(tel("uav1", *B, air=True), ground_speed_mps=16.0, mission_current=2)
    f = gate().forecast(snap, 200_000.0, LEG)
    assert f is not None and f.distance_m == pytest.approx(6000.0, rel=1e-3)
    spec = MODEL.uav("uav1").spec
    cost = spec.power.power_w(16.0) * 6000.0 / 16.0 + MODEL.rules.landing_energy_j
    assert f.arrival_j == pytest.approx(200_000.0 - cost, rel=1e-3)


def test_a_slower_vehicle_and_a_measured_factor_cost_more() -> None:
    """Told 16 m/s, flying 10 m/s at 1.85 times the model's power (a stock SITL quad) for
    two minutes: the forecast flies the rest at 10 m/s and that power, and leaves less."""
    watch = EnergyWatch(MODEL)
    watch.commanded("uav1", 16.0)
    power = 1.85 * MODEL.uav("uav1").spec.power.power_w(10.0)
    e = 250_000.0
    for t in range(120):
        watch.observe("uav1", float(t), 10.0, True, e)
        e -= power
    snap = replace(tel("uav1", *B, air=True), ground_speed_mps=10.0, mission_current=2)
    measured, modelled = (
        gate(watch).forecast(snap, 200_000.0, LEG),
        gate().forecast(snap, 200_000.0, LEG),
    )
    assert measured is not None and modelled is not None
    assert measured.speed_mps == pytest.approx(10.0, rel=0.01) and modelled.speed_mps == 16.0
    assert measured.arrival_j < modelled.arrival_j


def test_a_copter_still_speeding_up_is_forecast_at_its_commanded_speed() -> None:
    """Just after a take-off a copter makes 1.2 m/s for a few seconds: the forecast is not the
    6 km flown at 1.2 m/s (an hour and a half of power) but at the 16 m/s it was told."""
    slow = replace(tel("uav1", *B, air=True), ground_speed_mps=1.2, mission_current=2)
    fast = replace(slow, ground_speed_mps=16.0)
    assert gate().forecast(slow, 200_000.0, LEG) == gate().forecast(fast, 200_000.0, LEG)


def test_short_is_below_the_reserve_and_the_nearest_reachable_pad_is_chosen() -> None:
    """Below the reserve the gate says short; the pad to divert to is the nearest charging
    depot the UAV still reaches above 0 J (B here, 3 km away), none if none is."""
    snap = replace(tel("uav1", 1010.0, 16400.0, air=True), ground_speed_mps=16.0, mission_current=3)
    g = gate(reserve_j=50_000.0)
    assert g.short(g.forecast(snap, 40_000.0, LEG))
    assert not g.short(g.forecast(snap, 200_000.0, LEG))
    pad = g.nearest_pad(snap, 200_000.0)
    assert pad is not None and pad.id == "B"
    assert g.nearest_pad(snap, 1_000.0) is None


def test_commanded_speed_is_the_last_change_before_the_current_item() -> None:
    assert commanded_speed(LEG, 0) is None
    assert commanded_speed(LEG, 2) == 16.0
    assert commanded_speed(LEG, None) is None
