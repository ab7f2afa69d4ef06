"""The sampled transition system S_d of the team-level solver (paper, Section VI-B).

- time: steps of gamma_d seconds;
- space: road points P_g at most `road_spacing_m` apart (plus depots and UGV
  starts on the road) for the UGVs; for the UAVs P_a = a triangular grid of
  `grid_spacing_m`, rotated and shifted for the largest overlap with P_g,
  cropped to the convex hull of the region of operation, without the grid
  points that duplicate a road point, united with P_g, the depots, the task
  sites and the UAV starts (P_g is a subset of P_a, so UAVs and UGVs meet on
  road points);
- energy: integer levels, costs rounded up and gains rounded down, so the
  discrete energy never exceeds the continuous model's (Eqs. for B_move and
  B_charge, made exact for the charging curve's tail and for every option a
  step's implementation may use).

Extra nodes can be passed in so that a next solver's system contains the
incumbent's states (Theorem 3).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from shapely.geometry import LineString, MultiPoint, Point
from shapely.geometry.base import BaseGeometry

from planner.continuous.flight import flight_energy
from planner.model.problem import PlanningProblem, UavAgent, UgvAgent
from vehicle_models.specs import GroundRules, UavSpec, UgvSpec

__all__ = [
    "SampledSystem",
    "UavLevels",
    "UgvLevels",
    "build_sampled_system",
    "triangular_grid",
]

XY = tuple[float, float]
_SAME_M = 1.0


@dataclass(frozen=True, slots=True)
class Sweep:
    """A UAV flight along the road from one road node to another within one step.

    Its implementation follows the road polyline, so it passes every task site
    on the way: a transition of the key transition classes of those sites
    (Definition "Key Transition Classes"), where the paper's TDO only counts
    sites stood on at step boundaries.
    """

    target: int  # P_a index (= P_g index) of the road node it ends at
    length_m: float  # along the road
    path: tuple[XY, ...]
    covers: frozenset[str]  # task sites strictly between the two ends


@dataclass(frozen=True, slots=True)
class UavLevels:
    """A UAV's energy levels and per-step costs/gains in levels."""

    levels: int
    unit_j: float  # joules per level
    start: int  # floor of the initial energy
    reserve: int  # ceil of the reserve
    class_radius_m: tuple[float, ...]  # flight classes: distance up to radius[j]
    class_cost: tuple[int, ...]  # levels a flight step of class j costs (ceil)
    hover_cost: int  # a stationary step in the air (ceil Pe_a(0) gamma_d)
    takeoff_cost: int  # paid by a ground step that the next step takes off from
    landed_cost: int  # a stationary step off-pad: landed (0) or hovering if not allowed
    charge_gain: int  # levels gained per charging step in the linear part (floor)
    charge_table: tuple[int, ...]  # level after one charging step from level b (floor, exact)

    def charged(self, level: int) -> int:
        return self.charge_table[level]


@dataclass(frozen=True, slots=True)
class UgvLevels:
    levels: int
    unit_j: float
    start: int
    reserve: int
    wait_cost: int  # ceil Pe_g(0) gamma_d
    pay_per_charge: int  # levels the UGV pays for one UAV's charging step (ceil)


@dataclass(frozen=True)
class SampledSystem:
    """S_d: nodes, neighbour sets, energy levels, for one planning problem."""

    problem: PlanningProblem
    step_s: float
    uav_nodes: tuple[XY, ...]  # P_a
    ugv_nodes: tuple[XY, ...]  # P_g
    ugv_to_uav: tuple[int, ...]  # index in P_a of each P_g node
    grid: tuple[XY, ...]  # the triangular grid points kept in P_a
    depot_node: dict[str, int]  # depot id -> P_a index
    site_node: dict[str, int]  # task site id -> P_a index
    site_road_node: dict[str, int]  # task site id -> P_g index, for sites on the road
    uav_neighbours: dict[str, tuple[tuple[int, ...], ...]]  # per UAV: P_a idx -> reachable
    uav_dist: np.ndarray  # |P_a| x |P_a| straight distances
    ugv_neighbours: dict[str, tuple[tuple[int, ...], ...]]  # per UGV: P_g idx -> reachable
    ugv_road_dist: np.ndarray  # |P_g| x |P_g| along-road distances
    ugv_edge_cost: dict[str, dict[tuple[int, int], int]]  # per UGV: (p, q) -> levels
    uav_levels: dict[str, UavLevels]
    ugv_levels: dict[str, UgvLevels]
    start_node: dict[str, int]  # vehicle id -> P_a index (UAV) or P_g index (UGV)
    uav_sweeps: dict[str, dict[int, tuple[Sweep, ...]]]  # per UAV: road node -> sweeps from it

    def uav_class_of(self, agent_id: str, p: int, q: int) -> int:
        """The flight class of a move p -> q: the first radius that covers the distance."""
        return self.uav_class_of_distance(agent_id, float(self.uav_dist[p, q]))

    def uav_class_of_distance(self, agent_id: str, d: float) -> int:
        radii = self.uav_levels[agent_id].class_radius_m
        for j, r in enumerate(radii):
            if d <= r + 1e-6:
                return j
        raise ValueError(f"a {d:.0f} m flight is beyond {agent_id}'s reach")

    def sweep(self, agent_id: str, p: int, q: int) -> Sweep | None:
        for sw in self.uav_sweeps[agent_id].get(p, ()):
            if sw.target == q:
                return sw
        return None


def triangular_grid(
    region: BaseGeometry, spacing: float, anchors: Sequence[XY], angle_steps: int = 60
) -> tuple[list[XY], float]:
    """A triangular lattice of `spacing` in `region`, rotated and shifted to hit most anchors.

    "We orient the grid such that maximum overlap is achieved with P_g": every
    rotation in [0, 60) degrees and every lattice through one anchor is
    scored by how many anchors lie within a tenth of the spacing of a lattice
    point; the best lattice is cropped to the region.
    """
    pts = np.asarray(anchors, dtype=float)
    tol = 0.1 * spacing
    best: tuple[int, float, float, XY] = (-1, 0.0, 0.0, (0.0, 0.0))
    for step in range(angle_steps):
        theta = math.radians(60.0 * step / angle_steps)
        basis = _basis(theta, spacing)
        inv = np.linalg.inv(basis)
        for origin in pts:
            uv = (pts - origin) @ inv.T
            snapped = _nearest_lattice(uv, basis)
            err = np.linalg.norm(snapped - (pts - origin), axis=1)
            score = int(np.count_nonzero(err <= tol))
            if score > best[0]:
                best = (score, theta, 0.0, (float(origin[0]), float(origin[1])))
    _, theta, _, origin = best
    basis = _basis(theta, spacing)
    minx, miny, maxx, maxy = region.bounds
    corners = np.array([[minx, miny], [minx, maxy], [maxx, miny], [maxx, maxy]]) - origin
    uv = corners @ np.linalg.inv(basis).T
    lo = np.floor(uv.min(axis=0)).astype(int) - 1
    hi = np.ceil(uv.max(axis=0)).astype(int) + 1
    grid: list[XY] = []
    fence = region.buffer(1.0)
    for i in range(lo[0], hi[0] + 1):
        for j in range(lo[1], hi[1] + 1):
            x, y = basis @ np.array([i, j], dtype=float) + origin
            if fence.contains(Point(x, y)):
                grid.append((float(x), float(y)))
    return grid, theta


def _basis(theta: float, spacing: float) -> np.ndarray:
    a1 = (math.cos(theta), math.sin(theta))
    a2 = (math.cos(theta + math.pi / 3), math.sin(theta + math.pi / 3))
    return spacing * np.array([[a1[0], a2[0]], [a1[1], a2[1]]])


def _nearest_lattice(uv: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """The nearest lattice point to each fractional coordinate (checks the 4 corners)."""
    base = np.floor(uv)

    def corner(du: float, dv: float) -> tuple[np.ndarray, np.ndarray]:
        cand = (base + np.array([du, dv])) @ basis.T
        return cand, np.linalg.norm(cand - uv @ basis.T, axis=1)

    best, best_d = corner(0.0, 0.0)
    for du, dv in ((0.0, 1.0), (1.0, 0.0), (1.0, 1.0)):
        cand, d = corner(du, dv)
        closer = d < best_d
        best = np.where(closer[:, None], cand, best)
        best_d = np.minimum(d, best_d)
    return best


def _add_unique(nodes: list[XY], p: XY) -> int:
    for i, q in enumerate(nodes):
        if math.dist(p, q) < _SAME_M:
            return i
    nodes.append((float(p[0]), float(p[1])))
    return len(nodes) - 1


def build_sampled_system(
    problem: PlanningProblem,
    *,
    extra_uav_nodes: Iterable[XY] = (),
    extra_ugv_nodes: Iterable[XY] = (),
) -> SampledSystem:
    """Build S_d for `problem`, containing the extra points (for recursive feasibility)."""
    step = problem.settings.time_step_s
    road = _road_nodes(problem, extra_ugv_nodes)
    air, grid, depot_node, site_node = _air_nodes(problem, road, extra_uav_nodes)
    ugv_to_uav = tuple(range(len(road)))
    site_road_node = _site_road_nodes(problem, road)

    a = np.asarray(air)
    uav_dist = np.linalg.norm(a[:, None, :] - a[None, :, :], axis=2)
    road_dist = np.asarray(problem.world.roads.distances_between(road))
    uav_neighbours, uav_levels = _uav_tables(problem, uav_dist, len(air))
    ugv_neighbours, ugv_levels, ugv_edge_cost = _ugv_tables(problem, road_dist, len(road))

    sweeps = _sweeps(problem, road, road_dist, site_road_node)
    uav_sweeps = {
        agent.id: {
            i: tuple(sw for sw in options if sw.length_m <= agent.max_speed_mps * step)
            for i, options in sweeps.items()
        }
        for agent in problem.uavs
    }

    start_node: dict[str, int] = {}
    for v in problem.start.vehicles:
        nodes = air if v.type == "uav" else road
        start_node[v.id] = _nearest(nodes, (v.x, v.y))

    return SampledSystem(
        problem=problem,
        step_s=step,
        uav_nodes=tuple(air),
        ugv_nodes=tuple(road),
        ugv_to_uav=ugv_to_uav,
        grid=tuple(grid),
        depot_node=depot_node,
        site_node=site_node,
        site_road_node=site_road_node,
        uav_neighbours=uav_neighbours,
        uav_dist=uav_dist,
        ugv_neighbours=ugv_neighbours,
        ugv_road_dist=road_dist,
        ugv_edge_cost=ugv_edge_cost,
        uav_levels=uav_levels,
        ugv_levels=ugv_levels,
        start_node=start_node,
        uav_sweeps=uav_sweeps,
    )


def _road_nodes(problem: PlanningProblem, extra: Iterable[XY]) -> list[XY]:
    """P_g: road samples, depots and UGV starts on the road, task sites on the road."""
    world, settings = problem.world, problem.settings
    tol = world.road_tolerance_m
    road: list[XY] = [(s.x, s.y) for s in world.roads.sample(settings.road_spacing_m)]
    for d in world.depots:
        if world.roads.distance_to_road(d.x, d.y) <= tol:
            _add_unique(road, (d.x, d.y))
    for s in problem.sites:
        if world.roads.distance_to_road(s.x, s.y) <= tol:
            _add_unique(road, (s.x, s.y))
    for v in problem.start.vehicles:
        if v.type == "ugv":
            _add_unique(road, (v.x, v.y))
    for p in extra:
        _add_unique(road, p)
    return road


def _air_nodes(
    problem: PlanningProblem, road: list[XY], extra: Iterable[XY]
) -> tuple[list[XY], list[XY], dict[str, int], dict[str, int]]:
    """P_a (P_g first), the grid points kept in it, and the depots' and sites' nodes.

    The oriented grid is cropped to the convex hull of the region of operation, without
    the points that duplicate a road point.
    """
    world, settings = problem.world, problem.settings
    region_pts = [pt for _, line in world.roads.polylines for pt in line]
    region_pts += [(d.x, d.y) for d in world.depots] + [(s.x, s.y) for s in problem.sites]
    region_pts += [(v.x, v.y) for v in problem.start.vehicles]
    hull = MultiPoint(region_pts).convex_hull
    grid_all, _ = triangular_grid(hull, settings.grid_spacing_m, road)
    redundant = 0.3 * settings.grid_spacing_m
    grid = [g for g in grid_all if min(math.dist(g, r) for r in road) > redundant]
    air: list[XY] = list(road)
    for g in grid:
        _add_unique(air, g)
    depot_node = {d.id: _add_unique(air, (d.x, d.y)) for d in world.depots}
    site_node = {s.id: _add_unique(air, (s.x, s.y)) for s in problem.sites}
    for v in problem.start.vehicles:
        if v.type == "uav":
            _add_unique(air, (v.x, v.y))
    for p in extra:
        _add_unique(air, p)
    return air, grid, depot_node, site_node


def _site_road_nodes(problem: PlanningProblem, road: list[XY]) -> dict[str, int]:
    """Task site id -> P_g index, for the sites on the road (the last matching node)."""
    site_road_node = {}
    for s in problem.sites:
        for i, r in enumerate(road):
            if math.dist(r, (s.x, s.y)) < _SAME_M:
                site_road_node[s.id] = i
    return site_road_node


def _uav_tables(
    problem: PlanningProblem, uav_dist: np.ndarray, n_air: int
) -> tuple[dict[str, tuple[tuple[int, ...], ...]], dict[str, UavLevels]]:
    """Per UAV: the nodes within one step's flight of each node, and the energy levels."""
    step, rules = problem.settings.time_step_s, problem.rules
    uav_neighbours, uav_levels = {}, {}
    for agent in problem.uavs:
        spec = agent.spec
        reach = spec.max_speed_mps * step
        uav_neighbours[agent.id] = tuple(
            tuple(int(q) for q in np.flatnonzero((uav_dist[p] <= reach + 1e-6) & (uav_dist[p] > 0)))
            for p in range(n_air)
        )
        uav_levels[agent.id] = _uav_levels(problem, agent, spec, rules, step)
    return uav_neighbours, uav_levels


def _ugv_tables(
    problem: PlanningProblem, road_dist: np.ndarray, n_road: int
) -> tuple[
    dict[str, tuple[tuple[int, ...], ...]],
    dict[str, UgvLevels],
    dict[str, dict[tuple[int, int], int]],
]:
    """Per UGV: the road nodes within one step's drive, the energy levels, each edge's cost."""
    step, rules = problem.settings.time_step_s, problem.rules
    ugv_neighbours, ugv_levels, ugv_edge_cost = {}, {}, {}
    for ugv in problem.ugvs:
        ugv_spec = ugv.spec
        reach = ugv_spec.max_speed_mps * step
        ugv_neighbours[ugv.id] = tuple(
            tuple(
                int(q) for q in np.flatnonzero((road_dist[p] <= reach + 1e-6) & (road_dist[p] > 0))
            )
            for p in range(n_road)
        )
        lv = _ugv_levels(problem, ugv, ugv_spec, rules, step)
        ugv_levels[ugv.id] = lv
        ugv_edge_cost[ugv.id] = {
            (p, q): math.ceil(ugv_spec.move_energy(road_dist[p, q] / step, step) / lv.unit_j - 1e-9)
            for p in range(n_road)
            for q in ugv_neighbours[ugv.id][p]
        }
    return ugv_neighbours, ugv_levels, ugv_edge_cost


def _nearest(nodes: Sequence[XY], p: XY) -> int:
    """The index of the first node nearest to `p`."""
    return min(range(len(nodes)), key=lambda i: math.dist(nodes[i], p))


def _sweeps(
    problem: PlanningProblem,
    road: list[XY],
    road_dist: np.ndarray,
    site_road_node: dict[str, int],
) -> dict[int, tuple[Sweep, ...]]:
    """Road flights worth having: those that pass at least one task site between their ends."""
    reach = max((a.max_speed_mps for a in problem.uavs), default=0.0) * problem.settings.time_step_s
    roads = problem.world.roads
    radius = problem.world.visit_radius_m
    on_road = {site: road[i] for site, i in site_road_node.items()}
    out: dict[int, tuple[Sweep, ...]] = {}
    all_paths = roads.paths_between(road, reach + 1e-6)
    for i in range(len(road)):
        options = []
        for j in range(len(road)):
            if j == i or road_dist[i, j] > reach + 1e-6 or (i, j) not in all_paths:
                continue
            path = tuple(all_paths[(i, j)])
            line = LineString(path) if len(path) > 1 else None
            if line is None:
                continue
            covers = frozenset(
                site
                for site, xy in on_road.items()
                if math.dist(xy, road[i]) > _SAME_M
                and math.dist(xy, road[j]) > _SAME_M
                and line.distance(Point(xy)) <= radius
            )
            if covers:
                options.append(Sweep(j, float(road_dist[i, j]), path, covers))
        out[i] = tuple(options)
    return out


def charge_time_per_step(rules: GroundRules, step_s: float) -> float:
    """Seconds of a ground step that charge: a landing and a take-off may both fall in it."""
    return max(0.0, step_s - rules.landing_time_s - rules.takeoff_time_s)


def _uav_levels(
    problem: PlanningProblem, agent: UavAgent, spec: UavSpec, rules: GroundRules, step: float
) -> UavLevels:
    n = problem.settings.uav_energy_levels
    unit = spec.capacity_j / n
    classes = 4
    reach = spec.max_speed_mps * step
    radii = tuple(reach * (j + 1) / classes for j in range(classes))
    costs = []
    lo = 0.0
    for r in radii:
        ds = np.linspace(lo, r, 400)
        worst = max(flight_energy(spec, rules, float(d), step)[0] for d in ds)
        costs.append(math.ceil(worst / unit - 1e-9))
        lo = r
    hover = math.ceil(spec.hover_energy(step) / unit - 1e-9)
    # The continuous model pays a take-off at the end of the ground segment it ends: the
    # discrete model charges it to a ground step whose next step is airborne.
    takeoff = math.ceil(rules.takeoff_energy_j / unit - 1e-9)
    landed = 0 if rules.off_pad_landing else hover
    t_charge = charge_time_per_step(rules, step)
    table = tuple(
        min(n, math.floor(spec.charged(b * unit, t_charge) / unit + 1e-9)) for b in range(n + 1)
    )
    gain = math.floor(spec.charge.power_w * t_charge / unit + 1e-9)

    state = problem.start.vehicle(agent.id)
    return UavLevels(
        levels=n,
        unit_j=unit,
        start=min(n, math.floor(state.energy_j / unit + 1e-9)),
        reserve=math.ceil(agent.reserve_j / unit - 1e-9),
        class_radius_m=radii,
        class_cost=tuple(costs),
        hover_cost=hover,
        takeoff_cost=takeoff,
        landed_cost=landed,
        charge_gain=gain,
        charge_table=table,
    )


def _ugv_levels(
    problem: PlanningProblem, agent: UgvAgent, spec: UgvSpec, rules: GroundRules, step: float
) -> UgvLevels:
    n = problem.settings.ugv_energy_levels
    unit = spec.capacity_j / n
    t_charge = charge_time_per_step(rules, step)
    worst_gain = max((u.spec.charge.power_w * t_charge for u in problem.uavs), default=0.0)
    state = problem.start.vehicle(agent.id)
    return UgvLevels(
        levels=n,
        unit_j=unit,
        start=min(n, math.floor(state.energy_j / unit + 1e-9)),
        reserve=math.ceil(agent.reserve_j / unit - 1e-9),
        wait_cost=math.ceil(spec.move_energy(0.0, step) / unit - 1e-9),
        pay_per_charge=math.ceil(rules.ugv_charge_efficiency * worst_gain / unit - 1e-9),
    )
