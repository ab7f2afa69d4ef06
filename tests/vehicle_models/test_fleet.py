"""Fleet files: the shipped scenarios load, broken ones give one line naming the field."""

import pytest
import yaml

from tests.paths import ROOT
from vehicle_models.fleet import FleetConfigError, load_fleet, parse_fleet


@pytest.fixture(scope="module")
def corridor_doc():
    return yaml.safe_load((ROOT / "configs/fleet.yaml").read_text())


def test_shipped_configs_load():
    """fleet.yaml and arl-strict.yaml validate."""
    a = load_fleet(ROOT / "configs/fleet.yaml")
    b = load_fleet(ROOT / "configs/arl-strict.yaml")
    assert a.scenario == "arl-corridor" and b.scenario == "arl-strict"
    assert [v.id for v in a.vehicles] == ["uav1", "uav2", "ugv1"]
    assert not b.rules.off_pad_landing and b.rules.ugv_charge_efficiency == 1.1


def test_default_connections_follow_sitl():
    """Vehicle i gets tcp:127.0.0.1:5760 + 10 i and system id i + 1."""
    cfg = load_fleet(ROOT / "configs/fleet.yaml")
    assert [cfg.connection(v) for v in cfg.vehicles] == [
        "tcp:127.0.0.1:5760",
        "tcp:127.0.0.1:5770",
        "tcp:127.0.0.1:5780",
    ]
    assert [cfg.system_id(v) for v in cfg.vehicles] == [1, 2, 3]


@pytest.mark.parametrize(
    ("mutate", "expected"),
    [
        (lambda d: d["vehicles"][2].update(battery_j=0), "vehicles.2.battery_j"),
        (lambda d: d["vehicles"][0].update(type="boat"), "vehicles.0.type"),
        (lambda d: d["vehicles"][1].update(start="Z"), "start 'Z' is not a depot id"),
        (lambda d: d["vehicles"][1].update(id="uav1"), "duplicate vehicle id 'uav1'"),
        (lambda d: d.pop("roads"), "roads: Field required"),
        (lambda d: d["planner"].update(time_step_s=-5), "planner.time_step_s"),
        (lambda d: d["depots"][0].update(x="far"), "depots.0.x"),
        (lambda d: d.update(colour="red"), "colour: Extra inputs are not permitted"),
        (lambda d: d["vehicles"][0].update(max_speed_mps=float("nan")), "vehicles.0.max_speed_mps"),
        (
            lambda d: d["vehicles"][0].update(connection="tcp:127.0.0.1:port"),
            "vehicles.0.connection: connection 'tcp:127.0.0.1:port': port 'port' is not a number",
        ),
        (
            lambda d: d["vehicles"][2].update(connection="tcpin:0.0.0.0:5760"),
            "vehicles.2.connection: connection 'tcpin:0.0.0.0:5760': tcpin",
        ),
    ],
)
def test_broken_field_is_named(corridor_doc, mutate, expected):
    """Each broken field gives a FleetConfigError whose one line names it."""
    doc = yaml.safe_load(yaml.safe_dump(corridor_doc))
    mutate(doc)
    with pytest.raises(FleetConfigError) as info:
        parse_fleet(doc, "fleet.yaml")
    message = str(info.value)
    assert "\n" not in message
    assert expected in message


def test_connections_are_kept_as_written(corridor_doc):
    """A valid connection string passes the grammar at load and is kept as the file wrote it."""
    doc = yaml.safe_load(yaml.safe_dump(corridor_doc))
    doc["vehicles"][0]["connection"] = "udp:127.0.0.1:14550"
    doc["vehicles"][1]["connection"] = "tcp://[::1]:5770"
    cfg = parse_fleet(doc, "fleet.yaml")
    assert [cfg.connection(v) for v in cfg.vehicles] == [
        "udp:127.0.0.1:14550",
        "tcp://[::1]:5770",
        "tcp:127.0.0.1:5780",
    ]


def test_a_bad_connection_in_a_file_is_one_line(tmp_path):
    """load_fleet on a file with a bad connection: one line naming the file and the field."""
    doc = yaml.safe_load((ROOT / "configs/fleet.yaml").read_text())
    doc["vehicles"][1]["connection"] = "udpout:localhost:70000"
    p = tmp_path / "fleet.yaml"
    p.write_text(yaml.safe_dump(doc))
    with pytest.raises(FleetConfigError) as info:
        load_fleet(p)
    assert str(info.value) == (
        f"{p}: vehicles.1.connection: connection 'udpout:localhost:70000': "
        "port 70000 is out of range 0-65535"
    )


def test_yaml_syntax_error_names_line(tmp_path):
    """A YAML syntax error reports the file and line."""
    p = tmp_path / "bad.yaml"
    p.write_text("scenario: x\nroads: [\n")
    with pytest.raises(FleetConfigError, match=r"bad.yaml: line \d+"):
        load_fleet(p)


def test_missing_file(tmp_path):
    with pytest.raises(FleetConfigError, match="cannot read"):
        load_fleet(tmp_path / "none.yaml")
