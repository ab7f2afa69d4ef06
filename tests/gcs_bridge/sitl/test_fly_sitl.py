"""The bridge flies real ArduPilot: a copter and a rover, a landing on the parked rover, a charge
the bridge accounts for, a second leg — judged from what the autopilots themselves reported.

The sites are off the road, so the rover cannot see them and the copter must; it starts
with too little energy to cover them all, and the only charger is the rover (depot B
does not charge): the plan has to land it on the parked rover, charge it there (SITL's
pack never charges: the bridge integrates the charge curve and sets the autopilot's
state of charge before take-off) and fly a second leg. A SITL rover cannot carry a
copter (`ugv_carries_uavs: false`): the rover waits while the copter is aboard. The
SITL rover draws 0.055 times the paper's UGV power (its `power_factor`, as in
`configs/fleet-ardupilot-sitl.yaml`).
"""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import pytest

from gcs_bridge.runner import BridgeOptions, run_bridge
from gcs_bridge.sitl import SitlFleet
from gcs_bridge.state.energy import Correction, corrected_model
from planner.model.problem import PlanningModel
from tests.gcs_bridge.records_check import check_records, tlog_track
from vehicle_models.fleet import load_fleet
from vehicle_models.geo import LocalFrame

SPEEDUP = 10.0

FLEET = textwrap.dedent(
    """
    scenario: sitl-small
    origin: {lat: 39.5, lon: -76.7, alt: 0.0}
    map: {x_min: 0, x_max: 20000, y_min: 0, y_max: 20000}
    roads:
      - id: B
        points: [[1010, 13400], [1360, 12250], [1720, 11590], [2700, 10620], [3870, 10760]]
    depots:
      - {id: B, x: 1010, y: 13400, charges_uavs: false}
    task_sites:
      - {id: s1, x: 1600, y: 12400}
      - {id: s2, x: 2000, y: 11500}
      - {id: s3, x: 2900, y: 10400}
    vehicles:
      - {id: uav1, type: uav, start: B, battery_j: 287700, initial_energy_j: 70000,
         max_speed_mps: 16, charge_source: bridge, connection: "tcp:127.0.0.1:5880"}
      - {id: ugv1, type: ugv, start: B, battery_j: 25010000, max_speed_mps: 4.5, pads: 1,
         power_factor: 0.055, connection: "tcp:127.0.0.1:5890"}
    rules:
      ugv_carries_uavs: false
      takeoff_time_s: 15
      takeoff_energy_j: 3500
      landing_time_s: 35
      landing_energy_j: 8500
      dock_radius_m: 30
      visit_radius_m: 50
    planner:
      compute_budget_s: 10
      step_s: 300
      reserve_fraction: 0.05
      solvers: [greedy, sortie]
    mock: {enabled: false}
    """
)


@pytest.mark.slow
@pytest.mark.timeout(600)
async def test_a_small_mission_on_ardupilot_sitl(ardupilot: Path, tmp_path: Path) -> None:
    """Exit 0; every site seen within the visit radius in the copter's own GLOBAL_POSITION_INT;
    its own BATTERY_STATUS never below the reserve; a landing on the rover, a charge set by
    the bridge, a second leg; both vehicles down and disarmed; the executed record verified
    with the copter's measured model."""
    path = tmp_path / "sitl-small.yaml"
    path.write_text(FLEET)
    fleet = load_fleet(path)
    async with SitlFleet(
        fleet, ardupilot, speedup=SPEEDUP, frame="paper", workdir=tmp_path / "sitl"
    ) as sitl:
        bridge_fleet = sitl.bridge_fleet()
        opts = BridgeOptions(path, bridge_fleet, tmp_path / "run", connections=sitl.connections)
        outcome = await run_bridge(opts)
    assert outcome.code == 0, outcome.reason
    summary = json.loads((outcome.record / "summary.json").read_text())
    measured = {vid: Correction(**c) for vid, c in summary["model_corrections"].items()}
    model = corrected_model(PlanningModel.from_fleet(fleet), measured)  # as the bridge judges
    check_records(outcome.record, fleet, model)
    assert summary["speedup"] == pytest.approx(SPEEDUP, rel=0.3)  # learnt from the clocks
    frame = LocalFrame(fleet.origin.lat, fleet.origin.lon, fleet.origin.alt)
    track = tlog_track(outcome.record / "uav1.tlog", frame, fleet.vehicle("uav1").battery_j)
    assert track["min_energy"] > fleet.reserve_j(fleet.vehicle("uav1"))
    events = (outcome.record / "events.jsonl").read_text().splitlines()
    kinds = [json.loads(e)["kind"] for e in events]
    assert "battery_set" in kinds and kinds.count("takeoff") >= 2
    docks = [json.loads(e) for e in events if json.loads(e)["kind"] == "dock"]
    assert any(d["host"] == "ugv1" for d in docks)
