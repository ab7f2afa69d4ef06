"""Road network: sampling of task sites and along-road paths."""

import itertools
import math

import pytest
from shapely.geometry import LineString

from planner.model.world import World
from tests.paths import ROOT
from vehicle_models.fleet import load_fleet


@pytest.fixture(scope="module")
def world():
    return World.from_fleet(load_fleet(ROOT / "configs/fleet.yaml"))


def test_corridor_has_32_sites(world):
    """The Y road sampled at most 1.2 km apart, ends and junction once: 32 sites."""
    assert len(world.task_sites) == 32
    assert len({s.id for s in world.task_sites}) == 32


def test_sites_on_road_and_close_together(world):
    """Every site lies on the road and consecutive sites on an arm are <= 1.2 km apart."""
    for s in world.task_sites:
        assert world.roads.distance_to_road(s.x, s.y) < 1e-6
    for road_id, pts in world.roads.polylines:
        line = LineString(pts)
        arm = sorted(
            (line.project(__import__("shapely").geometry.Point(s.x, s.y)), s)
            for s in world.task_sites
            if line.distance(__import__("shapely").geometry.Point(s.x, s.y)) < 1e-6
        )
        gaps = [b[0] - a[0] for a, b in itertools.pairwise(arm)]
        assert max(gaps) <= 1200 + 1e-6, road_id


def test_path_follows_bends(world):
    """A road path from depot B to depot A passes the junction and never leaves the road."""
    path = world.roads.path((1010, 13400), (6800, 19090))
    assert any(math.dist(p, (6290, 11140)) < 1 for p in path)
    line = LineString(path)
    samples = [line.interpolate(f * line.length) for f in (i / 200 for i in range(201))]
    assert max(world.roads.distance_to_road(p.x, p.y) for p in samples) < 1e-6
    assert world.roads.road_distance((1010, 13400), (6800, 19090)) == pytest.approx(
        7610 + 10130, rel=0.01
    )
