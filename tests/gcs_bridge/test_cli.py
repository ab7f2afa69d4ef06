"""The gcs-bridge command line: plan files, clear errors, exit codes, no partial files."""

import json
import subprocess
import sys

import yaml

from planner.continuous.verify import verify
from planner.model.plan import Plan
from planner.model.problem import PlanningModel
from planner.model.world import World
from tests.paths import ROOT
from tests.planner.scenarios import unreachable_doc
from vehicle_models.fleet import load_fleet


def run(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "gcs_bridge.cli", *args],
        capture_output=True,
        text=True,
        timeout=180,
        cwd=cwd or ROOT,
    )


def test_plan_writes_a_verified_plan_file(tmp_path):
    """`plan` writes uavugv-plan/1, prints the summary, and the file verifies."""
    out, png = tmp_path / "plan.json", tmp_path / "plan.png"
    r = run(
        "plan",
        "--fleet",
        "configs/fleet.yaml",
        "--solvers",
        "tdo",
        "--budget",
        "5",
        "--out",
        str(out),
        "--plot",
        str(png),
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "mission time" in r.stdout and "minimum energy" in r.stdout
    doc = json.loads(out.read_text())
    assert doc["format"] == "uavugv-plan/1"
    assert doc["compute"]["solvers"][0]["name"] == "tdo"
    fleet = load_fleet(ROOT / "configs/fleet.yaml")
    assert verify(Plan.load(out), PlanningModel.from_fleet(fleet, World.from_fleet(fleet))).ok
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_broken_fleet_is_one_line_exit_2(tmp_path):
    """A broken fleet file: exit code 2 and one line naming the field."""
    doc = yaml.safe_load((ROOT / "configs/fleet.yaml").read_text())
    doc["vehicles"][2]["battery_j"] = -1
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(doc))
    r = run("plan", "--fleet", str(bad), "--out", str(tmp_path / "p.json"))
    assert r.returncode == 2
    lines = [line for line in (r.stdout + r.stderr).splitlines() if line.strip()]
    assert len(lines) == 1 and "vehicles.2.battery_j" in lines[0]
    assert not (tmp_path / "p.json").exists()


def test_unknown_solver_exit_2(tmp_path):
    r = run(
        "plan",
        "--fleet",
        "configs/fleet.yaml",
        "--solvers",
        "tdo,magic",
        "--out",
        str(tmp_path / "p.json"),
    )
    assert r.returncode == 2 and "magic" in r.stdout + r.stderr


def test_infeasible_is_nonzero_without_a_file(tmp_path):
    """An infeasible scenario gives a clear message, a non-zero exit and no partial file."""
    doc = unreachable_doc()
    f = tmp_path / "far.yaml"
    f.write_text(yaml.safe_dump(doc))
    out = tmp_path / "p.json"
    r = run("plan", "--fleet", str(f), "--budget", "60", "--out", str(out))
    assert r.returncode == 3, r.stdout + r.stderr
    assert "infeasible" in r.stdout + r.stderr
    assert not out.exists()
