"""The executed record: telemetry samples compressed into a plan the verifier accepts."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcs_bridge.records.executed import ExecutedRecorder, ModeHint
from planner.continuous.implementation import simulate
from planner.continuous.segments import segments_of
from planner.continuous.verify import ViolationKind, verify
from planner.model.plan import Plan, TaskSitePoint
from planner.model.problem import PlanningModel
from planner.model.world import World
from tests.paths import DATA
from vehicle_models.fleet import FleetConfig, load_fleet
from vehicle_models.geo import LocalFrame

TOL_M = 5.0
# What a record's own timeline can break (the rest is about the whole fleet and its sites).
TIMELINE_KINDS = {
    ViolationKind.ENERGY, ViolationKind.BELIEF, ViolationKind.SPEED, ViolationKind.STATIONARY,
    ViolationKind.LANDING, ViolationKind.DOCK_POSITION,
}  # fmt: skip
Track = list[tuple[float, float, float, ModeHint]]


@pytest.fixture(scope="module")
def tiny() -> FleetConfig:
    return load_fleet(DATA / "tiny.yaml")


def recorder(fleet: FleetConfig) -> ExecutedRecorder:
    return ExecutedRecorder(fleet, LocalFrame(fleet.origin.lat, fleet.origin.lon))


def replay(plan: Plan, fleet: FleetConfig, dt: float) -> ExecutedRecorder:
    """Sample a plan's own implementation as telemetry would, every dt seconds."""
    world = World.from_fleet(fleet)
    sim = simulate(plan, PlanningModel.from_fleet(fleet, world))
    rec = recorder(fleet)
    for t in np.arange(0.0, plan.mission_time_s + 1e-9, dt):
        for v in sim.state_at(float(t)).vehicles:
            seg = sim.segment_at(v.id, float(t))
            mode = seg.mode if seg is not None else ("dock" if v.host else "wait")
            if v.type == "ugv" and (mode != "move" or seg is None or seg.distance == 0.0):
                mode = "wait"
            rec.add(v.id, float(t), v.x, v.y, v.energy_j, mode, v.host)  # type: ignore[arg-type]
    return rec


def test_replayed_plan_verifies_with_its_coverage(tiny: FleetConfig) -> None:
    """Sampling the tiny plan at 1 Hz and compressing gives a feasible plan, same coverage."""
    plan = Plan.load(DATA / "tiny-plan.json")
    executed = replay(plan, tiny, 1.0).to_plan()
    report = verify(executed, PlanningModel.from_fleet(tiny, World.from_fleet(tiny)))
    assert report.ok, report.summary()
    assert executed.mission_time_s == plan.mission_time_s
    planned = verify(plan, PlanningModel.from_fleet(tiny, World.from_fleet(tiny))).coverage_time_s
    assert planned is not None and executed.coverage_time_s is not None
    assert abs(executed.coverage_time_s - planned) <= 1.0
    assert {bp.site for v in executed.vehicles for bp in v.timeline if bp.site} == {
        "s1",
        "s2",
        "s3",
    }


def test_docked_uav_breakpoints_are_the_ugvs_positions(tiny: FleetConfig) -> None:
    """uav1 rides ugv1: its dock ends where the UGV's record is; it starts where it touched
    down, within the dock radius of the UGV (the record shows no jump faster than it flies)."""
    executed = replay(Plan.load(DATA / "tiny-plan.json"), tiny, 1.0).to_plan()
    sim = simulate(executed, PlanningModel.from_fleet(tiny, World.from_fleet(tiny)))
    uav = executed.vehicle("uav1")
    segs = segments_of(uav)
    docks = [s for s in segs if s.mode == "dock" and s.host == "ugv1"]
    assert docks
    for s in docks:
        assert math.dist(s.p1, sim.position_at("ugv1", s.t1)) < 1e-6
        assert math.dist(s.p0, sim.position_at("ugv1", s.t0)) <= tiny.rules.dock_radius_m
    vmax = tiny.vehicle("uav1").max_speed_mps
    assert all(s.speed <= vmax * 1.001 for s in segs if s.mode == "move")


def test_straight_constant_speed_and_stationary_runs_compress(tiny: FleetConfig) -> None:
    """A 100 s straight drive at 4 m/s and a 100 s wait become one segment each."""
    rec = recorder(tiny)
    for k in range(100):
        rec.add("ugv1", float(k), 100.0 + 4.0 * k, 100.0, 25e6 - k, "move")
    for k in range(100, 201):
        rec.add("ugv1", float(k), 500.0, 100.0, 25e6 - k, "wait")
    timeline = rec.to_plan().vehicle("ugv1").timeline
    assert [(bp.t, bp.mode) for bp in timeline] == [(0.0, "move"), (100.0, "wait"), (200.0, "end")]
    assert timeline[0].energy_j == 25e6 and timeline[-1].energy_j == 25e6 - 200


def test_late_first_sample_stands_still_from_t0(tiny: FleetConfig) -> None:
    """A vehicle first heard at 12 s stands still at its first position from t = 0."""
    rec = recorder(tiny)
    rec.add("uav1", 12.0, 100.0, 100.0, 280_000.0, "dock", "D")
    rec.add("uav1", 40.0, 100.0, 100.0, 281_000.0, "dock", "D")
    timeline = rec.to_plan().vehicle("uav1").timeline
    assert [(bp.t, bp.mode, bp.host) for bp in timeline] == [
        (0.0, "dock", "D"),
        (12.0, "dock", "D"),
        (40.0, "end", "D"),
    ]


def test_visits_and_coverage_come_from_the_samples(tiny: FleetConfig) -> None:
    """A site counts as visited at the first sample within 50 m; unvisited sites: no coverage."""
    rec = recorder(tiny)
    rec.add("ugv1", 0.0, 100.0, 100.0, 25e6, "move")
    rec.add("ugv1", 100.0, 555.0, 100.0, 25e6, "move")  # 45 m from s1
    rec.add("ugv1", 200.0, 700.0, 100.0, 25e6, "wait")
    assert rec.visit_times() == {"s1": 100.0}
    plan = rec.to_plan()
    assert plan.coverage_time_s is None
    only_s1 = [TaskSitePoint("s1", 600.0, 100.0)]
    assert rec.to_plan(task_sites=only_s1).coverage_time_s == 100.0
    assert rec.to_plan(coverage_time_s=7.0).coverage_time_s == 7.0


@pytest.mark.parametrize(
    ("vid", "mode", "host"),
    [
        ("uav1", "wait", None),
        ("ugv1", "hover", None),
        ("ugv1", "dock", "D"),
        ("uav1", "dock", None),
        ("nobody", "move", None),
    ],
)
def test_impossible_samples_are_refused(
    tiny: FleetConfig, vid: str, mode: ModeHint, host: str | None
) -> None:
    """Unknown vehicles, hints the vehicle type cannot have and hostless docks: ValueError."""
    with pytest.raises(ValueError):
        recorder(tiny).add(vid, 1.0, 0.0, 0.0, 1.0, mode, host)


def test_min_energy_is_measured(tiny: FleetConfig) -> None:
    """min_energy_j is the lowest sample energy per vehicle."""
    rec = recorder(tiny)
    for t, e in ((0.0, 5.0), (1.0, 2.0), (2.0, 3.0)):
        rec.add("uav1", t, 100.0, 100.0, e, "dock", "D")
    assert rec.min_energy_j() == {"uav1": 2.0}


# Conservativeness: property tests -----------------------------------------------------


@st.composite
def tracks(draw: st.DrawFn, vtype: str, ground: bool = True) -> Track:
    """A random telemetry track: runs of moving, hovering and standing samples.

    Moving samples follow a heading at up to the speed limit, hovering ones drift
    slowly, standing ones (`landed`, `wait`) carry up to 1 m of position noise.
    """
    air: list[ModeHint] = ["move", "hover"] if vtype == "uav" else ["move"]
    standing: list[ModeHint] = ["landed"] if vtype == "uav" else ["wait"]
    modes = air + (standing if ground else [])
    t, x, y = draw(st.floats(0.0, 5.0)), 1000.0, 1000.0
    out: Track = []
    for _ in range(draw(st.integers(1, 6))):
        mode = draw(st.sampled_from(modes))
        heading = draw(st.floats(0.0, 2 * math.pi))
        speed = draw(st.floats(0.0, 15.0 if vtype == "uav" else 4.0))
        for _ in range(draw(st.integers(1, 40))):
            dt = draw(st.floats(0.5, 3.0))  # telemetry at about 1 Hz
            if mode in standing:
                jx, jy = draw(st.floats(-1.0, 1.0)), draw(st.floats(-1.0, 1.0))
                out.append((t, x + jx, y + jy, mode))
            else:
                out.append((t, x, y, mode))
                v = speed if mode == "move" else draw(st.floats(0.0, 0.6))
                wobble = draw(st.floats(-1.0, 1.0))
                x += v * dt * math.cos(heading + wobble)
                y += v * dt * math.sin(heading + wobble)
            t += dt
    return out


def _check_conservative(track: Track, vid: str, fleet: FleetConfig, *, observed: bool) -> None:
    rec = recorder(fleet)
    for t, x, y, mode in track:
        rec.add(vid, t, x, y, 1e5, mode, None)
    samples = rec.samples(vid)
    plan = rec.to_plan(task_sites=[])
    vp = plan.vehicle(vid)
    sim = simulate(plan, PlanningModel.from_fleet(fleet, World.from_fleet(fleet)))
    ts = [round(s.t, 3) for s in samples]  # the plan file keeps milliseconds
    steps = [
        math.dist((a.x, a.y), (b.x, b.y)) / (b.t - a.t) for a, b in itertools.pairwise(samples)
    ]
    vmax = fleet.vehicle(vid).max_speed_mps
    for seg in segments_of(vp):
        if seg.mode == "move":
            assert seg.distance <= vmax * seg.duration + 0.01, "faster than the limit"
            if observed:
                lo, hi = ts.index(seg.t0) if seg.t0 in ts else 0, ts.index(seg.t1)
                fastest = max(steps[lo:hi], default=0.0)
                assert seg.speed <= 1.01 * fastest + 1e-9, "faster than observed"
        else:
            assert seg.distance <= 1.0, "a stationary segment moves"
    for s in samples:
        assert math.dist(sim.position_at(vid, s.t), (s.x, s.y)) <= TOL_M, "strays from a sample"


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tracks("uav", ground=False))
def test_uav_flight_compression_is_conservative(track: Track) -> None:
    """In the air: moves no faster than the fastest observed step they span; within 5 m."""
    _check_conservative(track, "uav1", load_fleet(DATA / "tiny.yaml"), observed=True)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tracks("uav"))
def test_uav_compression_is_conservative(track: Track) -> None:
    """With landings: noise on the ground snapped; no move over the limit; within 5 m."""
    _check_conservative(track, "uav1", load_fleet(DATA / "tiny.yaml"), observed=False)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tracks("ugv"))
def test_ugv_compression_is_conservative(track: Track) -> None:
    """The same for a UGV, whose standing samples are waits."""
    _check_conservative(track, "ugv1", load_fleet(DATA / "tiny.yaml"), observed=False)


def test_verifier_sees_no_speed_or_stationary_violation_in_a_noisy_record(
    tiny: FleetConfig,
) -> None:
    """Noisy hover and slow drift at 0.5 s samples: no SPEED, STATIONARY or TIMES violation."""
    rng = np.random.default_rng(7)
    rec = recorder(tiny)
    x, y = 100.0, 100.0
    for k in range(2000):
        t = 0.5 * k
        mode: ModeHint = "move" if (k // 200) % 2 == 0 else "hover"
        if mode == "move":
            x, y = x + 0.5 * 12.0, y + 0.5 * 3.0 * math.sin(k / 30.0)
        jitter = rng.normal(0.0, 0.3, 2)
        rec.add("uav1", t, x + jitter[0], y + jitter[1], 2e5, mode)
    report = verify(rec.to_plan(), PlanningModel.from_fleet(tiny, World.from_fleet(tiny)))
    bad = report.kinds() & {ViolationKind.SPEED, ViolationKind.STATIONARY, ViolationKind.TIMES}
    assert not bad, [str(v) for v in report.violations if v.kind in bad]


def _with_windows(fleet: FleetConfig) -> FleetConfig:
    rules = fleet.rules.model_copy(
        update={"landing_time_s": 35.0, "landing_energy_j": 8500.0,
                "takeoff_time_s": 15.0, "takeoff_energy_j": 3500.0}
    )  # fmt: skip
    return fleet.model_copy(update={"rules": rules})


def _sitl_landing(rec: ExecutedRecorder) -> None:
    """uav1 as ArduCopter reports it: over depot D it descends in LAND for 36 s (landed state
    LANDING, at hover power), charges from 35 s after touch-down (the bridge's ledger), climbs
    15 s in NAV_TAKEOFF (TAKEOFF) and flies east."""
    e, hover = 200_000.0, 241.0
    for k in range(36):
        rec.add("uav1", float(k), 100.0, 100.0, e - hover * k, "hover", vertical="down")
    e -= hover * 36
    for k in range(36, 336):
        rec.add("uav1", float(k), 100.0, 100.0, e + 300.0 * max(0, k - 71), "dock", "D")
    e += 300.0 * (335 - 71)
    for k in range(336, 351):
        rec.add("uav1", float(k), 100.0, 100.0, e - hover * (k - 335), "hover", vertical="up")
    e -= hover * 15
    for k in range(351, 411):
        rec.add("uav1", float(k), 100.0 + 15.0 * (k - 350), 100.0, e - 250.0 * (k - 350), "move")


def test_a_descent_and_a_climb_are_the_stays_windows_under_ground_rules(
    tiny: FleetConfig,
) -> None:
    """With landing and take-off windows, the stay runs from the first descending sample to
    the first sample in cruise flight, and the record verifies: the windows are the vertical
    phases, not an extra hover before and after them (which breaks the energy beliefs)."""
    fleet = _with_windows(tiny)
    rec = recorder(fleet)
    _sitl_landing(rec)
    executed = rec.to_plan()
    timeline = executed.vehicle("uav1").timeline
    assert (timeline[0].t, timeline[0].mode, timeline[0].host) == (0.0, "dock", "D")
    assert timeline[1].mode == "move" and timeline[1].t >= 350.0  # the climb is in the stay
    model = PlanningModel.from_fleet(fleet, World.from_fleet(fleet))
    assert not verify(executed, model).kinds() & TIMELINE_KINDS  # (one UAV: no coverage)
    blind = recorder(fleet)  # the same flight without the landed states: the phases are hovers
    for s in rec.samples("uav1"):
        blind.add("uav1", s.t, s.x, s.y, s.energy_j, s.mode, s.host)
    assert ViolationKind.BELIEF in verify(blind.to_plan(), model).kinds()


def test_without_ground_rules_a_descent_is_flight(tiny: FleetConfig) -> None:
    """The paper's model lands in no time: a descent is a hover, the stay starts at touch-down."""
    rec = recorder(tiny)
    _sitl_landing(rec)
    modes = [(bp.t, bp.mode) for bp in rec.to_plan().vehicle("uav1").timeline]
    assert modes[0] == (0.0, "hover") and (35.0, "dock") in modes  # at the last air sample
