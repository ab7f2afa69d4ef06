"""The bridge's own account of a UAV's charge on a pad (`charge_source: bridge`)."""

from __future__ import annotations

import pytest

from gcs_bridge.state.charge import ChargeLedger
from gcs_bridge.state.telemetry import FleetTelemetry
from gcs_bridge.state.waiting import Waiter
from planner.model.problem import PlanningModel
from tests.gcs_bridge.helpers import tel
from tests.paths import CONFIGS
from vehicle_models.fleet import FleetConfig, load_fleet


@pytest.fixture
def strict() -> FleetConfig:
    return load_fleet(CONFIGS / "arl-strict.yaml")  # landing windows; only depot B charges


def test_charging_follows_the_curve_after_the_landing_window(strict: FleetConfig) -> None:
    """On a charging depot the energy is the charge curve's exact integral, from the end of
    the ground rules' landing window on; nothing is gained before it."""
    model = PlanningModel.from_fleet(strict)
    ledger = ChargeLedger(model, frozenset({"uav1"}))
    window = model.rules.landing_time_s
    assert window > 0.0
    ledger.touched_down("uav1", "B", 100.0, 50_000.0)
    ledger.advance(100.0 + window, {})
    assert ledger.energy_j("uav1") == pytest.approx(50_000.0)
    ledger.advance(100.0 + window + 200.0, {})
    spec = model.uav("uav1").spec
    assert ledger.energy_j("uav1") == pytest.approx(spec.charged(50_000.0, 200.0))
    ledger.took_off("uav1")
    assert ledger.energy_j("uav1") is None


def test_no_charge_on_a_depot_without_chargers_or_for_a_vehicle_that_reports_it(
    strict: FleetConfig,
) -> None:
    """Depot A does not charge under these rules; uav2 reports its own charge (the default)."""
    model = PlanningModel.from_fleet(strict)
    ledger = ChargeLedger(model, frozenset({"uav1"}))
    ledger.touched_down("uav1", "A", 0.0, 80_000.0)
    ledger.touched_down("uav2", "B", 0.0, 80_000.0)
    ledger.advance(3600.0, {})
    assert ledger.energy_j("uav1") == pytest.approx(80_000.0)
    assert ledger.energy_j("uav2") is None


def test_a_ugv_faster_than_the_charging_limit_does_not_charge(strict: FleetConfig) -> None:
    """A UGV's pad charges only while the UGV keeps under the rules' charging speed limit."""
    model = PlanningModel.from_fleet(strict)
    limit = model.rules.ugv_max_speed_charging_mps
    assert limit is not None
    ledger = ChargeLedger(model, frozenset({"uav1"}))
    ledger.touched_down("uav1", "ugv1", 0.0, 80_000.0)
    ledger.advance(model.rules.landing_time_s, {"ugv1": 0.0})
    ledger.advance(model.rules.landing_time_s + 100.0, {"ugv1": limit + 1.0})
    assert ledger.energy_j("uav1") == pytest.approx(80_000.0)
    ledger.advance(model.rules.landing_time_s + 200.0, {"ugv1": limit})
    assert ledger.energy_j("uav1") > 80_000.0


def test_telemetry_reports_the_believed_energy_on_a_pad(strict: FleetConfig) -> None:
    """FleetTelemetry's energy (the planner's state, the executors' gates) is the ledger's
    while the UAV stands on a charging pad, and its battery's once it has taken off."""
    model = PlanningModel.from_fleet(strict)
    ledger = ChargeLedger(model, frozenset({"uav1"}))
    telemetry = FleetTelemetry(model, Waiter(1.0), ledger)
    for vid in ("uav1", "uav2", "ugv1"):
        telemetry.update(vid, tel(vid, 1010.0, 13400.0, t=0.0))
    telemetry.clock.start(telemetry.latest)
    telemetry.settle("uav1")
    assert telemetry.placement("uav1").host == "B"
    later = model.rules.landing_time_s + 600.0
    telemetry.update("uav1", tel("uav1", 1010.0, 13400.0, t=later))
    assert telemetry.energy_j("uav1") > 1000.0  # the snapshot still says 1 kJ
    assert telemetry.system_state().vehicle("uav1").energy_j == telemetry.energy_j("uav1")
    telemetry.took_off("uav1")
    assert telemetry.energy_j("uav1") == 1000.0


def test_the_ugv_pays_for_a_charge_the_bridge_accounts_for(strict: FleetConfig) -> None:
    """A UAV charged on ugv1 by the bridge's account: ugv1's believed energy is what it
    reports less the UAV's gain times the rules' charging efficiency (Eq. 22), which SITL's
    rover battery never shows."""
    model = PlanningModel.from_fleet(strict)
    ledger = ChargeLedger(model, frozenset({"uav1"}))
    ledger.touched_down("uav1", "ugv1", 0.0, 80_000.0)
    ledger.advance(model.rules.landing_time_s, {"ugv1": 0.0})
    ledger.advance(model.rules.landing_time_s + 300.0, {"ugv1": 0.0})
    gained = (ledger.energy_j("uav1") or 0.0) - 80_000.0
    assert gained > 0.0
    assert ledger.delivered_j("ugv1") == pytest.approx(gained * model.rules.ugv_charge_efficiency)
    assert model.rules.ugv_charge_efficiency != 1.0  # the efficiency is applied, not assumed
