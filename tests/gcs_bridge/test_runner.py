"""The live bridge's runner: the mock process, speedups, fleet files for SITL, the CLI's checks."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

from gcs_bridge.mockproc import MockProcess, parse_startup_line
from gcs_bridge.runner import DEFAULT_MOCK_SPEEDUP, BridgeOptions, resolve_speedup
from tests.paths import ROOT
from vehicle_models.fleet import FleetConfig, load_fleet


def test_startup_lines_parse():
    """The mock's startup line gives the vehicle id and its connection string; others do not."""
    line = "sitl-mock: uav1 sysid 1 (ArduCopter) on tcp:127.0.0.1:40123"
    assert parse_startup_line(line) == ("uav1", "tcp:127.0.0.1:40123")
    assert parse_startup_line("sitl-mock: serving 3 vehicles, speedup 50") is None


def test_speedup_default(mavlink_fleet: FleetConfig):
    """--speedup wins; else the file's mock.speedup if set; else 20 for the built-in mock, and
    for other vehicles none: the run learns it from their clocks."""
    opts = BridgeOptions(ROOT / "configs/fleet.yaml", mavlink_fleet, Path("r"))
    assert resolve_speedup(opts) == DEFAULT_MOCK_SPEEDUP
    assert resolve_speedup(replace(opts, speedup=7.0)) == 7.0
    mock = mavlink_fleet.mock.model_copy(update={"speedup": 3.0})
    mock.model_fields_set.add("speedup")
    set_in_file = mavlink_fleet.model_copy(update={"mock": mock})
    assert resolve_speedup(replace(opts, fleet=set_in_file)) == 3.0
    external = mavlink_fleet.mock.model_copy(update={"enabled": False})
    assert (
        resolve_speedup(replace(opts, fleet=mavlink_fleet.model_copy(update={"mock": external})))
        is None
    )


def test_sitl_fleet_file_points_at_sitl_ports():
    """configs/fleet-ardupilot-sitl.yaml: the same fleet on SITL's tcp:5760/5770/5780."""
    sitl = load_fleet(ROOT / "configs/fleet-ardupilot-sitl.yaml")
    ref = load_fleet(ROOT / "configs/fleet.yaml")
    assert not sitl.mock.enabled
    assert [sitl.connection(v) for v in sitl.vehicles] == [
        "tcp:127.0.0.1:5760",
        "tcp:127.0.0.1:5770",
        "tcp:127.0.0.1:5780",
    ]
    assert [(v.id, v.type, v.start) for v in sitl.vehicles] == [
        (v.id, v.type, v.start) for v in ref.vehicles
    ]
    assert sitl.roads == ref.roads and sitl.depots == ref.depots


async def test_mock_process_serves_every_vehicle(tmp_path: Path):
    """The bridge's sitl-mock child answers on the ports it printed, and stops on exit."""
    import asyncio

    fleet = ROOT / "configs/fleet.yaml"
    async with MockProcess(fleet, speedup=10.0, log_path=tmp_path / "mock.log") as mock:
        assert set(mock.connections) == {"uav1", "uav2", "ugv1"}
        for conn in mock.connections.values():
            host, port = conn.removeprefix("tcp:").split(":")
            assert host == "127.0.0.1"
            _, writer = await asyncio.open_connection(host, int(port))
            writer.close()
        proc = mock._proc
    assert proc is not None and proc.returncode is not None


def test_cli_rejects_a_bad_mock_loss():
    """A bad live option is one line and exit 2, before anything starts."""
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs_bridge.cli",
            "--fleet",
            "configs/fleet.yaml",
            "--mock-loss",
            "1.5",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert r.returncode == 2
    assert "--mock-loss" in r.stderr and len(r.stderr.strip().splitlines()) == 1
