"""The continuous-model verifier: valid hand plans pass, each broken rule is named."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from planner.continuous.implementation import simulate
from planner.continuous.verify import VerificationReport, ViolationKind, verify
from planner.model.plan import Breakpoint, Mode, Plan, VehiclePlan
from planner.model.problem import PlanningModel, PlanningProblem
from planner.model.world import World
from tests.paths import DATA
from vehicle_models.fleet import FleetConfig, parse_fleet
from vehicle_models.power import UavPowerCurve

D = (100.0, 100.0)  # the depot, at the west end of road R
CORNER = (1100.0, 100.0)  # road R turns north here
NORTH = (1100.0, 600.0)  # task site s3, on the northbound leg
K = ViolationKind
PE_A = UavPowerCurve().power_w
FULL = 287_700.0


def tiny_fleet(**rules: Any) -> FleetConfig:
    data = yaml.safe_load((DATA / "tiny.yaml").read_text(encoding="utf-8"))
    data["rules"] = {**data["rules"], **rules}
    return parse_fleet(data, "tiny.yaml")


STRICT_RULES: dict[str, Any] = {
    "off_pad_landing": False,
    "landing_time_s": 30,
    "landing_energy_j": 7200,
    "takeoff_time_s": 6,
    "takeoff_energy_j": 4000,
    "ugv_charge_efficiency": 1.1,
    "ugv_max_speed_docking_mps": 1.0,
    "ugv_max_speed_charging_mps": 3.0,
    "single_pad_operations": True,
}


@pytest.fixture(scope="module")
def tiny() -> tuple[FleetConfig, World]:
    fleet = tiny_fleet()
    return fleet, World.from_fleet(fleet)


@pytest.fixture(scope="module")
def strict() -> tuple[FleetConfig, World]:
    fleet = tiny_fleet(**STRICT_RULES)
    return fleet, World.from_fleet(fleet)


def bp(
    t: float, xy: tuple[float, float], mode: Mode, host: str | None = None, **kw: Any
) -> Breakpoint:
    return Breakpoint(t=t, x=xy[0], y=xy[1], mode=mode, host=host, **kw)


def vp(vid: str, *bps: Breakpoint, energy: float | None = None) -> VehiclePlan:
    kind = "ugv" if vid.startswith("ugv") else "uav"
    e0 = energy if energy is not None else (25_010_000.0 if kind == "ugv" else FULL)
    return VehiclePlan(vid, kind, e0, tuple(bps))


def parked(vid: str, host: str = "D", end: float = 400.0) -> VehiclePlan:
    return vp(vid, bp(0, D, "dock", host), bp(end, D, "end"))


def base_vehicles() -> dict[str, VehiclePlan]:
    """ugv1 drives to the corner carrying uav1, which flies to s3 and back; two UAVs stay at D."""
    return {
        "ugv1": vp("ugv1", bp(0, D, "move"), bp(250, CORNER, "wait"), bp(400, CORNER, "end")),
        "uav1": vp(
            "uav1",
            bp(0, D, "dock", "ugv1"),
            bp(250, CORNER, "move"),
            bp(300, NORTH, "move"),
            bp(350, CORNER, "dock", "ugv1"),
            bp(400, CORNER, "end"),
            energy=150_000.0,
        ),
        "uav2": parked("uav2"),
        "uav3": parked("uav3"),
    }


def plan_of(vehicles: dict[str, VehiclePlan], world: World, **kw: Any) -> Plan:
    fields: dict[str, Any] = {"mission_time_s": 400.0, "coverage_time_s": 295.0, **kw}
    return Plan(
        "tiny",
        39.5,
        -76.7,
        world.task_sites,
        tuple(vehicles.values()),
        fields["mission_time_s"],
        fields["coverage_time_s"],
    )


def check(world_of: tuple[FleetConfig, World], **changes: VehiclePlan) -> VerificationReport:
    fleet, world = world_of
    return verify(
        plan_of({**base_vehicles(), **changes}, world), PlanningModel.from_fleet(fleet, world)
    )


def test_valid_hand_plan_passes(tiny: tuple[FleetConfig, World]) -> None:
    """The base plan satisfies every rule; its times are the hand-computed ones."""
    report = check(tiny)
    assert report.ok, report.violations
    assert report.violations == ()
    assert report.coverage_time_s == pytest.approx(295.0)
    assert report.visit_times == pytest.approx({"s1": 112.5, "s2": 237.5, "s3": 295.0})
    assert report.mission_time_s == 400.0
    assert report.summary().startswith("feasible")


def test_too_fast(tiny: tuple[FleetConfig, World]) -> None:
    """500 m in 20 s (25 m/s) exceeds the UAV's 16 m/s."""
    v = base_vehicles()["uav1"]
    tl = v.timeline
    fast = replace(v, timeline=(*tl[:2], replace(tl[2], t=270.0), *tl[3:]))
    fleet, world = tiny
    plan = plan_of({**base_vehicles(), "uav1": fast}, world, coverage_time_s=268.0)
    report = verify(plan, PlanningModel.from_fleet(fleet, world))
    assert report.kinds() == {K.SPEED}
    assert report.violations[0].t == 250.0
    assert report.summary().startswith("infeasible (1 violations: SPEED x1)")


def test_speed_tolerance_is_one_centimetre(tiny: tuple[FleetConfig, World]) -> None:
    """A move 5 mm longer than max speed allows passes; 2 cm longer fails."""
    fleet, world = tiny
    for extra, ok in ((0.005, True), (0.02, False)):
        far = (D[0] + 1600 + extra, D[1])
        uav = vp("uav2", bp(0, D, "move"), bp(100, far, "move"), bp(200, D, "end"))
        plan = plan_of({**base_vehicles(), "uav2": uav}, world)
        assert (K.SPEED in verify(plan, PlanningModel.from_fleet(fleet, world)).kinds()) is not ok


def test_off_road_corner_cut(tiny: tuple[FleetConfig, World]) -> None:
    """A UGV segment whose ends are both on the road but which cuts the corner is off-road."""
    _, world = tiny
    a, b = (600.0, 100.0), (1100.0, 600.0)
    assert world.roads.distance_to_road(*a) == 0.0
    assert world.roads.distance_to_road(*b) == 0.0
    ugv = vp("ugv1", bp(0, D, "move"), bp(125, a, "move"), bp(325, b, "wait"), bp(400, b, "end"))
    report = check(tiny, ugv1=ugv)
    assert K.OFF_ROAD in report.kinds()
    assert [x.t for x in report.violations if x.kind is K.OFF_ROAD] == [125.0]


def test_ugv_following_the_bend_stays_on_road(tiny: tuple[FleetConfig, World]) -> None:
    """A UGV 9 m beside the road, along both legs of the bend, is on the road (10 m tolerance)."""
    ugv = vp(
        "ugv1",
        bp(0, (100, 109), "move"),
        bp(250, (1091, 109), "move"),
        bp(350, (1091, 500), "end"),
    )
    uav1 = parked("uav1")
    report = check(tiny, ugv1=ugv, uav1=uav1)
    assert K.OFF_ROAD not in report.kinds()


def test_empty_battery(tiny: tuple[FleetConfig, World]) -> None:
    """Hovering 400 s on 50 kJ runs the battery flat at 50 kJ / Pe_a(0)."""
    uav = vp("uav2", bp(0, D, "hover"), bp(400, D, "end"), energy=50_000.0)
    report = check(tiny, uav2=uav)
    assert report.kinds() == {K.ENERGY}
    (violation,) = report.violations
    assert violation.vehicle == "uav2"
    assert violation.t == pytest.approx(50_000.0 / PE_A(0.0), abs=1e-3)
    assert report.min_energy_j["uav2"] == pytest.approx(50_000.0 - 400 * PE_A(0.0))


def test_reserve_is_enforced() -> None:
    """With a 20 % reserve, a UAV ending at 15 % of capacity violates it."""
    data = yaml.safe_load((DATA / "tiny.yaml").read_text(encoding="utf-8"))
    data["planner"] = {"reserve_fraction": 0.2}
    fleet = parse_fleet(data)
    world = World.from_fleet(fleet)
    uav = vp("uav2", bp(0, D, "landed"), bp(400, D, "end"), energy=0.15 * FULL)
    report = verify(
        plan_of({**base_vehicles(), "uav2": uav}, world), PlanningModel.from_fleet(fleet, world)
    )
    assert report.kinds() == {K.ENERGY}


def test_missed_site(tiny: tuple[FleetConfig, World]) -> None:
    """If uav1 never flies north, s3 is missed."""
    uav = vp("uav1", bp(0, D, "dock", "ugv1"), bp(400, CORNER, "end"))
    fleet, world = tiny
    plan = plan_of({**base_vehicles(), "uav1": uav}, world, coverage_time_s=None)
    report = verify(plan, PlanningModel.from_fleet(fleet, world))
    assert report.kinds() == {K.SITE_MISSED}
    assert "s3" in report.violations[0].message
    assert report.coverage_time_s is None


def test_three_uavs_on_two_pads(tiny: tuple[FleetConfig, World]) -> None:
    """Three UAVs riding a UGV with two pads exceed its pad count."""
    riders = {u: vp(u, bp(0, D, "dock", "ugv1"), bp(400, CORNER, "end")) for u in ("uav2", "uav3")}
    report = check(tiny, **riders)
    assert report.kinds() == {K.PAD_CAPACITY}
    (violation,) = report.violations
    assert violation.vehicle == "ugv1" and violation.t == 0.0
    assert violation.message.startswith("3 UAVs")


def test_depot_pads_are_counted(tiny: tuple[FleetConfig, World]) -> None:
    """Two UAVs at a depot with one UAV pad exceed it."""
    data = yaml.safe_load((DATA / "tiny.yaml").read_text(encoding="utf-8"))
    data["depots"][0]["uav_pads"] = 1
    fleet = parse_fleet(data)
    world = World.from_fleet(fleet)
    report = verify(plan_of(base_vehicles(), world), PlanningModel.from_fleet(fleet, world))
    assert report.kinds() == {K.PAD_CAPACITY}
    assert report.violations[0].vehicle == "D"


def test_dock_away_from_host(tiny: tuple[FleetConfig, World]) -> None:
    """A UAV that docks on the UGV 200 m away from it is not docked."""
    v = base_vehicles()["uav1"]
    away = replace(v, timeline=(replace(v.timeline[0], x=300.0), *v.timeline[1:]))
    report = check(tiny, uav1=away)
    assert report.kinds() == {K.DOCK_POSITION}
    assert report.violations[0].t == 0.0


def test_dock_away_from_depot(tiny: tuple[FleetConfig, World]) -> None:
    """A depot dock starting 200 m from the depot is rejected (and so is ending there)."""
    uav = vp("uav2", bp(0, D, "move"), bp(20, (300, 100), "dock", "D"), bp(400, (300, 100), "end"))
    report = check(tiny, uav2=uav)
    assert report.kinds() == {K.DOCK_POSITION, K.END_STATE}


def test_unknown_host(tiny: tuple[FleetConfig, World]) -> None:
    """Docking on an id that is neither a UGV nor a depot is an unknown host."""
    report = check(tiny, uav2=parked("uav2", host="nowhere"))
    assert report.kinds() == {K.UNKNOWN_HOST}


def test_end_in_the_middle_of_nowhere(tiny: tuple[FleetConfig, World]) -> None:
    """A UAV must end at a depot or on a UGV."""
    v = base_vehicles()["uav1"]
    lost = replace(v, timeline=(*v.timeline[:3], bp(400, (1500, 1500), "end")))
    report = check(tiny, uav1=lost)
    assert report.kinds() == {K.END_STATE}


def test_stationary_segment_that_moves(tiny: tuple[FleetConfig, World]) -> None:
    """A depot dock whose ends are 20 m apart moves, though both ends are within the dock radius."""
    uav = vp("uav2", bp(0, D, "dock", "D"), bp(400, (120, 100), "end"))
    assert check(tiny, uav2=uav).kinds() == {K.STATIONARY}


@pytest.mark.parametrize(
    ("mission", "coverage", "ok"),
    [(400.0, 295.0, True), (400.4, 295.4, True), (500.0, 295.0, False), (400.0, 300.0, False)],
)
def test_stated_times(
    tiny: tuple[FleetConfig, World], mission: float, coverage: float, ok: bool
) -> None:
    """Mission and coverage times must match the simulation within 0.5 s."""
    fleet, world = tiny
    plan = plan_of(base_vehicles(), world, mission_time_s=mission, coverage_time_s=coverage)
    report = verify(plan, PlanningModel.from_fleet(fleet, world))
    assert report.kinds() == (set() if ok else {K.TIMES})


@pytest.mark.parametrize(("excess", "ok"), [(0.0, True), (0.009, True), (0.02, False)])
def test_belief_above_simulation(tiny: tuple[FleetConfig, World], excess: float, ok: bool) -> None:
    """A breakpoint energy belief may exceed the simulated energy by at most 1 % (+1 J)."""
    v = base_vehicles()["uav1"]
    actual = 150_000.0 + 310.8 * 250  # charged on ugv1 from t = 0 to 250, below the knee
    believed = replace(v.timeline[1], energy_j=actual * (1 + excess))
    uav = replace(v, timeline=(v.timeline[0], believed, *v.timeline[2:]))
    report = check(tiny, uav1=uav)
    assert report.kinds() == (set() if ok else {K.BELIEF})


def test_vehicles_match_the_fleet(tiny: tuple[FleetConfig, World]) -> None:
    """A missing fleet vehicle, an extra one, or one of the wrong type are reported."""
    fleet, world = tiny
    vehicles = base_vehicles()
    del vehicles["uav3"]
    vehicles["uav9"] = parked("uav9")
    vehicles["uav2"] = VehiclePlan("uav2", "ugv", 1e6, (bp(0, D, "wait"), bp(400, D, "end")))
    report = verify(plan_of(vehicles, world), PlanningModel.from_fleet(fleet, world))
    assert report.kinds() == {K.VEHICLES}
    assert {x.vehicle for x in report.violations} == {"uav3", "uav9", "uav2"}


def test_start_away_from_fleet_start_is_allowed(tiny: tuple[FleetConfig, World]) -> None:
    """Replanning starts from live states: a UAV starting elsewhere is not a violation."""
    uav = vp("uav2", bp(0, (500, 900), "move"), bp(100, D, "dock", "D"), bp(400, D, "end"))
    assert check(tiny, uav2=uav).ok


def test_landed_off_pad_under_strict_rules(
    tiny: tuple[FleetConfig, World], strict: tuple[FleetConfig, World]
) -> None:
    """arl-strict forbids landing off-pad; the paper's rules allow it."""
    uav = vp(
        "uav2",
        bp(0, D, "move"),
        bp(50, (500, 400), "landed"),
        bp(350, (500, 400), "move"),
        bp(400, D, "end"),
    )
    assert not [x for x in check(tiny, uav2=uav).violations if x.vehicle == "uav2"]
    mine = [x for x in check(strict, uav2=uav).violations if x.vehicle == "uav2"]
    assert [x.kind for x in mine] == [K.LANDING]
    assert "off-pad" in mine[0].message


def test_ground_segment_too_short_for_landing_and_takeoff(
    strict: tuple[FleetConfig, World],
) -> None:
    """arl-strict: a 20 s touch-and-go at the depot cannot fit a 30 s landing and a 6 s take-off."""
    uav = vp(
        "uav2",
        bp(0, D, "dock", "D"),
        bp(100, D, "move"),
        bp(150, (500, 400), "move"),
        bp(200, D, "dock", "D"),
        bp(220, D, "move"),
        bp(270, (500, 400), "move"),
        bp(320, D, "dock", "D"),
        bp(400, D, "end"),
    )
    mine = [x for x in check(strict, uav2=uav).violations if x.vehicle == "uav2"]
    assert [(x.kind, x.t) for x in mine] == [(K.LANDING, 200.0)]


def test_single_pad_operations(strict: tuple[FleetConfig, World]) -> None:
    """arl-strict: two UAVs landing at the depot within the same 30 s overlap."""

    def trip(vid: str, land: float) -> VehiclePlan:
        leave = land - 100  # take-offs are as far apart as the landings
        return vp(
            vid,
            bp(0, D, "dock", "D"),
            bp(leave, D, "move"),
            bp(leave + 50, (500, 400), "move"),
            bp(land, D, "dock", "D"),
            bp(400, D, "end"),
        )

    report = check(strict, uav2=trip("uav2", 200.0), uav3=trip("uav3", 210.0))
    overlaps = [x for x in report.violations if "overlaps" in x.message]
    assert [x.t for x in overlaps] == [210.0]
    apart = check(strict, uav2=trip("uav2", 200.0), uav3=trip("uav3", 240.0))
    assert not [x for x in apart.violations if x.vehicle in ("uav2", "uav3")]


def test_ugv_too_fast_while_a_uav_takes_off(strict: tuple[FleetConfig, World]) -> None:
    """arl-strict: uav1 takes off from ugv1 while ugv1 still drives at 4 m/s."""
    report = check(strict)
    slow = [x for x in report.violations if x.kind is K.LANDING]
    assert [(x.vehicle, x.t) for x in slow] == [("uav1", 244.0)]


@pytest.mark.parametrize("first", ["move", "dock"])
def test_a_uav_standing_at_the_start_stands_its_take_off_window(
    strict: tuple[FleetConfig, World], tiny: tuple[FleetConfig, World], first: str
) -> None:
    """From a start on depot D, a plan flying uav2 from t = 0 takes off for free (the file
    alone reads it as already airborne); standing 6 s on D first is a take-off."""
    lift = 0.0 if first == "move" else 6.0
    pad = (bp(0, D, "dock", "D"),) if first == "dock" else ()
    uav2 = vp(
        "uav2",
        *pad,
        bp(lift, D, "move"),
        bp(lift + 50, (500, 400), "move"),
        bp(200, D, "dock", "D"),
        bp(400, D, "end"),
    )
    for rules, fleet_world in (("strict", strict), ("paper", tiny)):
        fleet, world = fleet_world
        plan = plan_of({**base_vehicles(), "uav2": uav2}, world)
        start = PlanningProblem.from_fleet(fleet, world).start
        found = [
            x
            for x in verify(plan, PlanningModel.from_fleet(fleet, world), start).violations
            if "at the start" in x.message
        ]
        assert [(x.vehicle, x.t) for x in found] == (
            [("uav2", 0.0)] if (rules, first) == ("strict", "move") else []
        )
        # Without the start state the file is read as it stands.
        assert not [
            x
            for x in verify(plan, PlanningModel.from_fleet(fleet, world)).violations
            if "at the start" in x.message
        ]


def test_verify_never_raises_on_a_nonsense_plan(tiny: tuple[FleetConfig, World]) -> None:
    """A plan that breaks everything at once yields a report, not an exception."""
    fleet, world = tiny
    junk = {
        "ugv1": vp("ugv1", bp(0, (1900, 1900), "move"), bp(1, (0, 0), "end"), energy=1.0),
        "uav1": vp("uav1", bp(0, (-50, 3000), "dock", "uav2"), bp(5, (9, 9), "end"), energy=-5.0),
        "uav2": vp("uav2", bp(0, D, "landed"), bp(1e6, D, "end")),
    }
    report = verify(
        plan_of(junk, world, coverage_time_s=None), PlanningModel.from_fleet(fleet, world)
    )
    assert not report.ok
    assert {
        K.SPEED,
        K.OFF_ROAD,
        K.OUT_OF_MAP,
        K.UNKNOWN_HOST,
        K.CAPACITY,
        K.ENERGY,
    } <= report.kinds()


# Property: the verifier's energy is the hand-integrated sum of the power curve ----------

SOLO = {
    "scenario": "solo",
    "origin": {"lat": 39.5, "lon": -76.7},
    "map": {"x_min": 0, "x_max": 3000, "y_min": 0, "y_max": 3000},
    "roads": [{"id": "R", "points": [[1500, 1500], [1600, 1500]]}],
    "depots": [{"id": "D", "x": 1500, "y": 1500}],
    "task_sites": [],
    "vehicles": [
        {"id": "uav1", "type": "uav", "start": "D", "battery_j": FULL, "max_speed_mps": 16}
    ],
}

coords = st.floats(0.0, 3000.0, allow_nan=False)
legs = st.lists(
    st.tuples(coords, coords, st.floats(3.0, 16.0), st.one_of(st.just(0.0), st.floats(1.0, 120.0))),
    min_size=1,
    max_size=5,
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(legs=legs, dock_s=st.floats(1.0, 600.0))
def test_min_energy_is_the_hand_integrated_sum(
    legs: list[tuple[float, float, float, float]], dock_s: float
) -> None:
    """For random waypoint flights docking at a depot, min energy = E0 - sum Pe_a(v) dt - hover."""
    fleet = parse_fleet(SOLO)
    world = World.from_fleet(fleet)
    here, t, used = (1500.0, 1500.0), 0.0, 0.0
    timeline: list[Breakpoint] = []
    targets = [*((x, y, v, h) for x, y, v, h in legs), (1500.0, 1500.0, 16.0, 0.0)]
    for x, y, v, hover in targets:
        dt = max(math.dist(here, (x, y)) / v, 1.0)
        timeline.append(bp(t, here, "move"))
        used += PE_A(math.dist(here, (x, y)) / dt) * dt
        t, here = t + dt, (x, y)
        if hover > 0.0:
            timeline.append(bp(t, here, "hover"))
            used += PE_A(0.0) * hover
            t += hover
    assume(used < FULL)
    timeline += [bp(t, here, "dock", "D"), bp(t + dock_s, here, "end")]
    plan = Plan("solo", 39.5, -76.7, (), (vp("uav1", *timeline),), t + dock_s, 0.0)
    report = verify(plan, PlanningModel.from_fleet(fleet, world))
    assert report.ok, report.violations
    assert report.min_energy_j["uav1"] == pytest.approx(FULL - used, rel=1e-9, abs=1e-6)


def test_plan_file_fixture_verifies(tiny: tuple[FleetConfig, World]) -> None:
    """The stored plan file (the base plan through `Plan.save`, rounded to mm) verifies."""
    fleet, world = tiny
    plan = Plan.load(DATA / "tiny-plan.json")
    assert plan == Plan.loads(plan_of(base_vehicles(), world).dumps())
    report = verify(plan, PlanningModel.from_fleet(fleet, world))
    assert report.ok, report.violations
    assert report.coverage_time_s == pytest.approx(295.0)


times = st.lists(st.floats(0.5, 500.0), min_size=1, max_size=6).map(
    lambda gaps: [sum(gaps[:i]) for i in range(len(gaps) + 1)]
)
points = st.tuples(st.floats(-500.0, 2500.0), st.floats(-500.0, 2500.0))
hosts = st.sampled_from(["D", "ugv1", "uav2", "nowhere"])


@st.composite
def timelines(draw: st.DrawFn, vid: str) -> VehiclePlan:
    ts = draw(times)
    modes = ["move", "wait"] if vid.startswith("ugv") else ["move", "hover", "landed", "dock"]
    bps = [
        bp(t, draw(points), m := draw(st.sampled_from(modes)), draw(hosts) if m == "dock" else None)
        for t in ts[:-1]
    ]
    energy = draw(st.floats(-10.0, 3e7))
    return vp(vid, *bps, bp(ts[-1], draw(points), "end"), energy=energy)


@settings(max_examples=80, deadline=None)
@given(
    ugv=timelines("ugv1"),
    uav1=timelines("uav1"),
    uav2=timelines("uav2"),
    rules=st.sampled_from([{}, STRICT_RULES]),
    probe=st.floats(0.0, 4000.0),
)
def test_verify_never_raises_on_random_plans(
    ugv: VehiclePlan, uav1: VehiclePlan, uav2: VehiclePlan, rules: dict[str, Any], probe: float
) -> None:
    """Any well-formed plan gets a report (and a state at any time), never an exception."""
    fleet = tiny_fleet(**rules)
    world = World.from_fleet(fleet)
    plan = plan_of({"ugv1": ugv, "uav1": uav1, "uav2": uav2}, world, coverage_time_s=None)
    report = verify(plan, PlanningModel.from_fleet(fleet, world))
    assert report.ok == (not report.violations)
    assert K.VEHICLES in report.kinds()  # uav3 is missing from every random plan
    state = simulate(plan, PlanningModel.from_fleet(fleet, world)).state_at(probe)
    assert {v.id for v in state.vehicles} == {"ugv1", "uav1", "uav2"}
