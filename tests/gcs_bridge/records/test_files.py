"""The records folder: executed plan, numbered mission files, summary, plot, tlog paths."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gcs_bridge.missions.legs import plan_to_missions
from gcs_bridge.missions.wpl import from_wpl
from gcs_bridge.records.executed import ExecutedRecorder
from gcs_bridge.records.files import RecordsDir, RunSummary
from planner.model.plan import Plan
from planner.model.world import World
from tests.paths import DATA
from vehicle_models.fleet import FleetConfig, load_fleet
from vehicle_models.geo import LocalFrame

HOME = (39.5, -76.7, 0.0)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def tiny() -> FleetConfig:
    return load_fleet(DATA / "tiny.yaml")


def recorded(fleet: FleetConfig) -> ExecutedRecorder:
    """A short record: ugv1 drives past s1, uav1 waits on depot D."""
    rec = ExecutedRecorder(fleet, LocalFrame(fleet.origin.lat, fleet.origin.lon))
    for k in range(0, 201, 10):
        rec.add("ugv1", float(k), 100.0 + 4.0 * k, 100.0, 25e6 - 1000.0 * k, "move")
        rec.add("uav1", float(k), 100.0, 100.0, 280_000.0 - k, "dock", "D")
    return rec


def test_folder_is_created_with_tlog_paths_inside(tmp_path: Path) -> None:
    """The folder (and parents) exist after construction; tlogs are <vehicle>.tlog in it."""
    records = RecordsDir(tmp_path / "runs" / "r1")
    assert records.path.is_dir()
    assert records.tlog_path("uav1") == records.path / "uav1.tlog"


@pytest.mark.parametrize("bad", ["../x", "a/b", "", ".."])
def test_vehicle_ids_that_are_not_file_names_are_refused(tmp_path: Path, bad: str) -> None:
    """A vehicle id never escapes the folder."""
    records = RecordsDir(tmp_path)
    with pytest.raises(ValueError):
        records.tlog_path(bad)
    with pytest.raises(ValueError):
        records.write_mission(bad, (), HOME)


def test_missions_are_numbered_per_vehicle_and_survive_reopening(
    tmp_path: Path, tiny: FleetConfig
) -> None:
    """uav1-1, uav1-2, ugv1-1 ...; a reopened folder continues the numbering; files parse."""
    frame = LocalFrame(tiny.origin.lat, tiny.origin.lon)
    missions = plan_to_missions(Plan.load(DATA / "tiny-plan.json"), tiny, frame)
    uav_items, ugv_items = missions["uav1"][0].items, missions["ugv1"][0].items
    records = RecordsDir(tmp_path)
    first = records.write_mission("uav1", uav_items, HOME)
    records.write_mission("ugv1", ugv_items, HOME)
    second = records.write_mission("uav1", uav_items[:2], HOME)
    assert (first.name, second.name) == ("uav1-1.waypoints", "uav1-2.waypoints")
    assert from_wpl(first.read_text()) == (HOME, uav_items)
    assert from_wpl(second.read_text())[1] == uav_items[:2]
    third = RecordsDir(tmp_path).write_mission("uav1", uav_items, HOME)
    assert third.name == "uav1-3.waypoints"
    assert [p.name for p in RecordsDir(tmp_path).missions("uav1")] == [
        "uav1-1.waypoints",
        "uav1-2.waypoints",
        "uav1-3.waypoints",
    ]
    assert [p.name for p in RecordsDir(tmp_path).missions("ugv1")] == ["ugv1-1.waypoints"]
    assert len(list((tmp_path / "missions").iterdir())) == 4


def test_finish_writes_executed_summary_and_plot(tmp_path: Path, tiny: FleetConfig) -> None:
    """executed.json loads as a plan, summary.json has the run's numbers, executed.png is a PNG."""
    rec = recorded(tiny)
    executed = rec.to_plan()
    summary = RunSummary.of(rec, executed, replans=2, uploads=5, retries=1, link_losses=1,
                            exit_reason="interrupted")  # fmt: skip
    records = RecordsDir(tmp_path)
    records.finish(executed, summary, World.from_fleet(tiny), tiny)
    assert Plan.load(records.executed_path) == Plan.loads(executed.dumps())
    data = json.loads(records.summary_path.read_text())
    assert data == {
        "mission_time_s": 200.0,
        "coverage_time_s": None,
        "sites_visited": 1,
        "sites_total": 3,
        "min_energy_j": {"uav1": 279_800.0, "ugv1": 24_800_000.0},
        "replans": 2,
        "uploads": 5,
        "retries": 1,
        "link_losses": 1,
        "exit_reason": "interrupted",
    }
    png = records.plot_path.read_bytes()
    assert png.startswith(PNG_SIGNATURE) and len(png) > 10_000
    assert not list(tmp_path.glob(".*")), "no temporary files are left behind"


def test_adopted_plans_are_saved_by_version_and_start(tmp_path: Path) -> None:
    plan = Plan.loads((DATA / "tiny-plan.json").read_text())
    records = RecordsDir(tmp_path)
    first = records.write_plan(1, 0.0, plan)
    second = records.write_plan(2, 1799.6, plan)
    assert [first.name, second.name] == ["1-at-0s.json", "2-at-1800s.json"]
    assert Plan.loads(second.read_text()) == plan
