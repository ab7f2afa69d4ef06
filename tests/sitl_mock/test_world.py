"""The pure simulation: kinematics, the paper's energy curves, docking, pads, forced landing."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl_mock.world import EventKind, LandedState, World
from tests.sitl_mock.helpers import fleet_config, uav, ugv
from vehicle_models.power import ChargeCurve, UavPowerCurve, UgvPowerCurve

PE_A = UavPowerCurve()
PE_G = UgvPowerCurve()


def run_until(world: World, done: object, dt: float = 0.1, limit_s: float = 5000.0) -> None:
    """Step until `done()` holds; fail the test if it never does within `limit_s`."""
    assert callable(done)
    end = world.t + limit_s
    while not done():
        assert world.t < end, "condition not reached in simulated time"
        world.step(dt)


def airborne(world: World, vid: str, alt: float = 30.0) -> None:
    world.takeoff(vid, alt)
    run_until(world, lambda: world.vehicles[vid].landed_state == LandedState.IN_AIR)


@pytest.mark.parametrize("dt", [0.05, 0.5, 7.0])
def test_five_km_leg_at_16_mps_costs_pe_a_16_times_t(dt: float) -> None:
    """A 5 km leg at 16 m/s consumes Pe_a(16) * 312.5 s, whatever the step size."""
    world = World(fleet_config())
    airborne(world, "uav1")
    v = world.vehicles["uav1"]
    e0, x0 = v.energy_j, v.x
    world.goto("uav1", x0 + 5000.0, v.y, v.z, 16.0)
    legs = math.ceil(312.5 / dt)
    for _ in range(legs):
        world.step(dt)
    assert v.x == pytest.approx(x0 + 5000.0)
    hover_tail = legs * dt - 312.5
    expected = PE_A.power_w(16.0) * 312.5 + PE_A.hover_w() * hover_tail
    assert e0 - v.energy_j == pytest.approx(expected, rel=1e-9)
    assert (e0 - v.energy_j - PE_A.hover_w() * hover_tail) / (PE_A.power_w(16) * 312.5) == (
        pytest.approx(1.0, rel=0.01)
    )


def test_speed_is_capped_by_the_vehicle_max() -> None:
    """A goto faster than max_speed_mps flies at max_speed_mps."""
    world = World(fleet_config())
    airborne(world, "uav1")
    v = world.vehicles["uav1"]
    world.goto("uav1", v.x + 1000, v.y, v.z, 40.0)
    world.step(1.0)
    assert v.ground_speed_mps == pytest.approx(16.0)


def test_hover_draws_pe_a_0_and_landed_draws_nothing() -> None:
    """Hovering costs Pe_a(0) per second; a landed, disarmed UAV spends nothing."""
    cfg = fleet_config(vehicles=[uav("uav1", {"x": 500, "y": 500})], depots=[])
    world = World(cfg)
    v = world.vehicles["uav1"]
    e0 = v.energy_j
    world.step(100.0)
    assert v.energy_j == e0 and v.power_w == 0.0
    airborne(world, "uav1", 10.0)
    e1 = v.energy_j
    world.step(60.0)
    assert e1 - v.energy_j == pytest.approx(PE_A.hover_w() * 60.0)


def test_uav_on_a_depot_charges_from_half_at_310_8_w() -> None:
    """A UAV landed on a charging depot at 50 % gains 310.8 W (below the knee)."""
    world = World(fleet_config(vehicles=[uav("uav1", initial_energy_j=287700 / 2)]))
    v = world.vehicles["uav1"]
    world.step(100.0)
    assert v.energy_j - 287700 / 2 == pytest.approx(310.8 * 100.0)
    assert v.charging and v.charge_power_w == pytest.approx(310.8)
    assert v.power_w == pytest.approx(-310.8)


def test_charging_follows_the_tail_above_the_knee_and_never_overfills() -> None:
    """Above the knee the gain follows ChargeCurve.energy_after and stays below capacity."""
    world = World(fleet_config(vehicles=[uav("uav1", initial_energy_j=280000)]))
    v = world.vehicles["uav1"]
    curve = ChargeCurve()
    world.step(50.0)
    assert v.energy_j == pytest.approx(curve.energy_after(280000, 50.0))
    world.step(1e6)
    assert v.energy_j <= v.battery_j


def test_depot_without_charging_does_not_charge() -> None:
    """A depot with charges_uavs: false is just a place to land."""
    cfg = fleet_config(
        vehicles=[uav("uav1", initial_energy_j=100000)],
        depots=[{"id": "D", "x": 1000, "y": 1000, "charges_uavs": False}],
    )
    world = World(cfg)
    world.step(100.0)
    assert world.vehicles["uav1"].energy_j == 100000
    assert world.pad_holders("depot:D") == ["uav1"]  # it still stands on one of its pads


def test_depot_pads_are_first_come_first_served() -> None:
    """With uav_pads: 1 the second UAV waits and charges once the first takes off."""
    cfg = fleet_config(
        vehicles=[uav("a", initial_energy_j=100000), uav("b", initial_energy_j=100000)],
        depots=[{"id": "D", "x": 1000, "y": 1000, "uav_pads": 1}],
    )
    world = World(cfg)
    world.step(10.0)
    a, b = world.vehicles["a"], world.vehicles["b"]
    assert a.charging and not b.charging
    world.takeoff("a", 10.0)
    world.step(10.0)
    assert b.charging


def test_landing_within_dock_radius_of_a_depot_charges() -> None:
    """A UAV that lands 20 m from a depot charges; one landing 40 m away does not."""
    cfg = fleet_config(
        vehicles=[uav("near", initial_energy_j=100000), uav("far", initial_energy_j=100000)]
    )
    world = World(cfg)
    for vid, offset in (("near", 20.0), ("far", 40.0)):
        airborne(world, vid, 10.0)
        world.land(vid, 1000.0 + offset, 1000.0)
    run_until(world, lambda: all(v.on_ground for v in world.vehicles.values()))
    world.step(10.0)
    assert world.vehicles["near"].charging and not world.vehicles["far"].charging


def docked_world(n_uavs: int, **rules: object) -> World:
    cfg = fleet_config(
        vehicles=[ugv("ugv1", {"x": 5000, "y": 5000})]
        + [
            uav(f"u{i}", {"x": 5000 + 100 * (i + 1), "y": 5000}, initial_energy_j=100000)
            for i in range(n_uavs)
        ],
        rules=dict(rules) or None,
    )
    world = World(cfg)
    for i in range(n_uavs):
        airborne(world, f"u{i}", 10.0)
        world.land(f"u{i}", 5000.0, 5000.0, speed_mps=10.0)
        run_until(world, lambda i=i: world.vehicles[f"u{i}"].on_ground)
    return world


def test_docked_uav_rides_along_and_the_ugv_pays_what_it_gains() -> None:
    """Docked on a driving UGV the UAV follows it; the UGV loses Pe_g(v) t + eff * gain."""
    world = docked_world(1, ugv_charge_efficiency=1.1)
    u, g = world.vehicles["u0"], world.vehicles["ugv1"]
    assert u.docked_on == "ugv1"
    eu, eg = u.energy_j, g.energy_j
    world.goto("ugv1", 6000.0, 5000.0, 0.0, 4.0)  # 250 s at 4 m/s
    for _ in range(100):
        world.step(1.0)
    assert (u.x, u.y) == (g.x, g.y) and g.x == pytest.approx(5400.0)
    gain = u.energy_j - eu
    assert gain == pytest.approx(310.8 * 100.0)
    assert eg - g.energy_j == pytest.approx(PE_G.power_w(4.0) * 100.0 + 1.1 * gain)


def test_charging_pauses_while_the_ugv_is_too_fast() -> None:
    """With ugv_max_speed_charging_mps 3, a docked UAV does not charge while the UGV does 4 m/s."""
    world = docked_world(1, ugv_max_speed_charging_mps=3.0)
    u = world.vehicles["u0"]
    world.goto("ugv1", 6000.0, 5000.0, 0.0, 4.0)
    e = u.energy_j
    world.step(10.0)
    assert u.energy_j == e and u.docked_on == "ugv1"
    world.goto("ugv1", 6000.0, 5000.0, 0.0, 2.0)
    world.step(10.0)
    assert u.energy_j > e


def test_three_uavs_on_a_two_pad_ugv_the_third_does_not_charge() -> None:
    """Pads are first come, first served: the third UAV rides along without charging."""
    world = docked_world(3)
    world.step(10.0)
    charging = [world.vehicles[f"u{i}"].charging for i in range(3)]
    assert charging == [True, True, False]
    assert all(world.vehicles[f"u{i}"].docked_on == "ugv1" for i in range(3))
    assert world.pad_holders("ugv:ugv1") == ["u0", "u1"]
    world.takeoff("u0", 10.0)
    world.step(10.0)
    assert world.vehicles["u2"].charging


def test_empty_uav_makes_a_forced_landing_where_it_is_and_never_charges() -> None:
    """On an empty battery the UAV descends in place, says so, and does not charge there."""
    world = World(fleet_config(vehicles=[uav("uav1", initial_energy_j=PE_A.hover_w() * 20)]))
    airborne(world, "uav1", 20.0)
    v = world.vehicles["uav1"]
    world.drain_events()
    world.goto("uav1", 1000.0, 1000.0, 20.0, 0.0)
    run_until(world, lambda: v.on_ground)
    kinds = [e.kind for e in world.drain_events()]
    assert EventKind.FORCED_LANDING in kinds and EventKind.LANDED in kinds
    assert v.empty and v.stranded and (v.x, v.y) == (1000.0, 1000.0)
    world.step(100.0)
    assert v.energy_j == 0.0 and not v.charging


def test_empty_ugv_stops() -> None:
    """A UGV that runs out of energy stops where it is."""
    world = World(fleet_config(vehicles=[ugv("g", {"x": 0, "y": 0}, battery_j=10000)]))
    world.goto("g", 10000.0, 0.0, 0.0, 4.0)
    run_until(world, lambda: world.vehicles["g"].empty)
    g = world.vehicles["g"]
    x = g.x
    world.step(100.0)
    assert g.x == x and g.ground_speed_mps == 0.0 and g.energy_j == 0.0
    assert 0 < x < 10000


def test_ugv_idles_at_200_w_even_disarmed() -> None:
    """Eq. (gndpower): Pe_g(0) = 200 W at rest."""
    world = World(fleet_config(vehicles=[ugv("g", {"x": 0, "y": 0})]))
    e = world.vehicles["g"].energy_j
    world.step(10.0)
    assert e - world.vehicles["g"].energy_j == pytest.approx(2000.0)


@settings(max_examples=40, deadline=None)
@given(steps=st.lists(st.floats(min_value=0.01, max_value=20.0), min_size=1, max_size=40))
def test_leg_energy_does_not_depend_on_step_sizes(steps: list[float]) -> None:
    """Any split of the same time into steps gives the same energy (exact integration)."""
    world = World(fleet_config(depots=[], vehicles=[uav("uav1", {"x": 0, "y": 0})]))
    v = world.vehicles["uav1"]
    v.landed_state = LandedState.IN_AIR
    v.z = 30.0
    world.goto("uav1", 2000.0, 0.0, 30.0, 12.0)
    for dt in steps:
        world.step(dt)
    total = sum(steps)
    t_move = min(total, 2000.0 / 12.0)
    expected = PE_A.power_w(12.0) * t_move + PE_A.hover_w() * (total - t_move)
    assert v.battery_j - v.energy_j == pytest.approx(expected, rel=1e-9)


WINDOWS = {"landing_time_s": 30, "landing_energy_j": 7200, "takeoff_time_s": 6,
           "takeoff_energy_j": 4000}  # fmt: skip  # arl-strict's


def test_a_landing_window_charges_nothing_then_the_curve_resumes() -> None:
    """Touch-down costs landing_energy_j; the next landing_time_s charge nothing (the model's
    ground segment starts with that window, planner/implementation.py), then Eq. (aircharge)."""
    world = World(fleet_config(vehicles=[uav("uav1", initial_energy_j=150000)], rules=WINDOWS))
    v = world.vehicles["uav1"]
    airborne(world, "uav1", 10.0)
    e_air = v.energy_j
    world.land("uav1", 1000.0, 1000.0)
    run_until(world, lambda: v.on_ground, dt=0.5)
    t_down, e_down = world.t, v.energy_j
    assert e_down < e_air - 7200 and v.site == "depot:D"
    while world.t < t_down + 30.0 - 1e-9:
        world.step(0.5)
        assert v.energy_j == e_down and not v.charging
    while world.t < t_down + 90.0 - 1e-9:
        world.step(0.5)
    assert v.charging
    assert v.energy_j == pytest.approx(ChargeCurve().energy_after(e_down, 60.0))


def test_a_takeoff_waits_out_its_window_on_the_pad_without_charging() -> None:
    world = World(fleet_config(vehicles=[uav("uav1", initial_energy_j=150000)], rules=WINDOWS))
    v = world.vehicles["uav1"]
    world.step(10.0)
    assert v.charging
    e0 = v.energy_j
    world.takeoff("uav1", 20.0)
    assert v.energy_j == e0 - 4000
    while world.t < 10.0 + 6.0 - 1e-9:
        assert v.on_ground and v.z == 0.0 and world.pad_holders("depot:D") == ["uav1"]
        world.step(0.5)
        assert v.energy_j == e0 - 4000 and not v.charging
    world.step(0.5)
    assert v.landed_state == LandedState.TAKEOFF and v.z > 0.0
    assert world.pad_holders("depot:D") == []


@pytest.mark.parametrize("cancel", ["hold", "land"])
def test_a_takeoff_called_off_in_its_window_stays_and_charges_again(cancel: str) -> None:
    world = World(fleet_config(vehicles=[uav("uav1", initial_energy_j=150000)], rules=WINDOWS))
    v = world.vehicles["uav1"]
    world.takeoff("uav1", 20.0)
    world.step(2.0)
    getattr(world, cancel)("uav1")
    world.step(20.0)
    assert v.on_ground and v.z == 0.0 and v.takeoff_at_s is None
    assert v.charging
