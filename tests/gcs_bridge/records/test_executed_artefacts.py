"""The executed record against the artefacts live telemetry produces, reproduced without sockets.

Each test flies a short script on the mock's own world (`sitl_mock.World`: the
same seating of UAVs on UGVs, power curves and charging the bridge flies
against, stepped deterministically) and samples it the way the bridge does:
one sample per vehicle per BATTERY_STATUS (1 Hz, each vehicle at its own
phase), energy in whole hJ (`energy_consumed`), positions to 1 cm
(GLOBAL_POSITION_INT's 1e-7 degree), mode hints as `livestate.mode_hint` gives
them. The record must then pass every verifier check, beliefs included.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest

from gcs_bridge.records.executed import ExecutedRecorder, ModeHint
from planner.continuous.implementation import Simulation, simulate
from planner.continuous.segments import segments_of
from planner.continuous.verify import ViolationKind, verify
from planner.model.plan import Plan
from planner.model.problem import PlanningModel
from planner.model.world import World as PlanWorld
from sitl_mock import World
from tests.paths import DATA
from vehicle_models.fleet import FleetConfig, load_fleet
from vehicle_models.geo import LocalFrame

DT = 0.05
HJ = 100.0
Noise = Callable[[str, float, bool], tuple[float, float]]


@pytest.fixture(scope="module")
def tiny() -> FleetConfig:
    """Road R runs east from depot D (100, 100) to (1100, 100), then north; ugv1 has 2 pads."""
    return load_fleet(DATA / "tiny.yaml")


class Flight:
    """The mock's world, sampled like the live bridge samples its telemetry."""

    def __init__(
        self,
        fleet: FleetConfig,
        phases: dict[str, float] | None = None,
        noise: Noise | None = None,
        silent: tuple[str, float, float] | None = None,
    ) -> None:
        self.fleet = fleet
        self.world = World(fleet)
        self.rec = ExecutedRecorder(fleet, LocalFrame(fleet.origin.lat, fleet.origin.lon))
        self.t = 0.0
        ids = [v.id for v in fleet.vehicles]
        phases = phases or {}
        self.next = {vid: phases.get(vid, 0.1 + 0.23 * k % 1.0) for k, vid in enumerate(ids)}
        self.noise = noise
        self.silent = silent  # (vehicle, from, to): its link is cut, no samples

    def run(self, seconds: float) -> None:
        self.until(lambda: False, seconds)

    def until(self, done: Callable[[], bool], limit_s: float = 2000.0) -> None:
        end = self.t + limit_s
        while not done() and self.t < end - 1e-9:
            self.world.step(DT)
            self.t = round(self.t + DT, 6)
            for vid, due in self.next.items():
                if self.t >= due - 1e-9:
                    self._sample(vid)
                    self.next[vid] = due + 1.0

    def _sample(self, vid: str) -> None:
        cut = self.silent
        if cut is not None and cut[0] == vid and cut[1] <= self.t < cut[2]:
            return
        v = self.world.vehicles[vid]
        moving = v.ground_speed_mps > 0.3
        host: str | None = None
        if not v.is_uav:
            mode: ModeHint = "move" if moving else "wait"
        elif not v.on_ground:
            mode = "move" if moving else "hover"
        elif v.site is not None and not v.stranded:
            mode, host = "dock", v.site.split(":", 1)[1]
        else:
            mode = "landed"
        x, y = v.x, v.y
        if self.noise is not None:
            dx, dy = self.noise(vid, self.t, moving)
            x, y = x + dx, y + dy
        energy = v.battery_j - HJ * round((v.battery_j - v.energy_j) / HJ)
        self.rec.add(vid, self.t, round(x, 2), round(y, 2), energy, mode, host)

    def plan(self) -> Plan:
        """The record, with the coverage time of its own implementation (as the runner has it)."""
        plan = self.rec.to_plan(task_sites=[])
        cov = simulate(
            plan, PlanningModel.from_fleet(self.fleet, PlanWorld.from_fleet(self.fleet))
        ).coverage_time_s
        return replace(plan, coverage_time_s=cov)


def check(flight: Flight) -> tuple[Plan, Simulation]:
    """Every verifier check passes, and no UAV belief is over the record by more than the hJ
    resolution (the record starts from a measured energy too)."""
    plan = flight.plan()
    world = PlanWorld.from_fleet(flight.fleet)
    report = verify(plan, PlanningModel.from_fleet(flight.fleet, world))
    assert report.ok, [str(v) for v in report.violations]
    sim = simulate(plan, PlanningModel.from_fleet(flight.fleet, world))
    for v in flight.fleet.uavs:
        for bp in plan.vehicle(v.id).timeline:
            assert bp.energy_j is not None
            assert bp.energy_j <= max(sim.energy_limits(v.id, bp.t)) + HJ + 1e-6, (v.id, bp)
    return plan, sim


def ugv_drive(flight: Flight, x: float, y: float = 100.0) -> None:
    flight.world.goto("ugv1", x, y, 0.0, 4.5)


def fly(flight: Flight, vid: str, x: float, y: float, speed: float = 12.0) -> None:
    """Take off if on the ground, fly at cruise altitude to (x, y) and hover there."""
    w = flight.world
    if w.vehicles[vid].on_ground:
        w.takeoff(vid, 30.0)
        flight.until(lambda: w.vehicles[vid].z >= 30.0 - 1e-6)
    w.goto(vid, x, y, 30.0, speed)
    flight.until(lambda: w.vehicles[vid].at_target())


def land(flight: Flight, vid: str, x: float, y: float) -> None:
    flight.world.land(vid, x, y, 12.0)
    flight.until(lambda: flight.world.vehicles[vid].on_ground)


@pytest.mark.parametrize("offset_m", [10.0, 21.0])
def test_touchdown_next_to_a_driving_ugv_docks_at_its_position(
    tiny: FleetConfig, offset_m: float
) -> None:
    """The mock seats a UAV coming down within 30 m of a UGV still driving up (the e2e jump)."""
    f = Flight(tiny)
    a = (700.0, 100.0 + offset_m)
    fly(f, "uav1", *a)
    ugv_drive(f, 1000.0)
    # Start the 20 s descent so that the UGV is 20-29 m short of the spot at touch-down.
    f.until(lambda: f.world.vehicles["ugv1"].x >= a[0] - 20.0 - 4.5 * 20.0)
    land(f, "uav1", *a)
    touchdown = f.t
    gap = math.dist(a, (f.world.vehicles["ugv1"].x, f.world.vehicles["ugv1"].y))
    assert 15.0 < gap <= tiny.rules.dock_radius_m
    assert f.world.vehicles["uav1"].docked_on == "ugv1"
    f.until(lambda: f.world.vehicles["ugv1"].at_target())
    f.run(60.0)
    plan, sim = check(f)
    segs = segments_of(plan.vehicle("uav1"))
    dock = next(s for s in segs if s.mode == "dock" and s.host == "ugv1")
    assert dock.t0 <= touchdown  # the record docks at the last air sample, not after
    assert math.dist(dock.p0, sim.position_at("ugv1", dock.t0)) < 0.01  # on the UGV, no gap
    before = segs[dock.index - 1]
    assert before.mode == "move" and before.p1 == dock.p0
    assert before.speed <= tiny.vehicle("uav1").max_speed_mps


@pytest.mark.parametrize("phase", [0.05, 0.5, 0.95])
def test_low_battery_landing_charge_and_takeoff_beliefs_stay_conservative(
    tiny: FleetConfig, phase: float
) -> None:
    """Landing at 8 % on the depot, charging, taking off: no belief above the re-simulation."""
    f = Flight(tiny, phases={"uav1": phase})
    f.world.vehicles["uav1"].energy_j = 0.08 * 287_700.0
    f.run(2.0)  # on the pad at the first sample
    fly(f, "uav1", 300.0, 100.0)
    fly(f, "uav1", 100.0, 100.0)
    land(f, "uav1", 100.0, 100.0)
    f.run(300.0)
    fly(f, "uav1", 100.0, 300.0)
    fly(f, "uav1", 100.0, 100.0)
    land(f, "uav1", 100.0, 100.0)
    f.run(5.0)
    plan, _ = check(f)
    modes = [bp.mode for bp in plan.vehicle("uav1").timeline]
    assert modes.count("dock") >= 3 and "landed" not in modes


def test_ugv_standing_with_gps_noise_waits_and_carries_a_charging_uav(tiny: FleetConfig) -> None:
    """A UGV parked 15 min with 1.5 m of position noise is one `wait`; a UAV charges on it."""
    rng = np.random.default_rng(3)

    def noise(vid: str, t: float, moving: bool) -> tuple[float, float]:
        if vid != "ugv1" or moving:
            return (0.0, 0.0)
        dx, dy = rng.uniform(-1.5, 1.5, 2)
        return (float(dx), float(dy))

    f = Flight(tiny, noise=noise)
    ugv_drive(f, 700.0)
    f.until(lambda: f.world.vehicles["ugv1"].at_target())
    fly(f, "uav1", 700.0, 100.0)
    land(f, "uav1", 700.0, 100.0)
    assert f.world.vehicles["uav1"].docked_on == "ugv1"
    f.run(900.0)
    fly(f, "uav1", 100.0, 100.0)
    land(f, "uav1", 100.0, 100.0)
    ugv_drive(f, 1000.0)
    f.until(lambda: f.world.vehicles["ugv1"].at_target())
    f.run(5.0)
    plan, _ = check(f)
    ugv = segments_of(plan.vehicle("ugv1"))
    assert not [s for s in ugv if s.mode == "move" and s.speed < 1.0], "drift became a slow move"
    assert max(s.duration for s in ugv if s.mode == "wait") > 900.0


def test_off_pad_wait_then_hop_onto_the_parked_ugv(tiny: FleetConfig) -> None:
    """Landed at the rendezvous at 0 W, then a short hop onto the UGV once it is parked there."""
    f = Flight(tiny)
    r = (700.0, 100.0)
    fly(f, "uav1", *r)
    land(f, "uav1", *r)
    assert f.world.vehicles["uav1"].site is None  # off-pad: the UGV is still at the depot
    ugv_drive(f, *r)
    f.until(lambda: f.world.vehicles["ugv1"].at_target())
    f.world.takeoff("uav1", 10.0)
    f.until(lambda: f.world.vehicles["uav1"].z >= 10.0 - 1e-6)
    land(f, "uav1", f.world.vehicles["ugv1"].x, f.world.vehicles["ugv1"].y)
    assert f.world.vehicles["uav1"].docked_on == "ugv1"
    f.run(200.0)
    plan, sim = check(f)
    segs = segments_of(plan.vehicle("uav1"))
    landed = [s for s in segs if s.mode == "landed"]
    assert landed and landed[0].duration > 60.0
    dock = next(s for s in segs if s.mode == "dock" and s.host == "ugv1")
    assert dock.t0 > landed[0].t1
    assert math.dist(dock.p0, sim.position_at("ugv1", dock.t0)) < 0.01


def test_flight_at_the_commanded_limit_stays_under_it(tiny: FleetConfig) -> None:
    """15.95 m/s legs (0.3 % under the limit), 1 cm positions and 1 ms times: no SPEED."""
    f = Flight(tiny)
    fly(f, "uav1", 1100.0, 100.0, speed=15.952)
    fly(f, "uav1", 1100.0, 1100.0, speed=15.952)
    fly(f, "uav1", 100.0, 100.0, speed=15.952)
    land(f, "uav1", 100.0, 100.0)
    f.run(3.0)
    check(f)


def test_a_position_glitch_in_a_hover_is_flown_within_the_limit(tiny: FleetConfig) -> None:
    """One hover sample 40 m off (a bad fix): the record re-times both jumps and verifies."""

    def noise(vid: str, t: float, moving: bool) -> tuple[float, float]:
        return (40.0, 0.0) if vid == "uav1" and abs(t - 100.0) < 0.5 else (0.0, 0.0)

    f = Flight(tiny, noise=noise)
    fly(f, "uav1", 400.0, 100.0)
    f.until(lambda: f.t >= 130.0)
    fly(f, "uav1", 100.0, 100.0)
    land(f, "uav1", 100.0, 100.0)
    f.run(3.0)
    check(f)


def test_a_jump_that_cannot_be_re_timed_is_logged_and_reported(
    tiny: FleetConfig, caplog: pytest.LogCaptureFixture
) -> None:
    """A 60 m jump in the middle of a full-speed leg: logged; the verifier sees SPEED."""

    def noise(vid: str, t: float, moving: bool) -> tuple[float, float]:
        return (0.0, 60.0) if vid == "uav1" and moving and t > 40.0 else (0.0, 0.0)

    f = Flight(tiny, noise=noise)
    with caplog.at_level(logging.WARNING, logger="gcs_bridge.records.timeline"):
        fly(f, "uav1", 1100.0, 100.0, speed=15.952)
        fly(f, "uav1", 100.0, 100.0, speed=15.952)
        land(f, "uav1", 100.0, 100.0)
        f.run(3.0)
        plan = f.plan()
    assert any("cannot be re-timed" in r.getMessage() for r in caplog.records)
    report = verify(plan, PlanningModel.from_fleet(tiny, PlanWorld.from_fleet(tiny)))
    assert ViolationKind.SPEED in report.kinds()


@pytest.mark.parametrize("host", ["D", "ugv1"])
def test_landing_during_a_link_cut_flies_the_least_it_can_have(
    tiny: FleetConfig, host: str
) -> None:
    """uav1 silent for 90 s while it flies in and lands: the record lands as early as its
    positions allow, and no belief exceeds the re-simulation."""
    f = Flight(tiny)
    spot = (100.0, 100.0) if host == "D" else (700.0, 100.0)
    if host == "ugv1":
        ugv_drive(f, *spot)
        f.until(lambda: f.world.vehicles["ugv1"].at_target())
    f.world.vehicles["uav1"].energy_j = 0.2 * 287_700.0
    fly(f, "uav1", spot[0] + 600.0, spot[1] + 300.0)
    f.silent = ("uav1", f.t + 5.0, f.t + 95.0)  # it arrives at about 56 s, lands at 76 s
    fly(f, "uav1", *spot)
    land(f, "uav1", *spot)
    f.run(120.0)
    plan, _ = check(f)
    segs = segments_of(plan.vehicle("uav1"))
    dock = next(s for s in segs if s.mode == "dock" and s.host == host)
    assert f.silent[1] < dock.t0 < f.silent[2]  # inside the gap, not at its end
