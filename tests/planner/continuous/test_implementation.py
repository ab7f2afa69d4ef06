"""The implementation zeta(t) of hand-built plans on the reference fleets."""

from __future__ import annotations

import math

import pytest

from planner.continuous.implementation import Simulation, simulate
from planner.model.plan import Breakpoint, Mode, Plan, VehiclePlan
from planner.model.problem import PlanningModel
from planner.model.world import World
from tests.paths import CONFIGS
from vehicle_models.fleet import FleetConfig, load_fleet
from vehicle_models.power import UavPowerCurve, UgvPowerCurve

B = (1010.0, 13400.0)  # depot B, the base of both reference fleets
A = (6800.0, 19090.0)  # depot A: no UAV charging under arl-strict
ROAD_B1 = (1360.0, 12250.0)  # the first vertex of arm B after depot B
PE_A = UavPowerCurve().power_w
PE_G = UgvPowerCurve().power_w
FULL_UAV = 287_700.0
FULL_UGV = 25_010_000.0


@pytest.fixture(scope="session")
def paper() -> tuple[FleetConfig, World]:
    fleet = load_fleet(CONFIGS / "fleet.yaml")
    return fleet, World.from_fleet(fleet)


@pytest.fixture(scope="session")
def strict() -> tuple[FleetConfig, World]:
    fleet = load_fleet(CONFIGS / "arl-strict.yaml")
    return fleet, World.from_fleet(fleet)


def bp(t: float, xy: tuple[float, float], mode: Mode, host: str | None = None) -> Breakpoint:
    return Breakpoint(t=t, x=xy[0], y=xy[1], mode=mode, host=host)


def vehicle(vid: str, energy: float, *bps: Breakpoint) -> VehiclePlan:
    return VehiclePlan(vid, "ugv" if vid.startswith("ugv") else "uav", energy, tuple(bps))


def run(world_of: tuple[FleetConfig, World], *vehicles: VehiclePlan) -> Simulation:
    fleet, world = world_of
    end = max(v.end_time for v in vehicles)
    plan = Plan("test", 39.5, -76.7, (), tuple(vehicles), end, None)
    return simulate(plan, PlanningModel.from_fleet(fleet, world))


def east(d: float) -> tuple[float, float]:
    return (B[0] + d, B[1])


def along_b(fraction: float) -> tuple[float, float]:
    return (B[0] + fraction * (ROAD_B1[0] - B[0]), B[1] + fraction * (ROAD_B1[1] - B[1]))


def test_move_costs_airpower_times_duration(paper: tuple[FleetConfig, World]) -> None:
    """A UAV moving 4800 m in 300 s uses Pe_a(16) * 300 J (Eq. airpower)."""
    uav = vehicle("uav1", FULL_UAV, bp(0, B, "move"), bp(300, east(4800), "end"))
    sim = run(paper, uav)
    assert sim.energy_at("uav1", 300) == pytest.approx(FULL_UAV - PE_A(16.0) * 300, abs=1e-6)
    assert sim.energy_at("uav1", 150) == pytest.approx(FULL_UAV - PE_A(16.0) * 150, abs=1e-6)
    assert sim.min_energy_j["uav1"] == pytest.approx(FULL_UAV - PE_A(16.0) * 300, abs=1e-6)
    assert sim.position_at("uav1", 75) == pytest.approx(east(1200))


def test_hover_costs_pe0_and_landed_costs_nothing(paper: tuple[FleetConfig, World]) -> None:
    """Hover drains Pe_a(0) (about 241 W); landed off-pad drains 0 W."""
    uav = vehicle("uav1", FULL_UAV, bp(0, B, "hover"), bp(100, B, "landed"), bp(400, B, "end"))
    sim = run(paper, uav)
    assert PE_A(0.0) == pytest.approx(241.08, abs=0.01)
    assert sim.energy_at("uav1", 100) == pytest.approx(FULL_UAV - PE_A(0.0) * 100, abs=1e-6)
    assert sim.energy_at("uav1", 400) == sim.energy_at("uav1", 100)


def test_depot_charging_below_the_knee_is_constant_power(paper: tuple[FleetConfig, World]) -> None:
    """Charging at a depot from 50 % for 100 s gains 310.8 * 100 J."""
    uav = vehicle("uav1", FULL_UAV / 2, bp(0, B, "dock", "B"), bp(100, B, "end"))
    sim = run(paper, uav)
    assert sim.energy_at("uav1", 100) == pytest.approx(FULL_UAV / 2 + 310.8 * 100, abs=1e-6)


def test_charging_across_the_knee_follows_the_exponential_tail(
    paper: tuple[FleetConfig, World],
) -> None:
    """From 260 kJ, 300 s of charging reach the knee at 310.8 W, then approach capacity."""
    fleet, _ = paper
    uav = vehicle("uav1", 260_000.0, bp(0, B, "dock", "B"), bp(300, B, "end"))
    sim = run(paper, uav)
    to_knee = (270_400.0 - 260_000.0) / 310.8
    k = 17.965e-3  # Eq. (aircharge): 17.965 W per kJ below capacity
    expected = FULL_UAV - (FULL_UAV - 270_400.0) * math.exp(-k * (300 - to_knee))
    assert sim.energy_at("uav1", 300) == pytest.approx(expected, rel=1e-4)
    curve = fleet.uav_spec(fleet.vehicle("uav1")).charge
    assert sim.energy_at("uav1", 300) == pytest.approx(curve.energy_after(260_000.0, 300), abs=1e-6)


def test_charging_never_exceeds_capacity(paper: tuple[FleetConfig, World]) -> None:
    """A docked UAV's charge is capped at its capacity (plan-format rule 1)."""
    uav = vehicle("uav1", FULL_UAV, bp(0, B, "dock", "B"), bp(3000, B, "end"))
    assert run(paper, uav).energy_at("uav1", 3000) == FULL_UAV


def _ride(speed: float) -> tuple[VehiclePlan, VehiclePlan, float]:
    """uav1 docked on ugv1 while ugv1 drives from depot B to the next vertex of arm B."""
    duration = math.dist(B, ROAD_B1) / speed
    ugv = vehicle("ugv1", FULL_UGV, bp(0, B, "move"), bp(duration, ROAD_B1, "end"))
    uav = vehicle("uav1", 100_000.0, bp(0, B, "dock", "ugv1"), bp(duration, ROAD_B1, "end"))
    return ugv, uav, duration


def test_docked_uav_rides_along_and_ugv_pays_its_charge(
    paper: tuple[FleetConfig, World],
) -> None:
    """A UAV docked on a moving UGV is where the UGV is; the UGV loses exactly what it gains."""
    ugv, uav, duration = _ride(4.0)
    sim = run(paper, ugv, uav)
    mid = duration / 2
    assert sim.position_at("uav1", mid) == pytest.approx(along_b(0.5))
    assert sim.position_at("uav1", mid) == sim.position_at("ugv1", mid)
    gain = sim.energy_at("uav1", duration) - 100_000.0
    assert gain == pytest.approx(310.8 * duration, abs=1e-6)
    ugv_used = FULL_UGV - sim.energy_at("ugv1", duration)
    assert ugv_used == pytest.approx(PE_G(4.0) * duration + gain, abs=1e-6)


def test_strict_efficiency_makes_the_ugv_pay_more(strict: tuple[FleetConfig, World]) -> None:
    """Under arl-strict the UGV spends 1.1 J per J delivered (at <= 3 m/s it still charges)."""
    ugv, uav, duration = _ride(2.5)
    sim = run(strict, ugv, uav)
    gain = sim.energy_at("uav1", duration) - 100_000.0
    assert gain == pytest.approx(310.8 * duration, abs=1e-6)
    ugv_used = FULL_UGV - sim.energy_at("ugv1", duration)
    assert ugv_used == pytest.approx(PE_G(2.5) * duration + 1.1 * gain, abs=1e-6)


def test_no_charging_while_the_host_drives_too_fast(strict: tuple[FleetConfig, World]) -> None:
    """Under arl-strict a UGV faster than 3 m/s charges nobody."""
    ugv, uav, duration = _ride(4.0)
    sim = run(strict, ugv, uav)
    assert sim.energy_at("uav1", duration) == 100_000.0
    assert FULL_UGV - sim.energy_at("ugv1", duration) == pytest.approx(PE_G(4.0) * duration)


def test_landing_and_takeoff_windows(strict: tuple[FleetConfig, World]) -> None:
    """arl-strict: 7.2 kJ at touchdown, 4 kJ at take-off, no charge in either window."""
    uav = vehicle(
        "uav1",
        150_000.0,
        bp(0, east(1600), "move"),
        bp(100, B, "dock", "B"),
        bp(400, B, "move"),
        bp(500, east(1600), "end"),
    )
    sim = run(strict, uav)
    arrive = 150_000.0 - PE_A(16.0) * 100
    landed = arrive - 7200
    charged = landed + 310.8 * (394 - 130)
    leave = charged - 4000
    assert sim.energy_limits("uav1", 100) == pytest.approx((arrive, landed))
    assert sim.energy_at("uav1", 130) == pytest.approx(landed)
    assert sim.energy_limits("uav1", 394) == pytest.approx((charged, leave))
    assert sim.energy_at("uav1", 400) == pytest.approx(leave)
    assert sim.energy_at("uav1", 500) == pytest.approx(leave - PE_A(16.0) * 100)
    trace = sim.energy_trace("uav1")
    assert (100, pytest.approx(landed)) in trace
    assert [t for t, _ in trace] == [0, 100, 100, 130, 394, 394, 400, 500]
    assert sim.min_energy_j["uav1"] == pytest.approx(landed)


def test_non_charging_depot_gives_nothing(strict: tuple[FleetConfig, World]) -> None:
    """Under arl-strict depot A has no UAV charger: a UAV docked there keeps its energy."""
    uav = vehicle("uav1", 100_000.0, bp(0, A, "dock", "A"), bp(600, A, "end"))
    assert run(strict, uav).energy_at("uav1", 600) == 100_000.0


def test_state_at_breakpoints_is_the_breakpoints(paper: tuple[FleetConfig, World]) -> None:
    """zeta(t) at each breakpoint has the breakpoint's position and the hand-integrated energy."""
    legs: list[tuple[float, tuple[float, float], Mode]] = [
        (0, B, "move"),
        (200, east(3000), "hover"),
        (260, east(3000), "move"),
        (460, B, "dock"),
        (560, B, "end"),
    ]
    e1 = FULL_UAV - PE_A(15.0) * 200
    e2 = e1 - PE_A(0.0) * 60
    e3 = e2 - PE_A(15.0) * 200
    energies = [FULL_UAV, e1, e2, e3, e3 + 310.8 * 100]
    bps = [bp(t, xy, mode, "B" if mode == "dock" else None) for t, xy, mode in legs]
    uav = vehicle("uav1", FULL_UAV, *bps)
    sim = run(paper, uav)
    for b, energy in zip(uav.timeline, energies, strict=True):
        state = sim.state_at(b.t).vehicle("uav1")
        assert state.position == pytest.approx((b.x, b.y))
        assert state.energy_j == pytest.approx(energy, abs=1e-6)
    assert sim.state_at(100).vehicle("uav1").airborne
    assert sim.state_at(500).vehicle("uav1").host == "B"
    assert not sim.state_at(500).vehicle("uav1").airborne


def test_uav_that_ended_on_a_ugv_stays_on_it(paper: tuple[FleetConfig, World]) -> None:
    """A UAV whose plan ends docked on a UGV rides along, and counts as docked, after its end."""
    ugv, _, duration = _ride(4.0)
    at_100s = along_b(400 / math.dist(B, ROAD_B1))
    short = vehicle("uav1", 100_000.0, bp(0, B, "dock", "ugv1"), bp(100, at_100s, "end"))
    sim = run(paper, ugv, short)
    t = duration * 0.75
    assert sim.position_at("uav1", t) == sim.position_at("ugv1", t)
    assert sim.state_at(t).vehicle("ugv1").docked == 1
    assert sim.energy_at("uav1", t) == sim.energy_at("uav1", 100)
    assert sim.mission_time_s == pytest.approx(duration)


def test_visit_time_is_exact_on_a_straight_segment(paper: tuple[FleetConfig, World]) -> None:
    """A UAV passing 30 m from a site at 10 m/s first sees it 40 m before abeam (50 m radius)."""
    _, world = paper
    site = world.task_sites[5]
    start = (site.x - 1000, site.y + 30)
    stop = (site.x + 1000, site.y + 30)
    uav = vehicle("uav1", FULL_UAV, bp(0, start, "move"), bp(200, stop, "end"))
    sim = run(paper, uav)
    assert sim.visit_times[site.id] == pytest.approx(96.0, abs=1e-9)


def test_a_site_just_outside_the_radius_is_not_visited(paper: tuple[FleetConfig, World]) -> None:
    """Passing 50.5 m from a site does not visit it."""
    _, world = paper
    site = world.task_sites[5]
    start, stop = (site.x - 1000, site.y + 50.5), (site.x + 1000, site.y + 50.5)
    uav = vehicle("uav1", FULL_UAV, bp(0, start, "move"), bp(200, stop, "end"))
    assert site.id not in run(paper, uav).visit_times


def test_mission_and_coverage_times(paper: tuple[FleetConfig, World]) -> None:
    """Mission time is the last end; coverage is None until every plan site is visited."""
    fleet, world = paper
    ugv, uav, duration = _ride(4.0)
    at_b = tuple(s for s in world.task_sites if math.dist((s.x, s.y), B) < 1.0)
    assert len(at_b) == 1
    plan = Plan("t", 39.5, -76.7, at_b, (ugv, uav), duration, None)
    sim = simulate(plan, PlanningModel.from_fleet(fleet, world))
    assert sim.mission_time_s == pytest.approx(duration)
    assert sim.coverage_time_s == 0.0  # the site at depot B, where both start
    plan_far = Plan("t", 39.5, -76.7, world.task_sites, (ugv, uav), duration, None)
    assert simulate(plan_far, PlanningModel.from_fleet(fleet, world)).coverage_time_s is None


def test_negative_time_is_rejected(paper: tuple[FleetConfig, World]) -> None:
    """Asking for zeta(t) before t = 0 is an error, not an extrapolation."""
    uav = vehicle("uav1", FULL_UAV, bp(0, B, "hover"), bp(10, B, "end"))
    with pytest.raises(ValueError, match="time"):
        run(paper, uav).state_at(-1.0)
