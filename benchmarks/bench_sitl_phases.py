"""What a real ArduCopter spends on take-off, cruise and landing: numbers for SITL fleet files.

    python benchmarks/bench_sitl_phases.py [--frame quad paper] [--speedup 8] [--speed 16]

For each frame it starts one ArduCopter 4.5.7 SITL (the project's `SitlFleet`),
flies an AUTO mission over MAVLink with the bridge's own `Vehicle` — take-off
to the cruise altitude, DO_CHANGE_SPEED, a waypoint 2 km away, NAV_LAND — and
measures from telemetry (BATTERY_STATUS energy, GLOBAL_POSITION_INT, the
vehicle's own clock): the climb's time and energy, the cruise ground speed and
power, the landing's time and energy, and the power factor against the paper's
Pe_a(v). It prints a table (the rules' `takeoff_time_s`, `takeoff_energy_j`,
`landing_time_s`, `landing_energy_j`) and writes it as JSON. Then one
ArduRover drives 1 km and stands a minute: its power driving and standing
against the paper's Pe_g (the UGV's `power_factor`). Needs the SITL binaries
(GCS_BRIDGE_ARDUPILOT or ../shared/ardupilot-sitl).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

from rich.console import Console
from rich.table import Table

from gcs_bridge.mavlink import MissionItem, Telemetry, Vehicle, open_vehicle
from gcs_bridge.missions.items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
)
from gcs_bridge.sitl import SitlFleet, find_ardupilot
from gcs_bridge.sitl.spec import Frame
from vehicle_models.fleet import load_fleet
from vehicle_models.geo import LocalFrame
from vehicle_models.power import UavPowerCurve, UgvPowerCurve

ROOT = Path(__file__).resolve().parents[1]
FLEET = ROOT / "configs" / "fleet-ardupilot-sitl.yaml"


@dataclass
class Phases:
    frame: str
    climb_s: float
    climb_j: float
    cruise_mps: float
    cruise_w: float
    power_factor: float
    landing_s: float
    landing_j: float


@dataclass
class Drive:
    """What the SITL rover draws driving and standing, against the paper's Pe_g (Eq. gndpower)."""

    drive_mps: float
    drive_w: float
    drive_factor: float
    idle_w: float


@dataclass
class _Sample:
    t: float
    alt: float
    energy: float
    speed: float
    airborne: bool


async def _record(vehicle: Vehicle, out: list[_Sample], stop: asyncio.Event) -> None:
    async for tel in vehicle.telemetry():
        if stop.is_set():
            return
        if None not in (tel.time_boot_s, tel.relative_alt, tel.battery.energy_j):
            out.append(_sample(tel))


def _sample(tel: Telemetry) -> _Sample:
    return _Sample(
        float(tel.time_boot_s or 0.0),
        float(tel.relative_alt or 0.0),
        float(tel.battery.energy_j or 0.0),
        float(tel.ground_speed_mps or 0.0),
        tel.landed_state.name in ("IN_AIR", "TAKEOFF", "LANDING"),
    )


def _mission(
    frame: LocalFrame, home: tuple[float, float], alt: float, speed: float
) -> list[MissionItem]:
    far = frame.to_geodetic(home[0] + 2000.0, home[1])
    here = frame.to_geodetic(*home)
    rel = MAV_FRAME_GLOBAL_RELATIVE_ALT
    return [
        MissionItem(MAV_CMD_NAV_TAKEOFF, rel, 0, 0, 0, math.nan, here[0], here[1], alt),
        MissionItem(MAV_CMD_DO_CHANGE_SPEED, rel, 1.0, speed, -1.0, 0.0, 0.0, 0.0, 0.0),
        MissionItem(MAV_CMD_NAV_WAYPOINT, rel, 0, 0, 0, math.nan, far[0], far[1], alt),
        MissionItem(MAV_CMD_NAV_LAND, rel, 0, 0, 0, math.nan, far[0], far[1], 0.0),
    ]


def _phases(name: str, samples: list[_Sample], alt: float, speed: float) -> Phases:
    start = next(i for i, s in enumerate(samples) if s.airborne)
    top = next(i for i in range(start, len(samples)) if samples[i].alt >= 0.95 * alt)
    cruise = [s for s in samples[top:] if s.speed >= 0.9 * max(x.speed for x in samples)]
    descent = next(
        i for i in range(top, len(samples)) if samples[i].speed < 0.5 and samples[i].alt < 0.9 * alt
    )
    down = next(i for i in range(descent, len(samples)) if not samples[i].airborne)
    a, b = cruise[0], cruise[-1]
    cruise_w = (a.energy - b.energy) / max(1e-9, b.t - a.t)
    v = sum(s.speed for s in cruise) / len(cruise)
    return Phases(
        frame=name,
        climb_s=samples[top].t - samples[start].t,
        climb_j=samples[start].energy - samples[top].energy,
        cruise_mps=v,
        cruise_w=cruise_w,
        power_factor=cruise_w / UavPowerCurve().power_w(v),
        landing_s=samples[down].t - samples[descent].t,
        landing_j=samples[descent].energy - samples[down].energy,
    )


async def measure(frame: Frame, speedup: float, speed: float) -> Phases:
    fleet = load_fleet(FLEET)
    uav = fleet.vehicle("uav1")
    one = fleet.model_copy(update={"vehicles": [uav]})
    alt = fleet.cruise_alt_m(uav)
    local = LocalFrame(fleet.origin.lat, fleet.origin.lon, fleet.origin.alt)
    ardupilot = find_ardupilot()
    if ardupilot is None:
        raise SystemExit("ArduPilot SITL not found: set GCS_BRIDGE_ARDUPILOT")
    async with SitlFleet(one, ardupilot, speedup=speedup, frame=frame) as sitl:
        bridge = sitl.bridge_fleet()
        async with open_vehicle(bridge, "uav1") as vehicle:
            samples: list[_Sample] = []
            stop = asyncio.Event()
            recorder = asyncio.create_task(_record(vehicle, samples, stop))
            await vehicle.upload_mission(_mission(local, fleet.start_xy(uav), alt, speed))
            await vehicle.set_mode("GUIDED")
            await vehicle.arm()
            await vehicle.start_mission(0)
            await vehicle.wait_for(lambda t: t.relative_alt is not None and t.relative_alt > 5, 120)
            await vehicle.wait_for(lambda t: not t.armed, 600)
            stop.set()
            recorder.cancel()
    return _phases(frame, samples, alt, speed)


async def measure_rover(speedup: float) -> Drive:
    """ArduRover drives 1 km east in AUTO at its fleet speed, then stands 60 s armed."""
    fleet = load_fleet(FLEET)
    ugv = fleet.vehicle("ugv1")
    one = fleet.model_copy(update={"vehicles": [ugv]})
    local = LocalFrame(fleet.origin.lat, fleet.origin.lon, fleet.origin.alt)
    home = fleet.start_xy(ugv)
    far = local.to_geodetic(home[0] + 1000.0, home[1])
    rel = MAV_FRAME_GLOBAL_RELATIVE_ALT
    items = [
        MissionItem(MAV_CMD_DO_CHANGE_SPEED, rel, 1.0, ugv.max_speed_mps, -1.0, 0, 0, 0, 0),
        MissionItem(MAV_CMD_NAV_WAYPOINT, rel, 0, 0, 0, 0, far[0], far[1], 0.0),
    ]
    ardupilot = find_ardupilot()
    if ardupilot is None:
        raise SystemExit("ArduPilot SITL not found: set GCS_BRIDGE_ARDUPILOT")
    async with (
        SitlFleet(one, ardupilot, speedup=speedup) as sitl,
        open_vehicle(sitl.bridge_fleet(), "ugv1") as vehicle,
    ):
        samples: list[_Sample] = []
        stop = asyncio.Event()
        recorder = asyncio.create_task(_record(vehicle, samples, stop))
        await vehicle.upload_mission(items)
        await vehicle.arm()
        await vehicle.start_mission(0)
        await vehicle.wait_for(lambda t: (t.ground_speed_mps or 0.0) > 1.0, 120)
        await vehicle.wait_for(lambda t: (t.ground_speed_mps or 0.0) < 0.05, 900)
        t_stop = (vehicle.latest.time_boot_s or 0.0) + 5.0
        await vehicle.wait_for(lambda t: (t.time_boot_s or 0.0) > t_stop + 60.0, 600)
        stop.set()
        recorder.cancel()
    top = max(x.speed for x in samples)
    drive = [x for x in samples if x.speed >= 0.9 * top]
    idle = [x for x in samples if x.t >= t_stop]
    a, b = drive[0], drive[-1]
    v = sum(x.speed for x in drive) / len(drive)
    drive_w = (a.energy - b.energy) / max(1e-9, b.t - a.t)
    idle_w = (idle[0].energy - idle[-1].energy) / max(1e-9, idle[-1].t - idle[0].t)
    return Drive(v, drive_w, drive_w / UgvPowerCurve().power_w(v), idle_w)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frame", nargs="+", default=["quad", "paper"], choices=["quad", "paper"])
    ap.add_argument("--speedup", type=float, default=8.0)
    ap.add_argument("--speed", type=float, default=16.0, help="commanded cruise speed, m/s")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/sitl-phases.json"))
    args = ap.parse_args()
    if find_ardupilot() is None:
        print("ArduPilot SITL not found: set GCS_BRIDGE_ARDUPILOT", file=sys.stderr)
        return 2
    frames: list[Frame] = args.frame
    rows = [asyncio.run(measure(f, args.speedup, args.speed)) for f in frames]
    table = Table(title=f"ArduCopter 4.5.7 SITL, commanded {args.speed:g} m/s")
    for col in ("frame", "climb s", "climb kJ", "cruise m/s", "cruise W", "vs Pe_a(v)",
                "landing s", "landing kJ"):  # fmt: skip
        table.add_column(col)
    for r in rows:
        table.add_row(
            r.frame, f"{r.climb_s:.1f}", f"{r.climb_j / 1e3:.1f}", f"{r.cruise_mps:.1f}",
            f"{r.cruise_w:.0f}", f"{r.power_factor:.2f}", f"{r.landing_s:.1f}",
            f"{r.landing_j / 1e3:.1f}",
        )  # fmt: skip
    Console().print(table)
    drive = asyncio.run(measure_rover(args.speedup))
    rover = Table(title="ArduRover 4.5.7 SITL")
    for col in ("drive m/s", "drive W", "vs Pe_g(v)", "standing W", "vs Pe_g(0)"):
        rover.add_column(col)
    rover.add_row(
        f"{drive.drive_mps:.1f}", f"{drive.drive_w:.0f}", f"{drive.drive_factor:.3f}",
        f"{drive.idle_w:.1f}", f"{drive.idle_w / UgvPowerCurve().power_w(0.0):.3f}",
    )  # fmt: skip
    Console().print(rover)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    out = {"copter": [asdict(r) for r in rows], "rover": asdict(drive)}
    args.out.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
