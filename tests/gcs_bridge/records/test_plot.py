"""Plan figures are real, non-blank PNG files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from gcs_bridge.records.plot import plot_energy, plot_plan
from planner.continuous.verify import verify
from planner.model.plan import Breakpoint, Mode, Plan, VehiclePlan
from planner.model.problem import PlanningModel
from planner.model.world import World
from tests.paths import CONFIGS
from vehicle_models.fleet import FleetConfig, load_fleet

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
B = (1010.0, 13400.0)
ROAD_B1 = (1360.0, 12250.0)


@pytest.fixture(scope="module")
def scenario() -> tuple[FleetConfig, World, Plan]:
    fleet = load_fleet(CONFIGS / "fleet.yaml")
    world = World.from_fleet(fleet)
    drive = math.dist(B, ROAD_B1) / 2.0
    f = 400.0 / drive
    meet = (B[0] + f * (ROAD_B1[0] - B[0]), B[1] + f * (ROAD_B1[1] - B[1]))  # ugv1 at t = 400

    def bp(t: float, xy: tuple[float, float], mode: Mode, host: str | None = None) -> Breakpoint:
        return Breakpoint(t=t, x=xy[0], y=xy[1], mode=mode, host=host)

    ugv = VehiclePlan("ugv1", "ugv", 25_010_000.0, (bp(0, B, "move"), bp(drive, ROAD_B1, "end")))
    uav1 = VehiclePlan(
        "uav1",
        "uav",
        287_700.0,
        (
            bp(0, B, "move"),
            bp(200, (3000.0, 12000.0), "move"),
            bp(400, meet, "dock", "ugv1"),
            bp(drive, ROAD_B1, "end"),
        ),
    )
    uav2 = VehiclePlan("uav2", "uav", 200_000.0, (bp(0, B, "dock", "B"), bp(drive, B, "end")))
    plan = Plan("arl-corridor", 39.5, -76.7, world.task_sites, (ugv, uav1, uav2), drive, None)
    return fleet, world, plan


def assert_real_png(path: Path) -> None:
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    pixels = imread(path)
    assert pixels.shape[0] > 300 and pixels.shape[1] > 300
    assert float(np.var(pixels[..., :3])) > 1e-3  # not a blank canvas


def test_plot_plan_writes_a_png(scenario: tuple[FleetConfig, World, Plan], tmp_path: Path) -> None:
    """The map alone is a non-blank PNG."""
    _, world, plan = scenario
    out = tmp_path / "plan.png"
    plot_plan(plan, world, out, title="hand plan")
    assert_real_png(out)


def test_plot_plan_with_report_grid_and_energy(
    scenario: tuple[FleetConfig, World, Plan], tmp_path: Path
) -> None:
    """With a report, a grid and the fleet, the two-panel figure is a non-blank PNG."""
    fleet, world, plan = scenario
    out = tmp_path / "plan-report.png"
    grid = [(x, y) for x in range(0, 20_001, 1500) for y in range(0, 20_001, 1500)]
    plot_plan(
        plan,
        world,
        out,
        report=verify(plan, PlanningModel.from_fleet(fleet, world)),
        grid=grid,
        fleet=fleet,
    )
    assert_real_png(out)
    width = imread(out).shape[1]
    plot_plan(plan, world, tmp_path / "map.png")
    assert width > imread(tmp_path / "map.png").shape[1]  # the energy panel is there


def test_plot_energy_writes_a_png(
    scenario: tuple[FleetConfig, World, Plan], tmp_path: Path
) -> None:
    """The energy-against-time figure is a non-blank PNG."""
    fleet, world, plan = scenario
    out = tmp_path / "energy.png"
    plot_energy(plan, fleet, world, out)
    assert_real_png(out)
