"""Planning instances from a fleet: numbers, clashes, home, parameters, command line, copies."""

from __future__ import annotations

from pathlib import Path

import pytest

from gcs_bridge.sitl import SitlConfigError, SitlFleet, plan_instances, vehicle_params
from gcs_bridge.sitl.spec import instance_for
from tests.gcs_bridge.sitl.conftest import SITL_FLEET, trimmed_fleet
from vehicle_models.fleet import load_fleet


@pytest.mark.parametrize(
    ("connection", "index", "expected"),
    [
        ("tcp:127.0.0.1:5760", 4, 0),
        ("tcp:127.0.0.1:5780", 0, 2),
        ("tcp:localhost:5790", 0, 3),
        ("tcp:127.0.0.1:5765", 4, 4),  # not on the 10-port grid: the index
        ("tcp:127.0.0.1:5750", 4, 4),  # below SERIAL0 of instance 0
        ("tcp:10.0.0.2:5770", 4, 4),  # not local: the index
        ("udpin:0.0.0.0:14550", 4, 4),
        (None, 1, 1),
    ],
)
def test_instance_from_connection_else_index(connection, index, expected):
    """tcp:127.0.0.1:PORT gives (PORT - 5760) / 10; anything else the vehicle's index."""
    v = load_fleet(SITL_FLEET).vehicles[0].model_copy(update={"connection": connection})
    assert instance_for(v, index) == expected


def test_the_sitl_fleet_file_maps_onto_instances_0_1_2():
    """configs/fleet-ardupilot-sitl.yaml: uav1, uav2, ugv1 on instances 0, 1, 2, sysids 1-3."""
    specs = plan_instances(load_fleet(SITL_FLEET))
    assert [(s.vehicle_id, s.instance, s.system_id) for s in specs] == [
        ("uav1", 0, 1),
        ("uav2", 1, 2),
        ("ugv1", 2, 3),
    ]
    assert [s.connection for s in specs] == [f"tcp:127.0.0.1:{p}" for p in (5760, 5770, 5780)]
    assert [s.probe_address for s in specs] == [("127.0.0.1", p) for p in (5762, 5772, 5782)]
    assert [s.autopilot for s in specs] == ["ArduCopter", "ArduCopter", "ArduRover"]


def test_depot_b_is_the_readme_home():
    """Depot B of arl-corridor is 39.6206916, -76.6882373 (the SITL README's --home)."""
    lat, lon, alt = plan_instances(load_fleet(SITL_FLEET))[0].home
    assert (lat, lon, alt) == pytest.approx((39.6206916, -76.6882373, 0.0), abs=1e-7)


@pytest.mark.parametrize(
    ("ports", "names"),
    [
        ({"uav1": 5760, "ugv1": 5760}, ("uav1", "ugv1")),
        ({"uav1": 5770, "uav2": 5765}, ("uav1", "uav2")),  # uav2 falls back to index 1
    ],
)
def test_two_vehicles_on_one_instance_are_refused(ports, names):
    """A clash is one error naming both vehicles and the instance's port."""
    with pytest.raises(SitlConfigError) as err:
        plan_instances(trimmed_fleet(ports))
    assert all(n in str(err.value) for n in names) and "instance" in str(err.value)


def test_generated_parameters_match_the_fleet_file():
    """BATT_CAPACITY = battery_j / 12.6 V / 3.6 (287.7 kJ -> 6343 mAh); speeds in cm/s, RTL."""
    fleet = load_fleet(SITL_FLEET)
    uav, ugv = fleet.vehicle("uav1"), fleet.vehicle("ugv1")
    assert vehicle_params(fleet, uav) == {
        "SIM_BATT_VOLTAGE": 12.6,
        "BATT_CAPACITY": 6343,
        "WPNAV_SPEED": 1000,  # max_speed_mps 10, in cm/s
        "RTL_ALT": 3000,
    }
    assert vehicle_params(fleet, ugv) == {
        "SIM_BATT_VOLTAGE": 12.6,
        "BATT_CAPACITY": 551367,
        "CRUISE_SPEED": 4.5,
        "WP_SPEED": 4.5,
    }


def test_params_file_is_name_value_lines():
    spec = plan_instances(load_fleet(SITL_FLEET))[0]
    lines = spec.params_text().splitlines()
    assert lines[0].startswith("#") and "BATT_CAPACITY 6343" in lines


@pytest.mark.parametrize(
    ("vehicle", "frame", "binary", "model"),
    [
        ("uav1", "quad", "arducopter", "quad"),
        ("uav1", "paper", "arducopter", "quad:paper-quad.json"),
        ("ugv1", "paper", "ardurover", "rover"),
    ],
)
def test_command_line(vehicle, frame, binary, model):
    """Synthetic clock, wiped eeprom, own instance and sysid, stock then generated params."""
    spec = next(s for s in plan_instances(load_fleet(SITL_FLEET)) if s.vehicle_id == vehicle)
    root = Path("/sitl")
    argv = spec.argv(root, speedup=5, frame=frame)
    assert argv[0] == f"/sitl/bin/{binary}"
    assert argv[1:3] == ["-S", "-w"]
    opts = dict(zip(argv[3::2], argv[4::2], strict=True))
    stock = "copter.parm" if binary == "arducopter" else "rover.parm"
    assert opts == {
        "--model": model,
        "--speedup": "5.0",
        "--instance": str(spec.instance),
        "--sysid": str(spec.system_id),
        "--home": "39.6206916,-76.6882373,0.00,0",
        "--defaults": f"/sitl/params/{stock},gcs-bridge.parm",
        "--serial0": "tcp:0",
    }


def test_initial_energy_becomes_a_start_percentage():
    """initial_energy_j below full is set after boot as a percentage; full needs nothing."""
    fleet = trimmed_fleet({"uav1": 5760, "ugv1": 5780}, uav1={"initial_energy_j": 230160.0})
    uav, ugv = plan_instances(fleet)
    assert uav.initial_percent == pytest.approx(80.0) and ugv.initial_percent is None


def test_bridge_fleet_points_at_the_instances():
    """The copy's vehicles use SERIAL0 of their instance and the mock is off; the original stays."""
    fleet = trimmed_fleet({"uav1": 5860, "ugv1": 5870})
    fleet = fleet.model_copy(update={"mock": fleet.mock.model_copy(update={"enabled": True})})
    sitl = SitlFleet(fleet, Path("/nonexistent"), speedup=5)
    copy = sitl.bridge_fleet()
    assert [(v.id, v.connection, v.system_id) for v in copy.vehicles] == [
        ("uav1", "tcp:127.0.0.1:5860", 1),
        ("ugv1", "tcp:127.0.0.1:5870", 3),
    ]
    assert copy.mock.enabled is False and fleet.mock.enabled is True
    assert sitl.connections == {"uav1": "tcp:127.0.0.1:5860", "ugv1": "tcp:127.0.0.1:5870"}


@pytest.mark.parametrize("speedup", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_speedup_is_refused(speedup):
    with pytest.raises(SitlConfigError, match="speedup"):
        SitlFleet(load_fleet(SITL_FLEET), Path("/nonexistent"), speedup=speedup)


def test_paper_frame_needs_its_file(tmp_path):
    with pytest.raises(SitlConfigError, match=r"paper-quad\.json"):
        SitlFleet(load_fleet(SITL_FLEET), tmp_path, frame="paper")
