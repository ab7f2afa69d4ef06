"""docs/fleet-file.md is the rendering of the fleet models, and documents every field."""

from __future__ import annotations

import re
import types
import typing
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pydantic import BaseModel

from tests.paths import ROOT
from vehicle_models import fleet_reference
from vehicle_models.fleet import FleetConfig, PlannerSettings
from vehicle_models.fleet_reference import COMMAND, DEFAULT_OUTPUT, render

TYPE, DEFAULT, CONSTRAINTS, DESCRIPTION = range(4)  # a row's cells after its key


def _models(model: type[BaseModel]) -> Iterator[type[BaseModel]]:
    """`model` and every model its fields' types name, depth first."""
    yield model
    for info in model.model_fields.values():
        yield from (m for child in _nested(info.annotation) for m in _models(child))


def _nested(annotation: Any) -> Iterator[type[BaseModel]]:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        yield annotation
        return
    if isinstance(annotation, types.UnionType) or typing.get_origin(annotation) is not None:
        for arg in typing.get_args(annotation):
            yield from _nested(arg)


MODELS = list(_models(FleetConfig))
FIELDS = [(m, name) for m in MODELS for name in m.model_fields]


def _rows(text: str) -> dict[str, dict[str, list[str]]]:
    """Section title -> key -> the row's cells (type, default, constraints, description)."""
    parts = re.split(r"^## (.+)$", text, flags=re.MULTILINE)
    out: dict[str, dict[str, list[str]]] = {}
    for title, body in zip(parts[1::2], parts[2::2], strict=True):
        rows = [ln for ln in body.splitlines() if ln.startswith("| `")]
        cells = [[c.strip() for c in re.split(r"(?<!\\)\|", ln)[1:-1]] for ln in rows]
        out[title.strip("`")] = {c[0].strip("`"): c[1:] for c in cells}
    return out


@pytest.fixture(scope="module")
def rows() -> dict[str, dict[str, list[str]]]:
    return _rows(render())


def test_committed_reference_is_current() -> None:
    """docs/fleet-file.md is exactly what the models render to (else: run the command)."""
    assert DEFAULT_OUTPUT == ROOT / "docs" / "fleet-file.md"
    committed = DEFAULT_OUTPUT.read_text(encoding="utf-8")
    assert committed == render(), f"docs/fleet-file.md is stale: run {COMMAND}"


@pytest.mark.parametrize(("model", "name"), FIELDS, ids=[f"{m.__name__}.{n}" for m, n in FIELDS])
def test_every_field_has_a_description(model: type[BaseModel], name: str) -> None:
    """Every field of every fleet model has a description, written as a sentence."""
    description = (model.model_fields[name].description or "").strip()
    assert description, f"{model.__name__}.{name} has no Field(description=...)"
    assert description[0].isupper() or description[0] in "`γ", description
    assert description.endswith("."), description


@pytest.mark.parametrize("model", MODELS, ids=[m.__name__ for m in MODELS])
def test_every_model_has_a_docstring(model: type[BaseModel]) -> None:
    """Every fleet model says what it is: its docstring opens its section."""
    assert (model.__dict__.get("__doc__") or "").strip()


def test_one_section_per_model_in_nesting_order(rows: dict[str, dict[str, list[str]]]) -> None:
    """The sections are the top level and each nested model, by where it sits in the file."""
    assert list(rows) == [
        "Top level",
        "origin",
        "map",
        "roads[]",
        "depots[]",
        "vehicles[]",
        "vehicles[].start",
        "task_sites[]",
        "rules",
        "planner",
        "mock",
        "mqtt",
    ]
    assert [list(r) for r in rows.values()] == [list(m.model_fields) for m in MODELS]


@pytest.mark.parametrize(
    ("section", "key", "column", "expected"),
    [
        ("vehicles[]", "battery_j", CONSTRAINTS, "> 0, finite"),
        ("vehicles[]", "system_id", CONSTRAINTS, "≥ 1, ≤ 254"),
        (
            "vehicles[]",
            "start",
            CONSTRAINTS,
            "string: 1–32 characters, matches `^[A-Za-z0-9_.-]+$`",
        ),
        ("planner", "reserve_fraction", CONSTRAINTS, "≥ 0, < 1"),
        ("roads[]", "points", CONSTRAINTS, "finite, at least 2 items"),
        ("vehicles[]", "id", DEFAULT, "required"),
        ("vehicles[]", "pads", DEFAULT, "`0`"),
        ("planner", "solvers", DEFAULT, '`["tdo"]`'),
        ("Top level", "rules", DEFAULT, "`{}`"),
        ("depots[]", "uav_pads", TYPE, "integer or null"),
        ("vehicles[]", "type", TYPE, "`uav` or `ugv`"),
        ("Top level", "roads", TYPE, "list of [`roads[]`](#roads)"),
    ],
)
def test_types_defaults_and_constraints_come_from_the_schema(
    rows: dict[str, dict[str, list[str]]], section: str, key: str, column: int, expected: str
) -> None:
    """Spot checks of the type, default and constraints columns against the models."""
    assert rows[section][key][column] == expected


def test_solver_names_are_the_planners(rows: dict[str, dict[str, list[str]]]) -> None:
    """`planner.solvers` names exactly the solvers the planner knows (and its default is one)."""
    from planner.solvers.registry import SOLVERS  # the names live in the planner, a layer above

    description = rows["planner"]["solvers"][DESCRIPTION]
    listed = re.search(r"any of (.*?);", description)
    assert listed is not None
    assert set(re.findall(r"`(\w+)`", listed.group(1))) == set(SOLVERS)
    assert set(PlannerSettings().solvers) <= set(SOLVERS)


def test_check_exits_1_on_a_stale_file_and_writing_fixes_it(tmp_path: Path) -> None:
    """`--check` fails on a missing or stale file and passes once the command has written it."""
    out = tmp_path / "fleet-file.md"
    assert fleet_reference.main(["--check", "--output", str(out)]) == 1
    out.write_text(render() + "\n| `stale` |\n", encoding="utf-8")
    assert fleet_reference.main(["--check", "--output", str(out)]) == 1
    assert fleet_reference.main(["--output", str(out)]) == 0
    assert fleet_reference.main(["--check", "--output", str(out)]) == 0
