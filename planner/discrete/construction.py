"""A constructive plan in the sampled system S_d, in milliseconds.

Vehicles act step by step: each UGV drives to the nearest unclaimed road
site; each UAV flies to the nearest unclaimed site it can reach while keeping
enough energy to reach a charging depot afterwards (the invariant that makes
the plan feasible by construction), and recharges on a depot pad, or on a
UGV that passes within one step, when no site is affordable. When nothing is
left to claim, UAVs go to the nearest depot or stay docked on their UGV.

The result is an execution trajectory of S_d (it is checked against T_d) and
serves TDO as an upper bound on the horizon and as a warm start.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

from planner.discrete.system import SampledSystem, Sweep
from planner.discrete.trajectory import (
    DiscreteTrajectory,
    UavAction,
    UavStep,
    UgvStep,
    on_ground,
    transition_errors,
)
from planner.model.errors import InfeasibleError

__all__ = [
    "DEFAULT_STARTS",
    "GreedyParams",
    "construct_candidates",
    "construct_discrete",
    "construct_pass",
    "iter_candidates",
]

# Per source node: (hops, energy) to every node, and the first hop towards it.
_Paths = tuple[list[list[tuple[float, float]]], list[list[int]]]


@dataclass(slots=True)
class _Uav:
    id: str
    node: int
    level: int
    host: str | None = None  # UGV it is docked on
    charging: bool = False
    on_ground: bool = False  # the last step was spent on the ground
    steps: list[UavStep] = field(default_factory=list)


@dataclass(slots=True)
class _Ugv:
    id: str
    node: int
    level: int
    steps: list[UgvStep] = field(default_factory=list)


def _paths(system: SampledSystem, uav: str) -> _Paths:
    """All-pairs (hops, energy) lexicographic shortest paths and their first hops.

    An unreachable node's (hops, energy) is (inf, inf), so the pairs are floats.
    """
    n = len(system.uav_nodes)
    lv = system.uav_levels[uav]
    neigh = system.uav_neighbours[uav]
    cost = [[lv.class_cost[system.uav_class_of(uav, p, q)] for q in neigh[p]] for p in range(n)]
    best: list[list[tuple[float, float]]] = []
    first: list[list[int]] = []
    for src in range(n):
        dist = [(math.inf, math.inf)] * n
        hop = [-1] * n
        dist[src] = (0, 0)
        heap = [(0, 0, src)]
        while heap:
            h, e, p = heapq.heappop(heap)
            if (h, e) > dist[p]:
                continue
            for q, c in zip(neigh[p], cost[p], strict=True):
                cand = (h + 1, e + c)
                if cand < dist[q]:
                    dist[q] = cand
                    hop[q] = q if p == src else hop[p]
                    heapq.heappush(heap, (cand[0], cand[1], q))
        best.append(dist)
        first.append(hop)
    return best, first


def _energy_to(system: SampledSystem, uav: str, targets: set[int]) -> list[float]:
    """Least energy (levels) from every node to any of `targets` (reverse Dijkstra)."""
    n = len(system.uav_nodes)
    lv = system.uav_levels[uav]
    neigh = system.uav_neighbours[uav]
    dist = [math.inf] * n
    heap = []
    for t in targets:
        dist[t] = 0
        heap.append((0, t))
    heapq.heapify(heap)
    while heap:
        e, q = heapq.heappop(heap)
        if e > dist[q]:
            continue
        for p in neigh[q]:  # neighbour relation is symmetric (distance-based)
            c = e + lv.class_cost[system.uav_class_of(uav, p, q)]
            if c < dist[p]:
                dist[p] = c
                heapq.heappush(heap, (c, p))
    return dist


@dataclass(frozen=True, slots=True)
class GreedyParams:
    """Knobs of the constructive rules; a multi-start tries several."""

    ugv_far_weight: float = 1.0  # how strongly a UGV prefers sites far from charging depots
    reverse_uavs: bool = False  # which UAV chooses first
    min_sweep_sites: int = 2  # a sweep must pass at least this many unclaimed sites


DEFAULT_STARTS: tuple[GreedyParams, ...] = (
    GreedyParams(1.0),
    GreedyParams(2.0),
    GreedyParams(0.0, reverse_uavs=True, min_sweep_sites=1),
)


def construct_candidates(
    system: SampledSystem, starts: tuple[GreedyParams, ...] = DEFAULT_STARTS
) -> list[DiscreteTrajectory]:
    """Every multi-start's best pass (duplicates removed), shortest horizon first."""
    out = list(iter_candidates(system, starts))
    if not out:
        raise InfeasibleError("no constructive start found a plan")
    return sorted(out, key=lambda t: t.horizon)


def iter_candidates(
    system: SampledSystem, starts: tuple[GreedyParams, ...] = DEFAULT_STARTS
) -> Iterator[DiscreteTrajectory]:
    """Each multi-start's best pass in the order of `starts`, duplicates and dead ends skipped.

    Lazy, so a caller with a deadline can stop between starts (each takes ~0.3 s on
    arl-corridor).
    """
    seen: set[tuple[object, ...]] = set()
    for params in starts:
        try:
            traj = construct_discrete(system, params)
        except InfeasibleError:
            continue
        key = tuple(st.node for steps in traj.uav.values() for st in steps)
        if key not in seen:
            seen.add(key)
            yield traj


def construct_discrete(
    system: SampledSystem, params: GreedyParams = GreedyParams()
) -> DiscreteTrajectory:
    """The better of two constructive passes (see `construct_pass`).

    If the first pass gets stuck (say a UAV in the air cannot reach a depot on
    what it has left), the second still runs, with the UGVs' routes driven by
    their own rules alone, so UAVs may plan to meet a UGV.
    """
    try:
        first: DiscreteTrajectory | None = construct_pass(system, params=params)
    except InfeasibleError:
        first = None
    if first is not None:
        routes = {g: [st.node for st in steps] for g, steps in first.ugv.items()}
    else:
        routes = _ugv_alone_routes(system, params)
    try:
        second = construct_pass(system, ugv_routes=routes, params=params)
    except InfeasibleError:
        if first is None:
            raise
        return first
    return second if first is None or second.horizon < first.horizon else first


def _ugv_alone_routes(system: SampledSystem, params: GreedyParams) -> dict[str, list[int]]:
    """Each UGV's route if it drove to road sites by its own rule, nobody else visiting any."""
    s = system
    k_max = s.problem.settings.max_horizon_steps
    routes: dict[str, list[int]] = {}
    for a in s.problem.ugvs:
        g = _Ugv(a.id, s.start_node[a.id], s.ugv_levels[a.id].start)
        remaining = {site for site in s.site_road_node}
        route = [g.node]
        for _ in range(k_max):
            remaining.discard(next((x for x, n in s.site_road_node.items() if n == g.node), ""))
            if not remaining:
                break
            g.node = _ugv_choice(s, g, remaining, set(), params.ugv_far_weight)
            route.append(g.node)
        routes[a.id] = route
    return routes


def _reach_charging(
    s: SampledSystem, uav: str, routes: dict[str, list[int]], k_max: int, fallback: list[float]
) -> list[list[float]]:
    """R[k][p]: least energy (levels) from node p at step k to a charging depot or a UGV pad.

    The UGVs follow known routes, so a UAV may plan to meet one where it will
    be (a backward dynamic programme over the steps).
    """
    lv = s.uav_levels[uav]
    n = len(s.uav_nodes)
    charging = {s.depot_node[d.id] for d in s.problem.world.depots if d.charges_uavs}
    hosts = [g for g in routes if s.problem.ugv(g).spec.pads > 0]
    neigh = s.uav_neighbours[uav]
    cost = [[lv.class_cost[s.uav_class_of(uav, p, q)] for q in neigh[p]] for p in range(n)]
    table: list[list[float]] = [list(fallback) for _ in range(k_max + 1)]
    for k in range(k_max - 1, -1, -1):
        at_ugv = {s.ugv_to_uav[routes[g][min(k, len(routes[g]) - 1)]] for g in hosts}
        row, nxt = table[k], table[k + 1]
        for p in range(n):
            if p in charging or p in at_ugv:
                row[p] = 0.0
                continue
            best = lv.landed_cost + nxt[p]
            for q, c in zip(neigh[p], cost[p], strict=True):
                best = min(best, c + nxt[q])
            row[p] = min(best, fallback[p])
    return table


def construct_pass(
    system: SampledSystem,
    ugv_routes: dict[str, list[int]] | None = None,
    params: GreedyParams = GreedyParams(),
) -> DiscreteTrajectory:
    """A feasible trajectory of S_d, or `InfeasibleError` if the greedy rules get stuck.

    Without `ugv_routes` each UGV drives greedily and UAVs count only on
    depots to recharge; with them the UGVs follow the routes and UAVs may plan
    to recharge on a UGV where it will be.
    """
    s = system
    p = s.problem
    rules = p.rules
    k_max = p.settings.max_horizon_steps
    charging_depots = {s.depot_node[d.id] for d in p.world.depots if d.charges_uavs}
    depot_nodes = set(s.depot_node.values())
    # Docking on a UGV is used only where the rules let a moving UGV take UAVs.
    ugv_docking = (
        rules.ugv_max_speed_docking_mps is None and rules.ugv_max_speed_charging_mps is None
    )
    # A UAV standing at the start takes off like one that spent the last step on the ground.
    standing = {v.id for v in p.start.vehicles if v.type == "uav" and not v.airborne}
    uavs = [
        _Uav(a.id, s.start_node[a.id], s.uav_levels[a.id].start, on_ground=a.id in standing)
        for a in p.uavs
    ]
    order = list(reversed(uavs)) if params.reverse_uavs else uavs
    ugvs = [_Ugv(a.id, s.start_node[a.id], s.ugv_levels[a.id].start) for a in p.ugvs]
    paths = {u.id: _paths(s, u.id) for u in uavs}
    # Safe places: a charging depot, or any depot to end on (a UAV that lands on a depot that
    # does not charge has finished its work there).
    to_charge = {u.id: _energy_to(s, u.id, depot_nodes) for u in uavs}
    reach: dict[str, list[list[float]]] = {}
    if ugv_routes is not None and ugv_docking:
        reach = {u.id: _reach_charging(s, u.id, ugv_routes, k_max, to_charge[u.id]) for u in uavs}

    def need_for(uid: str) -> Callable[[int, int], float]:
        def need(node: int, k_arrive: int) -> float:
            if uid in reach and k_arrive <= k_max:
                return reach[uid][k_arrive][node]
            return to_charge[uid][node]

        return need

    remaining = set(s.site_node)

    def mark_visited() -> None:
        for site in list(remaining):
            node, road = s.site_node[site], s.site_road_node.get(site)
            if any(u.node == node for u in uavs) or (
                road is not None and any(g.node == road for g in ugvs)
            ):
                remaining.discard(site)

    def ended(u: _Uav) -> bool:
        return u.node in depot_nodes or u.host is not None

    mark_visited()
    for k in range(k_max + 1):
        if not remaining and all(ended(u) for u in uavs):
            for u in uavs:
                u.steps.append(UavStep(u.node, u.level, None))
            for g in ugvs:
                g.steps.append(UgvStep(g.node, g.level, False))
            traj = DiscreteTrajectory(
                s, k, {u.id: tuple(u.steps) for u in uavs}, {g.id: tuple(g.steps) for g in ugvs}
            )
            errors = transition_errors(traj)
            if errors:
                raise InfeasibleError(f"constructive plan left T_d: {errors[0]}")
            return traj
        if k == k_max:
            break
        claimed: set[str] = set()
        # UGVs first: their next nodes are where UAVs may dock.
        ugv_next: dict[str, int] = {}
        for g in ugvs:
            if ugv_routes is not None:
                route = ugv_routes[g.id]
                ugv_next[g.id] = route[min(k + 1, len(route) - 1)]
            else:
                ugv_next[g.id] = _ugv_choice(s, g, remaining, claimed, params.ugv_far_weight)
        ugv_load = {g.id: 0 for g in ugvs}
        ugv_pay = {g.id: 0 for g in ugvs}
        depot_load: dict[int, int] = {}
        swept: set[str] = set()
        for u in order:
            lv = s.uav_levels[u.id]
            # Taking off from a ground step costs that step the take-off energy: decide with
            # it deducted, and keep it deducted if the choice is airborne.
            on_pad_level = u.level
            if u.on_ground and lv.takeoff_cost:
                u.level -= lv.takeoff_cost
            action, nxt, host = _uav_choice(
                s,
                u,
                remaining,
                claimed,
                paths[u.id],
                need_for(u.id),
                k,
                charging_depots,
                depot_nodes,
                ugvs if ugv_docking else [],
                ugv_next,
                ugv_load,
                params.min_sweep_sites,
            )
            if on_ground(s, UavStep(u.node, u.level, action, host)):
                u.level = on_pad_level
            elif u.level < lv.reserve:
                raise InfeasibleError(f"{u.id} cannot afford its take-off at step {k}")
            if action is UavAction.FLY:
                new_level = u.level - lv.class_cost[s.uav_class_of(u.id, u.node, nxt)]
            elif action is UavAction.SWEEP:
                sw = s.sweep(u.id, u.node, nxt)
                if sw is None:
                    raise InfeasibleError(f"{u.id}: no sweep {u.node}->{nxt}")
                new_level = u.level - lv.class_cost[s.uav_class_of_distance(u.id, sw.length_m)]
                swept.update(sw.covers)
            elif action is UavAction.DOCK:
                if host is None:
                    raise InfeasibleError(f"{u.id} docks at step {k} without a host")
                new_level = lv.charged(u.level)
                ugv_pay[host] += s.ugv_levels[host].pay_per_charge
                ugv_load[host] += 1
            elif u.node in charging_depots:
                new_level = lv.charged(u.level)
                depot_load[u.node] = depot_load.get(u.node, 0) + 1
            elif u.node in depot_nodes:
                new_level = u.level
            else:
                new_level = u.level - lv.landed_cost
            if new_level < lv.reserve:
                raise InfeasibleError(f"{u.id} cannot keep its reserve at step {k}")
            # Step 0's boundary is the start itself: its flight pays the take-off
            # (planner.discrete.trajectory.start_takeoff_cost), the start level stays as it was.
            u.steps.append(UavStep(u.node, on_pad_level if k == 0 else u.level, action, host))
            u.node, u.level = nxt, new_level
            u.host = host
            u.charging = action is not UavAction.FLY and new_level > u.steps[-1].level
            u.on_ground = on_ground(s, u.steps[-1])
        for g in ugvs:
            lv_g = s.ugv_levels[g.id]
            nxt = ugv_next[g.id]
            moving = nxt != g.node
            cost = s.ugv_edge_cost[g.id][(g.node, nxt)] if moving else lv_g.wait_cost
            new_level = g.level - cost - ugv_pay[g.id]
            if new_level < lv_g.reserve:
                raise InfeasibleError(f"{g.id} runs out of energy at step {k}")
            g.steps.append(UgvStep(g.node, g.level, moving))
            g.node, g.level = nxt, new_level
        for d in p.world.depots:
            node = s.depot_node[d.id]
            if d.uav_pads is not None and depot_load.get(node, 0) > d.uav_pads:
                raise InfeasibleError(f"depot {d.id} pads overbooked at step {k}")
        remaining.difference_update(swept)
        mark_visited()
    raise InfeasibleError(f"the constructive rules did not finish within {k_max} steps")


def _site_at(s: SampledSystem, node: int) -> str | None:
    for site, n in s.site_node.items():
        if n == node:
            return site
    return None


def _best_sweep(
    s: SampledSystem,
    u: _Uav,
    remaining: set[str],
    claimed: set[str],
    need: Callable[[int, int], float],
    k: int,
    spare: int,
    min_sites: int = 2,
) -> Sweep | None:
    """The affordable sweep from u's node that passes the most unclaimed sites (at least 2)."""
    lv = s.uav_levels[u.id]
    best: tuple[tuple[int, float], Sweep] | None = None
    for sw in s.uav_sweeps[u.id].get(u.node, ()):
        cost = lv.class_cost[s.uav_class_of_distance(u.id, sw.length_m)]
        if cost + need(sw.target, k + 1) > spare:
            continue
        new = {x for x in sw.covers if x in remaining and x not in claimed}
        end_site = _site_at(s, sw.target)
        if end_site is not None and end_site in remaining and end_site not in claimed:
            new.add(end_site)
        if len(new) < min_sites:
            continue
        key = (len(new), -sw.length_m)
        if best is None or key > best[0]:
            best = (key, sw)
    return None if best is None else best[1]


def _far_from_charging(s: SampledSystem, site: str) -> float:
    nodes = [s.depot_node[d.id] for d in s.problem.world.depots if d.charges_uavs]
    if not nodes:
        return 0.0
    return float(min(s.uav_dist[s.site_node[site], n] for n in nodes))


def _ugv_choice(
    s: SampledSystem, g: _Ugv, remaining: set[str], claimed: set[str], far_weight: float = 1.0
) -> int:
    """The next road node toward the nearest unclaimed road site (by road distance)."""
    # Prefer road sites far from the UAVs' charging depots: UAVs reach the others cheaply.
    targets = [
        (
            float(s.ugv_road_dist[g.node, s.site_road_node[site]])
            - far_weight * _far_from_charging(s, site),
            site,
        )
        for site in remaining
        if site in s.site_road_node and site not in claimed
    ]
    if not targets:
        return g.node
    _, site = min(targets)
    claimed.add(site)
    goal = s.site_road_node[site]
    neigh = s.ugv_neighbours[g.id][g.node]
    if goal in neigh:
        return goal
    return min(neigh, key=lambda q: s.ugv_road_dist[q, goal]) if neigh else g.node


def _uav_choice(
    s: SampledSystem,
    u: _Uav,
    remaining: set[str],
    claimed: set[str],
    paths: _Paths,
    need: Callable[[int, int], float],
    k: int,
    charging_depots: set[int],
    depot_nodes: set[int],
    ugvs: list[_Ugv],
    ugv_next: dict[str, int],
    ugv_load: dict[str, int],
    min_sweep: int = 2,
) -> tuple[UavAction, int, str | None]:
    lv = s.uav_levels[u.id]
    dist, first = paths
    spare = u.level - lv.reserve

    def free_pad(g: _Ugv) -> bool:
        return ugv_load[g.id] < s.problem.ugv(g.id).spec.pads

    # Keep charging until the battery is full (the charging table stops gaining).
    if u.charging and lv.charged(u.level) > u.level:
        if u.host is not None:
            return UavAction.DOCK, s.ugv_to_uav[ugv_next[u.host]], u.host
        if u.node in charging_depots:
            return UavAction.STAY, u.node, None
    # A road sweep from here that passes the most unclaimed sites, if it passes several.
    sweep = _best_sweep(s, u, remaining, claimed, need, k, spare, min_sweep)
    if sweep is not None:
        claimed.update(sweep.covers & remaining)
        target_site = _site_at(s, sweep.target)
        if target_site is not None:
            claimed.add(target_site)
        return UavAction.SWEEP, sweep.target, None
    # The nearest affordable unclaimed site.
    best: tuple[tuple[float, float], str] | None = None
    for site in remaining:
        if site in claimed:
            continue
        node = s.site_node[site]
        if node == u.node:
            continue
        hops, energy = dist[u.node][node]
        if energy + need(node, k + int(hops)) <= spare:
            key = (hops, float(s.uav_dist[u.node, node]))
            if best is None or key < best[0]:
                best = (key, site)
    if best is not None:
        site = best[1]
        claimed.add(site)
        return UavAction.FLY, first[u.node][s.site_node[site]], None
    if not remaining or all(site in claimed for site in remaining):
        # Nothing left to claim: end on a depot or stay on the UGV.
        if u.host is not None:
            return UavAction.DOCK, s.ugv_to_uav[ugv_next[u.host]], u.host
        if u.node in depot_nodes:
            return UavAction.STAY, u.node, None
        goal = min(depot_nodes, key=lambda d: (dist[u.node][d], d))
        return UavAction.FLY, first[u.node][goal], None
    # Recharge: on a UGV standing here, or where one will be, else on a charging depot.
    if lv.charged(u.level) > u.level:
        if u.node in charging_depots:
            return UavAction.STAY, u.node, None
        for g in ugvs:
            if s.ugv_to_uav[g.node] == u.node and free_pad(g):
                return UavAction.DOCK, s.ugv_to_uav[ugv_next[g.id]], g.id
        options = [(lv.landed_cost + need(u.node, k + 1), UavAction.STAY, u.node)]
        for q in s.uav_neighbours[u.id][u.node]:
            c = lv.class_cost[s.uav_class_of(u.id, u.node, q)]
            options.append((c + need(q, k + 1), UavAction.FLY, q))
        best_cost, act, q = min(options, key=lambda o: (o[0], o[2]))
        hovering = act is UavAction.STAY and u.node not in depot_nodes and lv.landed_cost > 0
        if best_cost <= spare and not hovering:
            return act, q, None
    # A docked UAV with nothing to do stays on its UGV: hopping off where the UGV stands would
    # leave it on the ground where a ground station cannot easily pick it up again.
    if u.host is not None and any(g.id == u.host for g in ugvs):
        return UavAction.DOCK, s.ugv_to_uav[ugv_next[u.host]], u.host
    # Nothing to do from here: ride a UGV standing here, it may carry the UAV closer to work.
    for g in ugvs:
        if s.ugv_to_uav[g.node] == u.node and free_pad(g) and ugv_next[g.id] != g.node:
            return UavAction.DOCK, s.ugv_to_uav[ugv_next[g.id]], g.id
    reachable = [d for d in charging_depots if dist[u.node][d][1] <= spare]
    charger = min(reachable, key=lambda d: (dist[u.node][d], d)) if reachable else None
    if charger is None or charger == u.node:
        # On a depot that does not charge, with no charge in reach: its work ends here.
        return UavAction.STAY, u.node, None
    return UavAction.FLY, first[u.node][charger], None
