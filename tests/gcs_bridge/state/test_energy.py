"""EnergyWatch: each vehicle's power factor and reachable speed, measured in flight."""

from __future__ import annotations

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from gcs_bridge.state.energy import DEADBAND, FACTOR_BOUNDS, MIN_FLIGHT_S, EnergyWatch
from planner.model.problem import PlanningModel
from tests.paths import CONFIGS
from vehicle_models.fleet import load_fleet

MODEL = PlanningModel.from_fleet(load_fleet(CONFIGS / "fleet.yaml"))


def fly(
    watch: EnergyWatch, vid: str, seconds: float, speed: float, factor: float, *, start: float = 0.0
) -> float:
    """1-Hz battery reports of a vehicle drawing `factor` times the model at `speed`."""
    power = factor * MODEL.agent(vid).spec.power.power_w(speed)
    energy = 250_000.0
    t = start
    watch.observe(vid, t, speed, True, energy)
    while t < start + seconds:
        t += 1.0
        energy -= power
        watch.observe(vid, t - 0.5, speed, True)  # a snapshot between battery reports
        watch.observe(vid, t, speed, True, energy)
    return energy


@settings(max_examples=30, deadline=None)
@given(
    factor=st.floats(min_value=0.3, max_value=3.5),
    speed=st.floats(min_value=3.0, max_value=16.0),
)
def test_the_power_factor_is_measured_energy_over_the_model(factor: float, speed: float) -> None:
    """After enough flight the factor is the measured ratio (within the bounds), and the
    corrected model's power curve is the model's times it."""
    watch = EnergyWatch(MODEL)
    fly(watch, "uav1", MIN_FLIGHT_S + 10.0, speed, factor)
    c = watch.correction("uav1")
    want = min(FACTOR_BOUNDS[1], max(FACTOR_BOUNDS[0], factor))
    # The measured ratio is a float sum: at the deadband's edge either answer is right.
    assume(abs(abs(want - 1.0) - DEADBAND) > 1e-6)
    if abs(want - 1.0) <= DEADBAND:
        assert c is None  # within the model's own accuracy: the model stays
        return
    assert c is not None and c.power_factor == pytest.approx(want, rel=1e-6)
    corrected = watch.corrected(MODEL).uav("uav1").spec.power.power_w(speed)
    assert corrected == pytest.approx(want * MODEL.uav("uav1").spec.power.power_w(speed))


def test_no_correction_before_enough_flight_nor_from_hover() -> None:
    """Less than MIN_FLIGHT_S of moving flight, or hovering, corrects nothing."""
    watch = EnergyWatch(MODEL)
    fly(watch, "uav1", MIN_FLIGHT_S / 2, 16.0, 1.85)
    fly(watch, "uav2", 3 * MIN_FLIGHT_S, 0.2, 1.85)
    assert watch.correction("uav1") is None and watch.correction("uav2") is None
    assert watch.corrected(MODEL) is MODEL


def test_a_vehicle_slower_than_commanded_gets_its_reachable_speed() -> None:
    """Commanded 16 m/s, a stock quad flies 10: the corrected model's top speed is 10."""
    watch = EnergyWatch(MODEL)
    watch.commanded("uav1", 16.0)
    fly(watch, "uav1", 2 * MIN_FLIGHT_S, 10.0, 1.85)
    c = watch.correction("uav1")
    assert c is not None and c.max_speed_mps == pytest.approx(10.0)
    spec = watch.corrected(MODEL).uav("uav1").spec
    assert spec.max_speed_mps == pytest.approx(10.0)
    assert watch.corrected(MODEL).uav("uav2").spec == MODEL.uav("uav2").spec


def test_a_lost_link_gap_is_not_paired() -> None:
    """Two battery reports minutes apart (a link cut) measure nothing between them."""
    watch = EnergyWatch(MODEL)
    watch.observe("uav1", 0.0, 16.0, True, 250_000.0)
    watch.observe("uav1", 1.0, 16.0, True)
    watch.observe("uav1", 600.0, 16.0, True, 100_000.0)
    assert watch.power_factor("uav1") == 1.0 and watch.correction("uav1") is None


def test_forecasts_never_count_on_a_thriftier_airframe() -> None:
    """The in-flight forecast uses the measured factor, but never below 1."""
    watch = EnergyWatch(MODEL)
    fly(watch, "uav1", 30.0, 16.0, 0.5)
    fly(watch, "uav2", 30.0, 16.0, 2.0)
    assert watch.power_factor("uav1") == 1.0
    assert watch.power_factor("uav2") == pytest.approx(2.0)


def test_slow_stretches_of_a_vehicle_that_reaches_its_speed_cap_nothing() -> None:
    """Told 16 m/s, a copter flies 15 m/s for two minutes of speeding up and turning and
    16 m/s the rest of the time (ArduCopter SITL's paper frame): its top speed stays 16."""
    watch = EnergyWatch(MODEL)
    watch.commanded("uav1", 16.0)
    fly(watch, "uav1", 120.0, 15.0, 1.0)
    fly(watch, "uav1", 300.0, 16.0, 1.0, start=200.0)
    assert watch.correction("uav1") is None
