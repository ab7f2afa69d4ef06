"""The world of a planning problem: roads (shapely), depots and task sites.

The road network is a graph of every polyline vertex plus the sampled road
points, so a path between two road points follows the road's bends and never
cuts a corner.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import networkx as nx
from shapely.geometry import LineString, MultiLineString, Point
from shapely.ops import unary_union

from planner.model.plan import TaskSitePoint
from vehicle_models.fleet import Depot, FleetConfig

__all__ = ["RoadNetwork", "World"]

XY = tuple[float, float]
_SNAP_M = 1.0  # vertices closer than this are the same junction


@dataclass(frozen=True)
class RoadNetwork:
    """Road polylines with along-road shortest paths between points on them."""

    polylines: tuple[tuple[str, tuple[XY, ...]], ...]

    @cached_property
    def geometry(self) -> MultiLineString:
        return MultiLineString([list(pts) for _, pts in self.polylines])

    @cached_property
    def _union(self) -> object:
        return unary_union([LineString(pts) for _, pts in self.polylines])

    def distance_to_road(self, x: float, y: float) -> float:
        return float(self.geometry.distance(Point(x, y)))

    def length(self) -> float:
        return float(sum(LineString(p).length for _, p in self.polylines))

    def sample(self, spacing_m: float) -> list[TaskSitePoint]:
        """Points along every road at most `spacing_m` apart, ends included, shared ends once."""
        sites: list[TaskSitePoint] = []
        for road_id, pts in self.polylines:
            line = LineString(pts)
            n = max(1, math.ceil(line.length / spacing_m - 1e-9))
            for i in range(n + 1):
                p = line.interpolate(line.length * i / n)
                if any(math.dist((p.x, p.y), (s.x, s.y)) < _SNAP_M for s in sites):
                    continue
                sites.append(TaskSitePoint(f"{road_id}{i:02d}", float(p.x), float(p.y)))
        return sites

    @cached_property
    def _graph(self) -> nx.Graph:
        g = nx.Graph()
        for _, pts in self.polylines:
            for a, b in itertools.pairwise(pts):
                ka, kb = self._key(a), self._key(b)
                g.add_edge(ka, kb, weight=math.dist(ka, kb))
        return g

    def _key(self, p: XY) -> XY:
        cache: list[XY] = self.__dict__.setdefault("_nodes_cache", [])
        for node in cache:
            if math.dist(node, p) < _SNAP_M:
                return node
        cache.append((float(p[0]), float(p[1])))
        return cache[-1]

    def _attach(self, g: nx.Graph, p: XY) -> XY:
        """Insert `p` (projected on the nearest road segment) into a copy of the graph."""
        best: tuple[float, XY, XY, XY] | None = None
        for a, b in list(g.edges()):
            seg = LineString([a, b])
            d = seg.distance(Point(p))
            if best is None or d < best[0]:
                q = seg.interpolate(seg.project(Point(p)))
                best = (d, a, b, (float(q.x), float(q.y)))
        if best is None:
            raise ValueError("the road network has no segments")
        _, a, b, q = best
        for node in (a, b):
            if math.dist(node, q) < _SNAP_M:
                return node
        g.remove_edge(a, b)
        g.add_edge(a, q, weight=math.dist(a, q))
        g.add_edge(q, b, weight=math.dist(q, b))
        return q

    def path(self, start: XY, goal: XY) -> list[XY]:
        """The shortest along-road polyline from `start` to `goal` (both on or near the road)."""
        g = self._graph.copy()
        s = self._attach(g, start)
        t = self._attach(g, goal)
        if s == t:
            return [s, t] if s != t else [s]
        nodes = nx.shortest_path(g, s, t, weight="weight")
        return [(float(x), float(y)) for x, y in nodes]

    def road_distance(self, start: XY, goal: XY) -> float:
        pts = self.path(start, goal)
        return sum(math.dist(a, b) for a, b in itertools.pairwise(pts))

    def distances_between(self, points: Sequence[XY]) -> list[list[float]]:
        """All-pairs along-road distances between `points` (one Dijkstra per point)."""
        g = self._graph.copy()
        keys = [self._attach(g, p) for p in points]
        out: list[list[float]] = []
        for k in keys:
            lengths = nx.single_source_dijkstra_path_length(g, k, weight="weight")
            out.append([float(lengths.get(j, math.inf)) for j in keys])
        return out

    def paths_between(
        self, points: Sequence[XY], max_length: float
    ) -> dict[tuple[int, int], list[XY]]:
        """Along-road polylines between every pair of `points` no longer than `max_length`."""
        g = self._graph.copy()
        keys = [self._attach(g, p) for p in points]
        index = {k: i for i, k in enumerate(keys)}
        out: dict[tuple[int, int], list[XY]] = {}
        for i, k in enumerate(keys):
            _, paths = nx.single_source_dijkstra(g, k, cutoff=max_length, weight="weight")
            for node, path in paths.items():
                j = index.get(node)
                if j is not None and j != i:
                    out[(i, j)] = [(float(x), float(y)) for x, y in path]
        return out


@dataclass(frozen=True)
class World:
    """Map bounds, roads, depots and the task site assignment Xi."""

    scenario: str
    origin_lat: float
    origin_lon: float
    bounds: tuple[float, float, float, float]
    roads: RoadNetwork
    depots: tuple[Depot, ...]
    task_sites: tuple[TaskSitePoint, ...]
    visit_radius_m: float = 50.0
    dock_radius_m: float = 30.0
    road_tolerance_m: float = 10.0
    extra: dict[str, object] = field(default_factory=dict, compare=False)

    @staticmethod
    def from_fleet(cfg: FleetConfig) -> World:
        roads = RoadNetwork(tuple((r.id, tuple(r.points)) for r in cfg.roads))
        if cfg.task_sites is None:
            sites = tuple(roads.sample(cfg.planner.road_spacing_m))
        else:
            sites = tuple(TaskSitePoint(s.id, s.x, s.y) for s in cfg.task_sites)
        b = cfg.map
        return World(
            scenario=cfg.scenario,
            origin_lat=cfg.origin.lat,
            origin_lon=cfg.origin.lon,
            bounds=(b.x_min, b.y_min, b.x_max, b.y_max),
            roads=roads,
            depots=tuple(cfg.depots),
            task_sites=sites,
            visit_radius_m=cfg.rules.visit_radius_m,
            dock_radius_m=cfg.rules.dock_radius_m,
            road_tolerance_m=cfg.rules.road_tolerance_m,
        )

    def depot(self, depot_id: str) -> Depot:
        for d in self.depots:
            if d.id == depot_id:
                return d
        raise KeyError(depot_id)

    def depot_at(self, x: float, y: float) -> Depot | None:
        """The nearest depot within the dock radius of (x, y): the pad a UAV there stands on."""
        best: tuple[float, Depot] | None = None
        for d in self.depots:
            dist = math.dist((d.x, d.y), (x, y))
            if dist <= self.dock_radius_m and (best is None or dist < best[0]):
                best = (dist, d)
        return None if best is None else best[1]
