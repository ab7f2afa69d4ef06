"""The rules of the constructive plan in S_d: what each vehicle does next, and what it can afford.

A UGV drives toward the nearest unclaimed road site (preferring sites far from
the UAVs' charging depots). A UAV's choice (`uav_choice`) takes the first rule
that applies: keep charging until full; sweep a road past several unclaimed
sites; fly toward the nearest unclaimed site it can afford while keeping enough
energy to reach safety afterwards (`energy_to` a depot, or `reach_charging` a
depot or a UGV pad where the UGV will be); once nothing is left, end on a depot
or stay on its UGV; recharge; else ride a UGV or fly to a charger.

Where UGVs cannot carry UAVs (`rules.ugv_carries_uavs: false`), a UAV that docks on a
UGV for a step holds it parked for that step (`Step.dock_on`), so it charges there and
takes off before the UGV drives on; a UAV neither rides a UGV to get somewhere nor stays
on one that has work left elsewhere.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable
from dataclasses import dataclass, field

from planner.discrete.system import SampledSystem, Sweep
from planner.discrete.trajectory import UavAction, UavStep, UgvStep

__all__ = [
    "GreedyUav",
    "GreedyUgv",
    "Need",
    "Paths",
    "Step",
    "energy_to",
    "reach_charging",
    "shortest_paths",
    "uav_choice",
    "ugv_choice",
]

# Per source node: (hops, energy) to every node, and the first hop towards it.
Paths = tuple[list[list[tuple[float, float]]], list[list[int]]]
# need(node, k): the least energy (levels) from `node` at step k to a safe place.
Need = Callable[[int, int], float]
_Choice = tuple[UavAction, int, str | None]


@dataclass(slots=True)
class GreedyUav:
    """A UAV as a constructive pass moves it: where it is, its level, its steps so far."""

    id: str
    node: int
    level: int
    host: str | None = None  # UGV it is docked on
    charging: bool = False
    on_ground: bool = False  # the last step was spent on the ground
    steps: list[UavStep] = field(default_factory=list)
    # On the ground, `level` is what is left after the take-off a flight would pay; this is
    # the level on the pad, what charging starts from (None in the air).
    pad_level: int | None = None

    @property
    def charge_from(self) -> int:
        return self.level if self.pad_level is None else self.pad_level


@dataclass(slots=True)
class GreedyUgv:
    """A UGV as a constructive pass moves it."""

    id: str
    node: int
    level: int
    steps: list[UgvStep] = field(default_factory=list)


@dataclass(frozen=True, slots=True)
class Step:
    """What the UAVs' choices in step k share; `claimed` and `ugv_load` fill up as they choose."""

    system: SampledSystem
    k: int
    remaining: set[str]  # task sites nobody has stood on
    claimed: set[str]  # sites a vehicle has chosen to go to in this step
    charging_depots: set[int]
    depot_nodes: set[int]
    ugvs: list[GreedyUgv]  # the UGVs a UAV may dock on (none where the rules forbid it)
    ugv_next: dict[str, int]  # each UGV's node at the end of the step
    ugv_load: dict[str, int]  # UAVs docked on each UGV in this step
    min_sweep: int  # a sweep must pass at least this many unclaimed sites
    carries: bool = True  # rules.ugv_carries_uavs: a UGV may drive with UAVs docked on it

    def free_pad(self, g: GreedyUgv) -> bool:
        return self.ugv_load[g.id] < self.system.problem.ugv(g.id).spec.pads

    def parked(self, host: str) -> bool:
        """Whether UGV `host` stays where it is for the step (or may carry UAVs anyway)."""
        return self.carries or self.ugv_next[host] == self._ugv(host).node

    def dock_on(self, host: str) -> _Choice:
        """Stay docked on (or dock on) `host` for the step, ending where it ends.

        A UGV that cannot carry UAVs waits for the step instead of driving on: the UAV
        charges on it parked (a hold the caller sees in `ugv_next`).
        """
        if not self.carries:
            self.ugv_next[host] = self._ugv(host).node
        return UavAction.DOCK, self.system.ugv_to_uav[self.ugv_next[host]], host

    def _ugv(self, host: str) -> GreedyUgv:
        return next(g for g in self.ugvs if g.id == host)


def shortest_paths(system: SampledSystem, uav: str) -> Paths:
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


def energy_to(system: SampledSystem, uav: str, targets: set[int]) -> list[float]:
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


def reach_charging(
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


def ugv_choice(
    s: SampledSystem, g: GreedyUgv, remaining: set[str], claimed: set[str], far_weight: float = 1.0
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


def _far_from_charging(s: SampledSystem, site: str) -> float:
    nodes = [s.depot_node[d.id] for d in s.problem.world.depots if d.charges_uavs]
    if not nodes:
        return 0.0
    return float(min(s.uav_dist[s.site_node[site], n] for n in nodes))


def uav_choice(step: Step, u: GreedyUav, paths: Paths, need: Need) -> _Choice:
    """UAV u's action in the step, its next node and its host, by the first rule that applies.

    Keep charging, sweep, fly toward the nearest affordable site, end once nothing is
    left, recharge, else ride a UGV or go to a charger (the module docstring). A chosen
    site is added to `step.claimed`.
    """
    spare = u.level - step.system.uav_levels[u.id].reserve
    return (
        _keep_charging(step, u)
        or _sweep(step, u, need, spare)
        or _nearest_site(step, u, paths, need, spare)
        or _nothing_left(step, u, paths)
        or _recharge(step, u, need, spare)
        or _idle(step, u, paths, spare)
    )


def _keep_charging(step: Step, u: GreedyUav) -> _Choice | None:
    """Keep charging until the battery is full (the charging table stops gaining)."""
    lv = step.system.uav_levels[u.id]
    if u.charging and lv.charged(u.charge_from) > u.charge_from:
        if u.host is not None:
            return step.dock_on(u.host)
        if u.node in step.charging_depots:
            return UavAction.STAY, u.node, None
    return None


def _sweep(step: Step, u: GreedyUav, need: Need, spare: int) -> _Choice | None:
    """A road sweep from here that passes the most unclaimed sites, if it passes several."""
    s, remaining, claimed = step.system, step.remaining, step.claimed
    sweep = _best_sweep(s, u, remaining, claimed, need, step.k, spare, step.min_sweep)
    if sweep is None:
        return None
    claimed.update(sweep.covers & remaining)
    target_site = _site_at(s, sweep.target)
    if target_site is not None:
        claimed.add(target_site)
    return UavAction.SWEEP, sweep.target, None


def _nearest_site(step: Step, u: GreedyUav, paths: Paths, need: Need, spare: int) -> _Choice | None:
    """The first hop toward the nearest affordable unclaimed site."""
    s, k = step.system, step.k
    dist, first = paths
    best: tuple[tuple[float, float], str] | None = None
    for site in step.remaining:
        if site in step.claimed:
            continue
        node = s.site_node[site]
        if node == u.node:
            continue
        hops, energy = dist[u.node][node]
        if energy + need(node, k + int(hops)) <= spare:
            key = (hops, float(s.uav_dist[u.node, node]))
            if best is None or key < best[0]:
                best = (key, site)
    if best is None:
        return None
    site = best[1]
    step.claimed.add(site)
    return UavAction.FLY, first[u.node][s.site_node[site]], None


def _nothing_left(step: Step, u: GreedyUav, paths: Paths) -> _Choice | None:
    """Nothing left to claim: end on a depot or stay on the UGV."""
    remaining = step.remaining
    if remaining and not all(site in step.claimed for site in remaining):
        return None
    if u.host is not None and step.parked(u.host):
        return step.dock_on(u.host)
    if u.node in step.depot_nodes:
        return UavAction.STAY, u.node, None
    dist, first = paths
    goal = min(step.depot_nodes, key=lambda d: (dist[u.node][d], d))
    return UavAction.FLY, first[u.node][goal], None


def _recharge(step: Step, u: GreedyUav, need: Need, spare: int) -> _Choice | None:
    """Recharge: on a UGV standing here, or where one will be, else on a charging depot."""
    s, k = step.system, step.k
    lv = s.uav_levels[u.id]
    if not lv.charged(u.charge_from) > u.charge_from:
        return None  # full: charging more buys nothing (on a UGV that cannot carry it, it
        # would only hold the UGV parked, step after step)
    if u.node in step.charging_depots:
        return UavAction.STAY, u.node, None
    for g in step.ugvs:
        if s.ugv_to_uav[g.node] == u.node and step.free_pad(g):
            return step.dock_on(g.id)
    options = [(lv.landed_cost + need(u.node, k + 1), UavAction.STAY, u.node)]
    for q in s.uav_neighbours[u.id][u.node]:
        c = lv.class_cost[s.uav_class_of(u.id, u.node, q)]
        options.append((c + need(q, k + 1), UavAction.FLY, q))
    best_cost, act, q = min(options, key=lambda o: (o[0], o[2]))
    hovering = act is UavAction.STAY and u.node not in step.depot_nodes and lv.landed_cost > 0
    if best_cost <= spare and not hovering:
        return act, q, None
    return None


def _idle(step: Step, u: GreedyUav, paths: Paths, spare: int) -> _Choice:
    """Nothing to do: stay docked, ride a UGV standing here, or go to a charger in reach."""
    s = step.system
    # A docked UAV with nothing to do stays on its UGV: hopping off where the UGV stands would
    # leave it on the ground where a ground station cannot easily pick it up again.
    # (A UGV that cannot carry UAVs is not held for one with nothing to do.)
    if u.host is not None and any(g.id == u.host for g in step.ugvs) and step.parked(u.host):
        return step.dock_on(u.host)
    # Nothing to do from here: ride a UGV standing here, it may carry the UAV closer to work.
    for g in step.ugvs if step.carries else ():
        if s.ugv_to_uav[g.node] == u.node and step.free_pad(g) and step.ugv_next[g.id] != g.node:
            return step.dock_on(g.id)
    dist, first = paths
    reachable = [d for d in step.charging_depots if dist[u.node][d][1] <= spare]
    charger = min(reachable, key=lambda d: (dist[u.node][d], d)) if reachable else None
    if charger is None or charger == u.node:
        # On a depot that does not charge, with no charge in reach: its work ends here.
        return UavAction.STAY, u.node, None
    return UavAction.FLY, first[u.node][charger], None


def _best_sweep(
    s: SampledSystem,
    u: GreedyUav,
    remaining: set[str],
    claimed: set[str],
    need: Need,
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


def _site_at(s: SampledSystem, node: int) -> str | None:
    for site, n in s.site_node.items():
        if n == node:
            return site
    return None
