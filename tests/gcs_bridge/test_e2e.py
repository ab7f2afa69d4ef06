"""End to end: the bridge flies arl-corridor on the mock over real sockets, judged from telemetry.

The full mission runs the README's command as a subprocess (which starts
sitl-mock itself) with a real mosquitto; everything it claims is checked
against the tlogs it wrote, read back with pymavlink, not against the plan.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import os
import signal
import sys
from pathlib import Path

import aiomqtt
import pytest
from pymavlink import mavutil

from gcs_bridge.runner import BridgeOptions, RunOutcome, run_bridge
from planner.continuous.verify import verify
from planner.model.plan import Plan
from planner.model.problem import PlanningModel
from planner.model.world import World
from sitl_mock import MockFleet
from sitl_mock.faults import FaultConfig
from tests.gcs_bridge.mosquitto import Mosquitto, mosquitto  # noqa: F401
from tests.paths import ROOT
from vehicle_models.fleet import FleetConfig, load_fleet
from vehicle_models.geo import LocalFrame

FLEET = ROOT / "configs" / "fleet.yaml"
STRICT = ROOT / "configs" / "arl-strict.yaml"
MAV_LANDED_STATE_ON_GROUND = 1


def tlog_track(path: Path, frame: LocalFrame, battery_j: float) -> dict[str, object]:
    """What the vehicle itself reported: positions, lowest energy, last landed state, armed."""
    mlog = mavutil.mavlink_connection(str(path))
    points, energy, landed, armed = [], [], None, None
    while (m := mlog.recv_match(blocking=False)) is not None:
        kind = m.get_type()
        if kind == "GLOBAL_POSITION_INT" and m.lat != 0:
            x, y, _ = frame.to_local(m.lat / 1e7, m.lon / 1e7)
            points.append((x, y))
        elif kind == "BATTERY_STATUS" and m.energy_consumed >= 0:
            energy.append(battery_j - 100.0 * m.energy_consumed)
        elif kind == "EXTENDED_SYS_STATE":
            landed = m.landed_state
        elif kind == "HEARTBEAT" and m.autopilot != mavutil.mavlink.MAV_AUTOPILOT_INVALID:
            armed = bool(m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    return {"points": points, "min_energy": min(energy), "landed": landed, "armed": armed}


def check_records(record: Path, fleet: FleetConfig) -> dict[str, object]:
    """The records prove the mission: every site seen, no battery under reserve, UAVs down."""
    world = World.from_fleet(fleet)
    frame = LocalFrame(fleet.origin.lat, fleet.origin.lon, fleet.origin.alt)
    tracks = {v.id: tlog_track(record / f"{v.id}.tlog", frame, v.battery_j) for v in fleet.vehicles}
    radius = fleet.rules.visit_radius_m
    unseen = [
        s.id
        for s in world.task_sites
        if not any(math.dist(p, (s.x, s.y)) <= radius for t in tracks.values() for p in t["points"])
    ]
    assert unseen == [], f"sites never reported within {radius} m: {unseen}"
    for v in fleet.vehicles:
        assert tracks[v.id]["min_energy"] > fleet.reserve_j(v), v.id
    for v in fleet.uavs:
        assert tracks[v.id]["landed"] == MAV_LANDED_STATE_ON_GROUND, v.id
        assert tracks[v.id]["armed"] is False, v.id
    # The executed record (built from 1 Hz telemetry) passes every check of the verifier:
    # energies and the record's own energy readings (beliefs), speeds, the road, docking
    # positions, pads, landing rules, sites and the end state.
    executed = Plan.load(record / "executed.json")
    exact = verify(executed, PlanningModel.from_fleet(fleet, world))
    assert exact.ok, [str(v) for v in exact.violations]
    summary = json.loads((record / "summary.json").read_text())
    assert summary["executed_verified"] is True
    assert summary["sites_visited"] == summary["sites_total"] == len(world.task_sites)
    assert (record / "executed.png").read_bytes()[:4] == b"\x89PNG"
    assert sorted(p.name for p in (record / "missions").iterdir())
    return summary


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
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "gcs_bridge.cli", "--fleet", str(FLEET), "--speedup", "50",
        "--budget", "3", "--record", str(record), "--mqtt", mosquitto.url, "--quiet",
        cwd=ROOT, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    try:
        out, err = await asyncio.wait_for(proc.communicate(), 420)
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
    text = out.decode()
    assert proc.returncode == 0, text + err.decode()[-3000:]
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
