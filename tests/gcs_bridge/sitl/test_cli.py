"""`gcs-bridge sitl`: one line and exit 2 for bad input; ready lines, then exit 0 on SIGINT."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tests.gcs_bridge.sitl.conftest import ROOT, SITL_FLEET, alive

READY_LINE = re.compile(
    r"^sitl: (?P<id>\S+) sysid (?P<sysid>\d+) (?P<ap>ArduCopter|ArduRover) on "
    r"(?P<conn>tcp:127\.0\.0\.1:\d+) \(home 39\.62\d+,-76\.68\d+\)$"
)


def run_sitl(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gcs_bridge.cli", "sitl", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


def one_line(r: subprocess.CompletedProcess[str]) -> str:
    lines = [line for line in (r.stdout + r.stderr).splitlines() if line.strip()]
    assert len(lines) == 1, lines
    return lines[0]


def small_fleet_file(tmp_path: Path, ports: dict[str, int]) -> Path:
    """The SITL fleet file with only the vehicles in `ports`, on those ports."""
    doc = yaml.safe_load(SITL_FLEET.read_text())
    doc["vehicles"] = [v for v in doc["vehicles"] if v["id"] in ports]
    for v in doc["vehicles"]:
        v["connection"] = f"tcp:127.0.0.1:{ports[v['id']]}"
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def children(pid: int) -> list[int]:
    """Process ids whose parent is `pid` (from /proc/*/stat)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def test_missing_ardupilot_folder_is_one_line_exit_2(tmp_path):
    """A SITL folder that is not there: exit 2, one line saying how to point at one."""
    r = run_sitl("--fleet", str(SITL_FLEET), "--ardupilot", str(tmp_path / "none"))
    assert r.returncode == 2
    line = one_line(r)
    assert "no such folder" in line and "GCS_BRIDGE_ARDUPILOT" in line and "--ardupilot" in line


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("--speedup", "0"), "--speedup"),
        (("--fleet", "nofile.yaml"), "nofile.yaml"),
    ],
)
def test_bad_input_is_one_line_exit_2(args, needle):
    r = run_sitl("--fleet", str(SITL_FLEET), *args)
    assert r.returncode == 2 and needle in one_line(r)


def test_clashing_instances_are_one_line_exit_2(tmp_path):
    fleet = small_fleet_file(tmp_path, {"uav1": 5910, "ugv1": 5910})
    r = run_sitl("--fleet", str(fleet))
    assert r.returncode == 2 and "uav1 and ugv1" in one_line(r)


@pytest.mark.timeout(120)
def test_runs_until_sigint_then_exits_0_with_no_child_left(ardupilot, tmp_path):
    """Ready lines for each vehicle; SIGINT stops every instance and exits 0."""
    fleet = small_fleet_file(tmp_path, {"uav1": 5910, "ugv1": 5920})
    cmd = [sys.executable, "-m", "gcs_bridge.cli", "sitl", "--fleet", str(fleet)]
    cmd += ["--ardupilot", str(ardupilot), "--speedup", "8", "--ready-timeout", "90"]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT
    )
    try:
        assert proc.stdout is not None
        said = []
        for line in proc.stdout:  # ends at "ready", or EOF if it gave up (--ready-timeout)
            said.append(line.rstrip())
            if line.startswith("sitl: ready"):
                break
        found = [m.groupdict() for m in map(READY_LINE.match, said) if m]
        assert [(f["id"], f["sysid"], f["ap"], f["conn"]) for f in found] == [
            ("uav1", "1", "ArduCopter", "tcp:127.0.0.1:5910"),
            ("ugv1", "3", "ArduRover", "tcp:127.0.0.1:5920"),
        ], said
        sitl_pids = children(proc.pid)
        assert len(sitl_pids) == 2 and all(alive(p) for p in sitl_pids)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
        assert not any(alive(p) for p in sitl_pids)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
