"""The live bridge's building blocks: telemetry -> state, sites, the mock process, the CLI."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from gcs_bridge.live import planning_reserve
from gcs_bridge.livestate import MissionClock, SiteTracker, place_of, system_state
from gcs_bridge.mavlink import BatteryState, LandedState, Telemetry
from gcs_bridge.mockproc import MockProcess, parse_startup_line
from gcs_bridge.runner import DEFAULT_MOCK_SPEEDUP, BridgeOptions, resolve_speedup
from planner.model.plan import TaskSitePoint
from planner.model.problem import PlanningProblem
from tests.paths import ROOT
from vehicle_models.fleet import FleetConfig, load_fleet


def tel(vid: str, x: float, y: float, *, air: bool = False, t: float = 10.0) -> Telemetry:
    return Telemetry(
        vid,
        time_boot_s=t,
        x=x,
        y=y,
        landed_state=LandedState.IN_AIR if air else LandedState.ON_GROUND,
        battery=BatteryState(energy_j=1000.0),
    )


def test_startup_lines_parse():
    """The mock's startup line gives the vehicle id and its connection string; others do not."""
    line = "sitl-mock: uav1 sysid 1 (ArduCopter) on tcp:127.0.0.1:40123"
    assert parse_startup_line(line) == ("uav1", "tcp:127.0.0.1:40123")
    assert parse_startup_line("sitl-mock: serving 3 vehicles, speedup 50") is None


@pytest.mark.parametrize("uav_xy", [(1010.2, 13400.1), (1010.01, 13400.0), (1009.6, 13400.0)])
def test_uav_on_a_depot_where_a_ugv_stands_is_on_the_depot(mavlink_fleet: FleetConfig, uav_xy):
    """A UAV standing on depot B next to the UGV is on B's pad (the mock seats it there at the
    start), even when rounding puts it a centimetre nearer the UGV."""
    latest = {"uav1": tel("uav1", *uav_xy), "ugv1": tel("ugv1", 1010.01, 13400.0)}
    place = place_of(mavlink_fleet, latest["uav1"], latest)
    assert (place.airborne, place.host, place.host_kind) == (False, "B", "depot")
    landed_on_ugv = place_of(mavlink_fleet, latest["uav1"], latest, prefer="ugv1")
    assert landed_on_ugv.host == "ugv1"


@pytest.mark.parametrize(("dist", "host"), [(29.0, "ugv1"), (31.0, None)])
def test_ugv_host_within_the_dock_radius(mavlink_fleet: FleetConfig, dist: float, host):
    """Off the depots, a UAV on the ground is on the UGV only within the dock radius (30 m)."""
    latest = {"uav1": tel("uav1", 5000.0 + dist, 10000.0), "ugv1": tel("ugv1", 5000.0, 10000.0)}
    assert place_of(mavlink_fleet, latest["uav1"], latest).host == host


def test_system_state_puts_a_docked_uav_on_its_ugv(mavlink_fleet: FleetConfig):
    """x: a UAV on the UGV stands at the UGV's position; the UGV's flag counts it (Table I)."""
    latest = {
        "uav1": tel("uav1", 5010.0, 10000.0),
        "uav2": tel("uav2", 7000.0, 9000.0, air=True),
        "ugv1": tel("ugv1", 5000.0, 10000.0),
    }
    places = {
        "uav1": place_of(mavlink_fleet, latest["uav1"], latest),
        "uav2": place_of(mavlink_fleet, latest["uav2"], latest),
    }
    x = system_state(mavlink_fleet, latest, places)
    uav1, uav2, ugv = x.vehicle("uav1"), x.vehicle("uav2"), x.vehicle("ugv1")
    assert (uav1.x, uav1.y, uav1.host, uav1.airborne) == (5000.0, 10000.0, "ugv1", False)
    assert uav2.airborne and uav2.host is None
    assert ugv.docked == 1 and x.t == 0.0


def test_mission_clock_is_each_vehicles_own_clock_from_the_start():
    """Mission time is a vehicle's time_boot_s minus its own clock at the start."""
    clock = MissionClock()
    start = {"a": tel("a", 0, 0, t=100.0), "b": tel("b", 0, 0, t=7.0)}
    clock.start(start)
    later = {"a": tel("a", 0, 0, t=160.0), "b": tel("b", 0, 0, t=70.0)}
    assert clock.of(later["a"]) == 60.0 and clock.of(later["b"]) == 63.0
    assert clock.now(later) == 63.0


def test_sites_are_visited_within_the_radius_once():
    """A site counts as visited the first time a position comes within 50 m, by that vehicle."""
    tracker = SiteTracker([TaskSitePoint("s1", 0.0, 0.0), TaskSitePoint("s2", 500.0, 0.0)], 50.0)
    assert tracker.update("uav1", 1.0, 50.5, 0.0) == []
    assert tracker.update("uav1", 2.0, 49.9, 0.0) == ["s1"]
    assert tracker.update("uav2", 3.0, 0.0, 0.0) == []
    assert tracker.visited["s1"] == (2.0, "uav1") and not tracker.done
    assert [s.id for s in tracker.left()] == ["s2"]


def test_planning_reserve_adds_the_margin_to_the_reserve(mavlink_fleet: FleetConfig):
    """The live planner plans with the file's reserve plus the execution margin."""
    fraction = planning_reserve(mavlink_fleet, 0.12)
    problem = PlanningProblem.from_fleet(mavlink_fleet, reserve_fraction=fraction)
    uav = mavlink_fleet.vehicle("uav1")
    want = mavlink_fleet.reserve_j(uav) + 0.12 * uav.battery_j
    assert problem.agent("uav1").reserve_j == pytest.approx(want)


def test_speedup_default(mavlink_fleet: FleetConfig):
    """--speedup wins; else the file's mock.speedup if set; else 20 for the built-in mock."""
    opts = BridgeOptions(ROOT / "configs/fleet.yaml", mavlink_fleet, Path("r"))
    assert resolve_speedup(opts) == DEFAULT_MOCK_SPEEDUP
    assert resolve_speedup(replace(opts, speedup=7.0)) == 7.0
    mock = mavlink_fleet.mock.model_copy(update={"speedup": 3.0})
    mock.model_fields_set.add("speedup")
    set_in_file = mavlink_fleet.model_copy(update={"mock": mock})
    assert resolve_speedup(replace(opts, fleet=set_in_file)) == 3.0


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


SEATING = [
    # (UGV position, UGV velocity, where uav1 touches down)
    ((5000.0, 10000.0), 0.0, (5029.0, 10000.0)),  # within the dock radius: on the UGV
    ((5000.0, 10000.0), 0.0, (5031.0, 10000.0)),  # beyond it: off-pad
    ((5000.0, 10000.0), 4.0, (5020.0, 10000.0)),  # a UGV driving by takes it on board too
    ((1030.0, 13400.0), 0.0, (1022.0, 13400.0)),  # depot B 12 m away, the UGV 8 m: the UGV
    ((1030.0, 13400.0), 0.0, (1012.0, 13400.0)),  # depot B 2 m away, the UGV 18 m: the depot
    ((1010.0, 13400.0), 0.0, (1010.0, 13400.0)),  # UGV parked on the depot: the depot's pad
]


@pytest.mark.parametrize("rules", ["paper", "strict", "no depot charges"])
@pytest.mark.parametrize(("ugv_xy", "ugv_v", "spot"), SEATING)
def test_placement_agrees_with_where_the_mock_seats_a_landing_uav(
    mavlink_fleet: FleetConfig, rules: str, ugv_xy, ugv_v: float, spot
):
    """place_of decides the host the mock's world gives a UAV at touch-down (nearest, depot on a
    tie, no UGV faster than the docking speed limit; a depot that does not charge has pads)."""
    from sitl_mock import World

    fleet = mavlink_fleet
    if rules == "strict":
        strict = fleet.rules.model_copy(update={"ugv_max_speed_docking_mps": 1.0})
        fleet = fleet.model_copy(update={"rules": strict})
    if rules == "no depot charges":
        depots = [d.model_copy(update={"charges_uavs": False}) for d in fleet.depots]
        fleet = fleet.model_copy(update={"depots": depots})
    world = World(fleet)
    uav, ugv = world.vehicles["uav1"], world.vehicles["ugv1"]
    world.takeoff("uav1", 5.0)
    world.step(5.0)
    uav.x, uav.y = spot
    ugv.x, ugv.y = ugv_xy
    if ugv_v:
        world.goto("ugv1", ugv_xy[0] + 1000.0, ugv_xy[1], 0.0, ugv_v)
    world.land("uav1")
    while not uav.on_ground:
        ugv.x, ugv.y = ugv_xy  # hold the UGV where the case puts it, at its speed
        world.step(0.05)
    seated = uav.docked_on or (uav.site.split(":", 1)[1] if uav.site else None)
    latest = {
        "uav1": tel("uav1", *spot),
        "ugv1": replace(tel("ugv1", *ugv_xy), ground_speed_mps=ugv_v),
    }
    assert place_of(fleet, latest["uav1"], latest).host == seated


@pytest.mark.parametrize(
    ("uav_late", "ugv_late", "lag_s", "missed"),
    [(True, False, 400.0, True), (True, False, 200.0, False), (True, True, 400.0, False),
     (False, False, 400.0, False)],
)  # fmt: skip
def test_a_late_uav_is_not_sent_to_a_rendezvous_the_ugv_has_passed(
    mavlink_fleet: FleetConfig, uav_late: bool, ugv_late: bool, lag_s: float, missed: bool
):
    """uav1 meets the UGV at plan time 300: adopting the plan 400 s in, with uav1 starting from
    plan time 0 and the UGV from the lag (which drops its hold), would strand uav1."""
    from gcs_bridge.live import Fit, missed_rendezvous
    from gcs_bridge.missions import plan_to_missions
    from tests.gcs_bridge.test_execution import rendezvous_plan
    from vehicle_models.geo import LocalFrame

    frame = LocalFrame(mavlink_fleet.origin.lat, mavlink_fleet.origin.lon, 0.0)
    missions = plan_to_missions(rendezvous_plan(mavlink_fleet), mavlink_fleet, frame)
    fits = {
        "uav1": Fit(True, from_plan_start=uav_late),
        "uav2": Fit(True),
        "ugv1": Fit(True, from_plan_start=ugv_late),
    }
    reason = missed_rendezvous(fits, missions, lag_s)
    assert (reason is not None) == missed
    if missed:
        assert reason is not None and reason.startswith("uav1 would meet ugv1 at plan time 300")


def test_start_placement_agrees_with_the_mock_through_telemetry_rounding(
    mavlink_fleet: FleetConfig,
):
    """At the start every UAV is on depot B's pad in the mock; the bridge, reading positions
    rounded to 1e-7 degree (GLOBAL_POSITION_INT), puts it there too, not on the UGV beside it."""
    from sitl_mock import World
    from vehicle_models.geo import LocalFrame

    world = World(mavlink_fleet)
    frame = LocalFrame(mavlink_fleet.origin.lat, mavlink_fleet.origin.lon, 0.0)

    def seen(vid: str) -> Telemetry:
        v = world.vehicles[vid]
        lat, lon, _ = frame.to_geodetic(v.x, v.y)
        x, y, _ = frame.to_local(round(lat, 7), round(lon, 7))
        return tel(vid, x, y)

    latest = {v.id: seen(v.id) for v in mavlink_fleet.vehicles}
    for v in mavlink_fleet.uavs:
        assert world.vehicles[v.id].site == "depot:B"
        assert place_of(mavlink_fleet, latest[v.id], latest).host == "B"


@pytest.mark.parametrize(
    ("uav2_host", "ugv_xy", "stale"),
    [("B", (1360.0, 12250.0), True), ("B", (1010.0, 13400.0), False),
     ("ugv1", (1360.0, 12250.0), False), (None, (1360.0, 12250.0), False)],
)  # fmt: skip
def test_an_incumbent_with_a_uav_on_a_ugv_it_is_not_on_is_stale(
    mavlink_fleet: FleetConfig, uav2_host: str | None, ugv_xy, stale: bool
):
    """The plan has uav2 ride ugv1 from depot B; uav2 still stands on B and the UGV is 1.2 km
    away: the plan cannot be flown any more. On the UGV, or with the UGV still at B, it can;
    off-pad (waiting for a late UGV) is left to the execution gates."""
    from gcs_bridge.hub import Hub
    from gcs_bridge.live import stale_hosts
    from gcs_bridge.mqtt import NullPublisher
    from planner.model.plan import Breakpoint, Plan, VehiclePlan
    from planner.model.world import World
    from vehicle_models.geo import LocalFrame

    b, p = (1010.0, 13400.0), (1360.0, 12250.0)
    ugv = VehiclePlan("ugv1", "ugv", 25e6, (Breakpoint(0, *b, "move"), Breakpoint(300, *p, "end")))
    on_b = (Breakpoint(0, *b, "dock", host="B"), Breakpoint(300, *b, "end", host="B"))
    riding = (Breakpoint(0, *b, "dock", host="ugv1"), Breakpoint(300, *p, "end", host="ugv1"))
    uav1 = VehiclePlan("uav1", "uav", 287_700.0, on_b)
    uav2 = VehiclePlan("uav2", "uav", 287_700.0, riding)
    plan = Plan("arl-corridor", 39.5, -76.7, (), (uav1, uav2, ugv), 300.0, None)
    frame = LocalFrame(mavlink_fleet.origin.lat, mavlink_fleet.origin.lon, 0.0)
    hub = Hub(mavlink_fleet, World.from_fleet(mavlink_fleet), frame, 1.0, NullPublisher())
    uav2_xy = ugv_xy if uav2_host == "ugv1" else b
    hub.latest = {
        "uav1": tel("uav1", *b),
        "uav2": tel("uav2", *uav2_xy),
        "ugv1": tel("ugv1", *ugv_xy),
    }
    hub.hosts = {"uav1": "B", "uav2": uav2_host}
    reason = stale_hosts(hub, plan, 300.0)
    assert (reason is not None) == stale, reason


def test_an_incumbent_flying_a_uav_from_a_ugv_it_never_boarded_is_stale(
    mavlink_fleet: FleetConfig,
):
    """Past its planned take-off the plan has uav2 in the air, off the UGV it was to ride;
    uav2 still stands on depot B: the plan is stale all the same."""
    from gcs_bridge.hub import Hub
    from gcs_bridge.live import stale_hosts
    from gcs_bridge.mqtt import NullPublisher
    from planner.model.plan import Breakpoint, Plan, VehiclePlan
    from planner.model.world import World
    from vehicle_models.geo import LocalFrame

    b, p = (1010.0, 13400.0), (1360.0, 12250.0)
    ugv = VehiclePlan("ugv1", "ugv", 25e6, (Breakpoint(0, *b, "move"), Breakpoint(300, *p, "end")))
    on_b = (Breakpoint(0, *b, "dock", host="B"), Breakpoint(400, *b, "end", host="B"))
    rides_then_flies = (
        Breakpoint(0, *b, "dock", host="ugv1"),
        Breakpoint(300, *p, "move"),
        Breakpoint(400, *b, "end", host="B"),
    )
    uav1 = VehiclePlan("uav1", "uav", 287_700.0, on_b)
    uav2 = VehiclePlan("uav2", "uav", 287_700.0, rides_then_flies)
    plan = Plan("arl-corridor", 39.5, -76.7, (), (uav1, uav2, ugv), 400.0, None)
    frame = LocalFrame(mavlink_fleet.origin.lat, mavlink_fleet.origin.lon, 0.0)
    hub = Hub(mavlink_fleet, World.from_fleet(mavlink_fleet), frame, 1.0, NullPublisher())
    hub.latest = {"uav1": tel("uav1", *b), "uav2": tel("uav2", *b), "ugv1": tel("ugv1", *p)}
    hub.hosts = {"uav1": "B", "uav2": "B"}
    assert stale_hosts(hub, plan, 350.0) is not None
    hub.hosts["uav2"] = "ugv1"  # had it boarded, the late take-off is the gates' business
    hub.latest["uav2"] = tel("uav2", *p)
    assert stale_hosts(hub, plan, 350.0) is None


def test_the_record_closes_with_a_sample_after_the_mission_ends(mavlink_fleet: FleetConfig):
    """Samples are taken at most every 0.5 s; at the end each vehicle gives one more, from a
    battery report sent after the end, however soon it comes (the last site can be reached
    between two samples)."""
    import asyncio

    from gcs_bridge.hub import Hub
    from gcs_bridge.mqtt import NullPublisher
    from planner.model.world import World
    from vehicle_models.geo import LocalFrame

    frame = LocalFrame(mavlink_fleet.origin.lat, mavlink_fleet.origin.lon, 0.0)
    vids = [v.id for v in mavlink_fleet.vehicles]

    def report(t: float, energy: float) -> dict[str, Telemetry]:
        battery = BatteryState(energy_j=energy)
        return {v: replace(tel(v, 1000.0 + t, 13400.0, t=t), battery=battery) for v in vids}

    async def run() -> Hub:
        hub = Hub(mavlink_fleet, World.from_fleet(mavlink_fleet), frame, 1.0, NullPublisher())
        hub.latest = report(0.0, 1000.0)
        hub.clock.start(hub.latest)
        for t, e in ((10.0, 900.0), (10.2, 899.0)):
            for v, snap in report(t, e).items():
                hub.update(v, snap)
        closing = asyncio.create_task(hub.final_samples(5.0))
        await asyncio.sleep(0)
        for v, snap in report(10.3, 898.0).items():
            hub.update(v, snap)
        await asyncio.wait_for(closing, 2.0)
        return hub

    hub = asyncio.run(run())
    for v in vids:
        assert [s.t for s in hub.recorder.samples(v)][-2:] == [10.0, 10.3]


def test_a_landing_under_way_holds_the_replan_until_its_window_ends(mavlink_fleet: FleetConfig):
    """Ground rules with a 30-s landing: from a touch-down at 10 s the window runs to 40 s."""
    from gcs_bridge.hub import Hub
    from gcs_bridge.mqtt import NullPublisher
    from planner.model.world import World
    from vehicle_models.geo import LocalFrame

    rules = mavlink_fleet.rules.model_copy(update={"landing_time_s": 30.0})
    fleet = mavlink_fleet.model_copy(update={"rules": rules})
    frame = LocalFrame(fleet.origin.lat, fleet.origin.lon, 0.0)
    hub = Hub(fleet, World.from_fleet(fleet), frame, 1.0, NullPublisher())

    def at(t: float) -> None:
        hub.latest = {v.id: tel(v.id, 1010.0, 13400.0, t=t) for v in fleet.vehicles}

    at(0.0)
    hub.clock.start(hub.latest)
    assert not hub.landing_under_way()
    at(10.0)
    hub.touched_down("uav1")
    at(39.0)
    assert hub.landing_under_way()
    at(40.5)
    assert not hub.landing_under_way()


def test_a_record_sample_is_timed_by_its_position_not_by_the_latest_clock(
    mavlink_fleet: FleetConfig,
):
    """With GLOBAL_POSITION_INT lost and SYSTEM_TIME still arriving, the position in hand is
    older than the clock: pairing it with the clock would make the record fly faster."""
    from gcs_bridge.hub import Hub
    from gcs_bridge.mqtt import NullPublisher
    from planner.model.world import World
    from vehicle_models.geo import LocalFrame

    frame = LocalFrame(mavlink_fleet.origin.lat, mavlink_fleet.origin.lon, 0.0)
    hub = Hub(mavlink_fleet, World.from_fleet(mavlink_fleet), frame, 1.0, NullPublisher())
    hub.latest = {v.id: tel(v.id, 1010.0, 13400.0, t=0.0) for v in mavlink_fleet.vehicles}
    hub.clock.start(hub.latest)
    stale = replace(
        tel("uav1", 1100.0, 13400.0, air=True, t=12.0),
        position_time_s=10.0,
        battery=BatteryState(energy_j=900.0),
    )
    hub.update("uav1", stale)
    assert [s.t for s in hub.recorder.samples("uav1")][-1] == 10.0
