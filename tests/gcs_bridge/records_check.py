"""Judging a flight from its records: the vehicles' own tlogs, the executed record, the summary."""

from __future__ import annotations

import json
import math
from pathlib import Path

from pymavlink import mavutil

from planner.continuous.verify import verify
from planner.model.plan import Plan
from planner.model.problem import PlanningModel
from planner.model.world import World
from vehicle_models.fleet import FleetConfig
from vehicle_models.geo import LocalFrame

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


def check_records(
    record: Path, fleet: FleetConfig, model: PlanningModel | None = None
) -> dict[str, object]:
    """The records prove the mission: every site seen, no battery under reserve, UAVs down.

    Judged from what the vehicles said (their tlogs), and from the executed record checked
    with `model` (the fleet file's by default; a vehicle whose airframe draws more than the
    paper's curves is judged with its measured model, as the bridge judges it).
    """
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
    exact = verify(executed, model or PlanningModel.from_fleet(fleet, world))
    assert exact.ok, [str(v) for v in exact.violations]
    summary = json.loads((record / "summary.json").read_text())
    assert summary["executed_verified"] is True
    assert summary["sites_visited"] == summary["sites_total"] == len(world.task_sites)
    assert (record / "executed.png").read_bytes()[:4] == b"\x89PNG"
    assert sorted(p.name for p in (record / "missions").iterdir())
    return summary
