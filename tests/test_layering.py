"""The layering of the packages, pinned: every import points down.

`vehicle_models` (physics, the fleet file) imports nothing of ours; `planner`
builds on it alone and is layered inside (model → continuous → discrete →
solvers → anytime); `sitl_mock` uses `vehicle_models` only; `gcs_bridge` sits
on top, layered too (its MAVLink layer at the bottom, the live replanning loop at
the top, the runner and the CLI above every layer). Imports inside functions count
as much as those at the top.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.paths import ROOT

PACKAGES = ("vehicle_models", "planner", "sitl_mock", "gcs_bridge")

# What each package may import, besides itself.
ALLOWED = {
    "vehicle_models": set(),
    "planner": {"vehicle_models"},
    "sitl_mock": {"vehicle_models"},
    "gcs_bridge": {"planner", "vehicle_models"},
}

# Inside a package, its layers from the bottom up: a module may import its own layer and
# those below it. A module outside every layer (the package's __init__) may import all.
LAYERS = {
    "planner": ("model", "continuous", "discrete", "solvers", "anytime"),
    "gcs_bridge": (
        "mavlink",
        "missions",
        "state",
        "records",
        "publishing",
        "session",
        "execution",
        "replanning",
    ),
}


def imports_of(path: Path) -> Iterator[tuple[int, str]]:
    """(line, module) of every absolute import in a source file, at any depth."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.lineno, node.module


def module_name(root: Path, path: Path) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer_of(module: str) -> tuple[str, int | None]:
    """(package, index of its layer) of a dotted module name; None outside every layer."""
    parts = module.split(".")
    package = parts[0]
    layers = LAYERS.get(package, ())
    if len(parts) > 1 and parts[1] in layers:
        return package, layers.index(parts[1])
    return package, None


def violations(root: Path) -> list[str]:
    """Every import in the tree under `root` that points up or sideways."""
    found: list[str] = []
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            importer = module_name(root, path)
            pkg, level = layer_of(importer)
            for line, imported in imports_of(path):
                target_pkg, target_level = layer_of(imported)
                where = f"{path.relative_to(root)}:{line}: {importer} imports {imported}"
                if target_pkg not in PACKAGES:
                    continue
                if target_pkg != pkg:
                    if target_pkg not in ALLOWED[pkg]:
                        found.append(f"{where} ({pkg} may not import {target_pkg})")
                elif level is None:
                    continue  # the package's top maps its layers
                elif target_level is None:
                    found.append(f"{where} (a layer imports the package's top)")
                elif target_level > level:
                    found.append(f"{where} (a lower layer imports a higher one)")
    return found


def test_every_import_points_down() -> None:
    """No package or planner layer imports one above it or beside it."""
    assert violations(ROOT) == []


@pytest.mark.parametrize(
    ("module", "source", "complaint"),
    [
        ("planner/model/world.py", "from planner.solvers.api import Budget\n", "lower layer"),
        ("planner/continuous/x.py", "def f():\n    import planner.anytime\n", "lower layer"),
        ("planner/model/x.py", "from planner import Plan\n", "package's top"),
        ("vehicle_models/x.py", "from planner.model.plan import Plan\n", "may not import"),
        ("sitl_mock/x.py", "import gcs_bridge.cli\n", "may not import"),
        ("planner/x.py", "from gcs_bridge.mavlink import Vehicle\n", "may not import"),
        ("gcs_bridge/mavlink/x.py", "from gcs_bridge.session import LiveState\n", "lower layer"),
        ("gcs_bridge/state/x.py", "from gcs_bridge import runner\n", "package's top"),
    ],
)
def test_the_check_finds_an_upward_import(
    tmp_path: Path, module: str, source: str, complaint: str
) -> None:
    """The check is not vacuous: one upward import in a copy of the layout is reported."""
    for package in PACKAGES:
        (tmp_path / package).mkdir()
        (tmp_path / package / "__init__.py").write_text("")
    target = tmp_path / module
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(source)
    found = violations(tmp_path)
    assert len(found) == 1 and complaint in found[0], found
