"""docs/plan-format.md says what `planner.plan` reads and writes and what `verify` checks.

The document is parsed, not grepped: its mode table against `MODES` and each
type's modes, its field tables against every key `to_json` can write, its
violation table against `ViolationKind`, its example against the loader and the
verifier. A change to the format that the document does not follow fails here.
"""

from __future__ import annotations

import json
import re
from dataclasses import fields
from functools import cache
from typing import Any, get_args, get_type_hints

import pytest
import yaml

from planner.continuous.verify import ViolationKind, verify
from planner.model.plan import (
    MODES,
    UAV_MODES,
    UGV_MODES,
    Breakpoint,
    Plan,
    SolverRecord,
    TaskSitePoint,
    VehiclePlan,
)
from planner.model.problem import PlanningModel
from planner.solvers.registry import SOLVERS
from tests.paths import ROOT
from vehicle_models.fleet import Rules, parse_fleet

DOC = ROOT / "docs" / "plan-format.md"


@cache
def _text() -> str:
    return DOC.read_text(encoding="utf-8")


def _section(level: str, title: str, text: str | None = None) -> str:
    """The body under the heading `level title`, up to the next heading of that level."""
    text = _text() if text is None else text
    parts = re.split(rf"^{level} (.+)$", text, flags=re.MULTILINE)
    bodies = dict(zip(parts[1::2], parts[2::2], strict=True))
    assert title in bodies, f"{DOC.name} has no heading {level} {title}"
    return bodies[title]


def _table(body: str) -> list[list[str]]:
    """The rows of the first Markdown table in `body`, without its header and rule."""
    lines = [ln.strip() for ln in body.splitlines()]
    start = next(i for i, ln in enumerate(lines) if ln.startswith("|"))
    rows = []
    for ln in lines[start + 2 :]:
        if not ln.startswith("|"):
            break
        rows.append([cell.strip() for cell in ln.strip("|").split("|")])
    return rows


def _key(cell: str) -> str:
    return cell.strip("`")


def _code(lang: str) -> str:
    blocks = re.findall(rf"^```{lang}\n(.*?)^```", _text(), flags=re.MULTILINE | re.DOTALL)
    assert len(blocks) == 1, f"expected one {lang} block in {DOC.name}"
    return str(blocks[0])


def _every_optional(**required: Any) -> Breakpoint:
    """A breakpoint with every optional field set, so `to_json` writes every key it can."""
    hints = get_type_hints(Breakpoint)
    extra = {
        f.name: "x" if str in get_args(hints[f.name]) else 1.5
        for f in fields(Breakpoint)
        if f.default is None and f.name not in required
    }
    return Breakpoint(**required, **extra)


def _full_plan() -> Plan:
    """A plan in which every object and every key of the format occurs."""
    timeline = (
        _every_optional(t=0.0, x=0.0, y=0.0, mode="dock"),
        Breakpoint(1.0, 0.0, 0.0, "end"),
    )
    return Plan(
        scenario="s",
        origin_lat=1.0,
        origin_lon=2.0,
        task_sites=(TaskSitePoint("a", 0.0, 0.0),),
        vehicles=(VehiclePlan("uav1", "uav", 1.0, timeline),),
        mission_time_s=1.0,
        coverage_time_s=1.0,
        compute_total_s=1.0,
        solvers=(SolverRecord("tdo", 1.0, 1.0, True),),
    )


def _keys_by_path(value: Any, path: str, out: dict[str, list[str]]) -> dict[str, list[str]]:
    """Every JSON object's keys, in order, by its path (`vehicles[].timeline[]`)."""
    if isinstance(value, dict):
        keys = out.setdefault(path, [])
        keys += [k for k in value if k not in keys]
        for k, v in value.items():
            _keys_by_path(v, f"{path}.{k}" if path else k, out)
    elif isinstance(value, list):
        for item in value:
            _keys_by_path(item, f"{path}[]", out)
    return out


def _documented_keys() -> dict[str, list[str]]:
    body = _section("##", "Fields")
    parts = re.split(r"^### (.+)$", body, flags=re.MULTILINE)
    out = {}
    for title, table in zip(parts[1::2], parts[2::2], strict=True):
        path = "" if title == "Top level" else _key(title)
        out[path] = [_key(row[0]) for row in _table(table)]
    return out


def _mode_table() -> dict[str, str]:
    rows = _table(_section("##", "Timeline semantics"))
    return {_key(row[0]): row[1] for row in rows}


def test_mode_table_lists_every_mode() -> None:
    """The mode table has one row per mode of `MODES`, and no other."""
    assert sorted(_mode_table()) == sorted(MODES)


@pytest.mark.parametrize("mode", sorted(MODES))
def test_mode_table_says_which_vehicles_use_each_mode(mode: str) -> None:
    """A mode's "who" cell names UAV / UGV exactly when that type's timeline may use it."""
    who = _mode_table()[mode]
    types = {"UAV", "UGV"} if who == "all" else set(re.findall(r"UAV|UGV", who))
    assert ("UAV" in types) == (mode in UAV_MODES)
    assert ("UGV" in types) == (mode in UGV_MODES)


def test_reading_rules_list_each_types_modes() -> None:
    """The reading rules list the modes the loader allows for a UAV and for a UGV."""
    body = _section("##", "Reading a file")
    match = re.search(r"\(UAV: ([^;]+); UGV: ([^)]+)\)", body.replace("\n", " "))
    assert match is not None
    uav, ugv = (set(re.findall(r"`(\w+)`", group)) for group in match.groups())
    assert (uav, ugv) == (set(UAV_MODES), set(UGV_MODES))


def test_field_tables_are_what_to_json_writes() -> None:
    """Each object's table lists exactly the keys `to_json` writes for it, in that order."""
    written = _keys_by_path(_full_plan().to_json(), "", {})
    assert _documented_keys() == written


def test_solver_records_name_the_known_solvers() -> None:
    """The `name` row of `compute.solvers[]` lists exactly the solvers a chain can run."""
    body = _section("###", "`compute.solvers[]`", _section("##", "Fields"))
    meaning = next(row[3] for row in _table(body) if _key(row[0]) == "name")
    assert set(re.findall(r"`(\w+)`", meaning)) == set(SOLVERS)


def test_example_round_trips() -> None:
    """The example is read by `Plan.from_json` and written back identically, key order too."""
    example = json.loads(_code("json"))
    assert json.dumps(Plan.from_json(example).to_json()) == json.dumps(example)


def test_example_shows_every_mode() -> None:
    """Every mode occurs in the example's timelines."""
    plan = Plan.from_json(json.loads(_code("json")))
    assert {bp.mode for v in plan.vehicles for bp in v.timeline} == MODES


def test_example_is_feasible_for_its_fleet_file() -> None:
    """The example plan passes every check of the verifier for the example fleet file."""
    fleet = parse_fleet(yaml.safe_load(_code("yaml")), "plan-format.md")
    report = verify(Plan.from_json(json.loads(_code("json"))), PlanningModel.from_fleet(fleet))
    assert report.ok, [str(v) for v in report.violations]


def test_violation_table_lists_every_kind() -> None:
    """The feasibility table has one row per `ViolationKind`, named by its value."""
    rows = _table(_section("##", "Feasibility"))
    assert sorted(_key(row[0]) for row in rows) == sorted(k.value for k in ViolationKind)


def test_every_fleet_rule_is_documented() -> None:
    """The `rules.*` named in the document are exactly the fleet file's `Rules` fields."""
    named = set(re.findall(r"`rules\.(\w+)", _text()))
    assert named == set(Rules.model_fields)


def test_python_example_imports_resolve() -> None:
    """The Python section's imports work (modules move; the document must follow)."""
    imports = [ln for ln in _code("python").splitlines() if ln.startswith(("from ", "import "))]
    assert imports
    exec("\n".join(imports), {})
