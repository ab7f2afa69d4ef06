"""End to end: the bridge flies arl-corridor on the mock over real sockets, judged from telemetry.

The full mission runs the README's command as a subprocess (which starts
sitl-mock itself) with a real mosquitto; everything it claims is checked
against the tlogs it wrote, read back with pymavlink, not against the plan.
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import signal
import sys
from pathlib import Path

import aiomqtt
import pytest

from gcs_bridge.runner import BridgeOptions, RunOutcome, run_bridge
from planner.model.plan import Plan
from sitl_mock import MockFleet
from sitl_mock.faults import Failsafe, FaultConfig
from tests.gcs_bridge.mosquitto import Mosquitto, mosquitto  # noqa: F401
from tests.gcs_bridge.records_check import check_records
from tests.paths import ROOT
from vehicle_models.fleet import load_fleet

FLEET = ROOT / "configs" / "fleet.yaml"
STRICT = ROOT / "configs" / "arl-strict.yaml"


async def collect(url_port: int, topics: dict[str, list[bytes]], ready: asyncio.Event) -> None:
    async with aiomqtt.Client("127.0.0.1", url_port) as client:
        await client.subscribe("gcs-bridge/#")
        ready.set()
        async for msg in client.messages:
            topics.setdefault(str(msg.topic), []).append(bytes(msg.payload))


@pytest.mark.slow
@pytest.mark.timeout(480)
async def test_readme_command_flies_the_mission(tmp_path: Path, mosquitto: Mosquitto):  # noqa: F811
    """`gcs-bridge --fleet configs/fleet.yaml` completes arl-corridor; MQTT sees it all."""
    record = tmp_path / "run"
    topics: dict[str, list[bytes]] = {}
    ready = asyncio.Event()
    sub = asyncio.create_task(collect(mosquitto.port, topics, ready))
    await asyncio.wait_for(ready.wait(), 10)
    log_path = tmp_path / "bridge.log"
    with log_path.open("wb") as log_file:
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "gcs_bridge.cli", "--fleet", str(FLEET), "--speedup", "50",
            "--budget", "3", "--record", str(record), "--mqtt", mosquitto.url, "--quiet",
            cwd=ROOT, stdout=asyncio.subprocess.PIPE, stderr=log_file,
        )  # fmt: skip
        assert proc.stdout is not None
        try:
            out = await asyncio.wait_for(proc.stdout.read(), 420)
            await asyncio.wait_for(proc.wait(), 30)
        except TimeoutError:
            pass
        finally:
            if proc.returncode is None:  # timed out: stop the bridge (and with it its mock)
                proc.terminate()
                try:
                    await asyncio.wait_for(proc.wait(), 30)
                except TimeoutError:
                    proc.kill()
                    await proc.wait()
    sub.cancel()
    await asyncio.gather(sub, return_exceptions=True)
    tail = log_path.read_text(errors="replace")[-4000:]
    assert proc.returncode == 0, f"exit {proc.returncode}; the bridge's log ends:\n{tail}"
    text = out.decode()
    last = text.strip().splitlines()[-1]
    assert last.startswith("gcs-bridge: mission complete in ") and last.endswith(f"in {record}")
    check_records(record, load_fleet(FLEET))
    for vid in ("uav1", "uav2", "ugv1"):
        sample = json.loads(topics[f"gcs-bridge/vehicles/{vid}/telemetry"][-1])
        assert sample["vehicle"] == vid and "energy_j" in sample
        assert f"gcs-bridge/vehicles/{vid}/mission" in topics
    plan = Plan.loads(topics["gcs-bridge/plan"][-1].decode())
    assert plan.scenario == "arl-corridor"
    kinds = {json.loads(p)["kind"] for p in topics["gcs-bridge/events"]}
    assert {"replan", "upload", "takeoff", "dock", "site_visited", "done"} <= kinds
    assert topics["gcs-bridge/status"][-1] == b"offline"


async def fly_in_process(
    path: Path, record: Path, *, speedup: float, faults: dict[str, FaultConfig] | None = None
) -> RunOutcome:
    """The bridge and the mock in this process (3-s plans), for fault knobs and rules."""
    fleet = load_fleet(path)
    async with MockFleet(fleet, speedup=speedup, base_port=0, faults=faults) as mock:
        opts = BridgeOptions(
            path, fleet, record, speedup=speedup, budget_s=3.0,
            connections={v.id: mock.connection(v.id) for v in fleet.vehicles},
        )  # fmt: skip
        return await run_bridge(opts)


@pytest.mark.slow
@pytest.mark.timeout(480)
async def test_link_cut_is_reported_replanned_and_survived(tmp_path: Path, caplog):
    """uav1's link cut for 30 s of vehicle time: lost, restored, replanned, mission done."""
    fleet = load_fleet(FLEET)
    cut = (900.0, 930.0)  # mock world time: uav1 is out on its first leg
    faults = {"uav1": FaultConfig(link_cut=cut)}
    caplog.set_level(logging.INFO, logger="gcs_bridge.state.events")
    outcome = await fly_in_process(FLEET, tmp_path / "run", speedup=25.0, faults=faults)
    assert outcome.code == 0, outcome.reason
    events = [r.getMessage() for r in caplog.records if r.name == "gcs_bridge.state.events"]
    lost = next(i for i, e in enumerate(events) if e.startswith("link_lost vehicle=uav1"))
    back = next(i for i, e in enumerate(events) if e.startswith("link_restored vehicle=uav1"))
    assert lost < back
    assert any(e.startswith("replan step=") for e in events[back:])
    summary = check_records(outcome.record, fleet)
    assert summary["link_losses"] >= 1


@pytest.mark.slow
@pytest.mark.timeout(480)
async def test_strict_rules_mission_is_flown_exactly(tmp_path: Path):
    """arl-strict: landing and take-off windows, one pad operation at a time, no off-pad
    landings, only depot B charges. The mission completes and its record passes the verifier."""
    outcome = await fly_in_process(STRICT, tmp_path / "run", speedup=50.0)
    assert outcome.code == 0, outcome.reason
    check_records(outcome.record, load_fleet(STRICT))


@pytest.mark.slow
@pytest.mark.timeout(480)
async def test_a_failsafe_rtl_is_reported_and_planned_around(tmp_path: Path, caplog):
    """uav1's autopilot switches to RTL by itself mid-leg (as a GCS failsafe would): the bridge
    reports it, commands uav1 nothing until it is down, replans from where it landed, and
    the mission completes."""
    fleet = load_fleet(FLEET)
    faults = {"uav1": FaultConfig(failsafes=(Failsafe(at_s=600.0, mode="RTL"),))}
    caplog.set_level(logging.INFO, logger="gcs_bridge.state.events")
    outcome = await fly_in_process(FLEET, tmp_path / "run", speedup=25.0, faults=faults)
    assert outcome.code == 0, outcome.reason
    events = [r.getMessage() for r in caplog.records if r.name == "gcs_bridge.state.events"]
    rtl = next(
        i for i, e in enumerate(events) if "vehicle=uav1 old=AUTO new=RTL requested=False" in e
    )
    down = next(
        i
        for i, e in enumerate(events[rtl:], rtl)
        if e.startswith(("dock vehicle=uav1", "landed vehicle=uav1"))
    )
    between = events[rtl:down]
    assert not [e for e in between if "vehicle=uav1" in e and "requested=True" in e]
    assert not [e for e in between if e.startswith(("upload vehicle=uav1", "takeoff vehicle=uav1"))]
    assert any(e.startswith("statustext vehicle=uav1") and "Failsafe" in e for e in events)
    assert any(e.startswith("replan step=") and "adopted=True" in e for e in events[down:])
    check_records(outcome.record, fleet)


async def test_ctrl_c_lands_and_writes_records(tmp_path: Path):
    """SIGINT mid-flight: exit 130 with a one-line reason, UAVs told to land, records written."""
    record = tmp_path / "run"
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "gcs_bridge.cli", "--fleet", str(FLEET), "--speedup", "20",
        "--budget", "2", "--record", str(record), "--quiet",
        cwd=ROOT, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    assert proc.stderr is not None
    seen: list[str] = []

    async def until_takeoff() -> None:
        while line := (await proc.stderr.readline()).decode():  # type: ignore[union-attr]
            seen.append(line)
            if line.startswith("INFO gcs_bridge.state.events: takeoff"):
                return
        raise AssertionError("the bridge ended before a take-off: " + "".join(seen[-20:]))

    try:
        await asyncio.wait_for(until_takeoff(), 120)
        proc.send_signal(signal.SIGINT)
        out, err = await asyncio.wait_for(proc.communicate(), 60)
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
    assert proc.returncode == 130, out.decode() + err.decode()
    last = out.decode().strip().splitlines()[-1]
    assert last.startswith("gcs-bridge: interrupted") and last.endswith(f"in {record}")
    assert "made_safe vehicle=uav" in "".join(seen) + err.decode()
    summary = json.loads((record / "summary.json").read_text())
    assert summary["exit_code"] == 130
    assert (record / "uav1.tlog").stat().st_size > 0
