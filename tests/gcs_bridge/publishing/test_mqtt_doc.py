"""docs/mqtt.md says what the code publishes: every event kind with its fields, every status.

The kinds and fields are read from the source (every `.event("kind", field=...)`
call), so an event added without its line in the document fails here.
"""

from __future__ import annotations

import ast
import re
from collections.abc import Iterator

from gcs_bridge.mavlink import Telemetry
from gcs_bridge.publishing.mqtt import NullPublisher
from gcs_bridge.records.executed import ExecutedRecorder
from gcs_bridge.records.sampler import RecordSampler
from gcs_bridge.state.events import Activity
from gcs_bridge.state.telemetry import FleetTelemetry
from gcs_bridge.state.waiting import Waiter
from planner.model.problem import PlanningModel
from tests.paths import CONFIGS, ROOT
from vehicle_models.fleet import load_fleet
from vehicle_models.geo import LocalFrame

DOC = (ROOT / "docs" / "mqtt.md").read_text(encoding="utf-8")


def _kinds(call: ast.Call) -> Iterator[str]:
    """The kind names an `.event(...)` call can emit: a string, or either side of an if."""
    first = call.args[0]
    options = [first.body, first.orelse] if isinstance(first, ast.IfExp) else [first]
    for node in options:
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            yield node.value


def emitted_events() -> dict[str, set[str]]:
    """kind -> the fields some call in gcs_bridge/ sends with it."""
    out: dict[str, set[str]] = {}
    for path in (ROOT / "gcs_bridge").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            is_event = (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and node.func.attr == "event"
                and node.args
            )
            if not is_event:
                continue
            assert isinstance(node, ast.Call)
            for kind in _kinds(node):
                out.setdefault(kind, set()).update(k.arg for k in node.keywords if k.arg)
    return out


def doc_table(heading: str) -> list[list[str]]:
    """The rows of the first table under `## heading`, cells without backticks."""
    section = DOC.split(f"## {heading}\n", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("|")][2:]
    return [[cell.strip() for cell in row.strip("|").split("|")] for row in rows]


def names(cell: str) -> set[str]:
    return set(re.findall(r"`([a-z_]+)`", cell))


def test_every_event_kind_is_documented_with_the_fields_it_sends() -> None:
    """Each kind the bridge emits has a row listing exactly the fields it can carry."""
    documented = {}
    for row in doc_table("Events"):
        for kind in names(row[0]):
            documented[kind] = names(row[1])
    emitted = emitted_events()
    assert emitted, "no event calls found: the scan is broken"
    assert set(emitted) <= set(documented), set(emitted) - set(documented)
    for kind, fields in emitted.items():
        assert fields == documented[kind], kind


def test_every_status_the_runner_sets_is_documented() -> None:
    """The status values published (the runner's and the publisher's own) have their rows."""
    source = (ROOT / "gcs_bridge" / "runner.py").read_text(encoding="utf-8")
    set_by_runner = set(re.findall(r'status\("([a-z]+)"\)', source))
    set_by_runner |= set(re.findall(r'EXIT_\w+: "([a-z]+)"', source)) | {"error"}
    mqtt = (ROOT / "gcs_bridge" / "publishing" / "mqtt.py").read_text(encoding="utf-8")
    assert '"online"' in mqtt and '"offline"' in mqtt
    documented = {names(row[0]).pop() for row in doc_table("Status and the last will")}
    assert set_by_runner | {"online", "offline"} <= documented


def test_the_telemetry_fields_are_the_ones_published() -> None:
    """The telemetry table lists exactly the fields of a published telemetry message."""
    documented: set[str] = set()
    for row in doc_table("Telemetry"):
        documented |= names(row[0])
    assert documented == set(published_telemetry_fields())


def published_telemetry_fields() -> list[str]:
    """The fields the sampler hands the publisher for one snapshot (besides `t`, `vehicle`)."""
    fleet = load_fleet(CONFIGS / "fleet.yaml")
    frame = LocalFrame(fleet.origin.lat, fleet.origin.lon, fleet.origin.alt)
    waiter = Waiter(1.0)
    telemetry = FleetTelemetry(PlanningModel.from_fleet(fleet), waiter)
    activity = Activity([v.id for v in fleet.vehicles], waiter)
    recorder = ExecutedRecorder(fleet, frame)
    sampler = RecordSampler(telemetry, recorder, activity, NullPublisher(), waiter)
    tel = Telemetry("ugv1", time_boot_s=1.0, x=0.0, y=0.0)
    telemetry.update("ugv1", tel)
    return list(sampler.telemetry_json("ugv1", 1.0, tel, None))
