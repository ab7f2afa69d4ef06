"""A constructive plan in the sampled system S_d, in milliseconds.

Vehicles act step by step: each UGV drives to the nearest unclaimed road
site; each UAV flies to the nearest unclaimed site it can reach while keeping
enough energy to reach a charging depot afterwards (the invariant that makes
the plan feasible by construction), and recharges on a depot pad, or on a
UGV that passes within one step, when no site is affordable. When nothing is
left to claim, UAVs go to the nearest depot or stay docked on their UGV.
The rules are `planner.discrete.choices`; this module runs the passes.

Where UGVs cannot carry UAVs (`rules.ugv_carries_uavs: false`) the same rules run, but
a UAV docking on a UGV holds it parked for the step (`planner.discrete.choices`): a UGV
following a known route falls behind it by the steps it was held, and the UAVs' tables of
where they can meet it are redrawn for the delay.

The result is an execution trajectory of S_d (it is checked against T_d) and
serves TDO as an upper bound on the horizon and as a warm start.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

from planner.discrete.choices import (
    GreedyUav,
    GreedyUgv,
    Need,
    Step,
    energy_to,
    reach_charging,
    shortest_paths,
    uav_choice,
    ugv_choice,
)
from planner.discrete.system import SampledSystem
from planner.discrete.trajectory import (
    DiscreteTrajectory,
    UavAction,
    UavStep,
    UgvStep,
    on_ground,
    takes_off_from_ugv_at_start,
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
        g = GreedyUgv(a.id, s.start_node[a.id], s.ugv_levels[a.id].start)
        remaining = {site for site in s.site_road_node}
        route = [g.node]
        for _ in range(k_max):
            remaining.discard(next((x for x, n in s.site_road_node.items() if n == g.node), ""))
            if not remaining:
                break
            g.node = ugv_choice(s, g, remaining, set(), params.ugv_far_weight)
            route.append(g.node)
        routes[a.id] = route
    return routes


def construct_pass(
    system: SampledSystem,
    ugv_routes: dict[str, list[int]] | None = None,
    params: GreedyParams = GreedyParams(),
) -> DiscreteTrajectory:
    """A feasible trajectory of S_d, or `InfeasibleError` if the greedy rules get stuck.

    Without `ugv_routes` each UGV drives greedily and UAVs count only on
    depots to recharge; with them the UGVs follow the routes and UAVs may plan
    to recharge on a UGV where it will be (where UGVs cannot carry UAVs, a UGV
    falls behind its route by the steps UAVs docked on it hold it).
    """
    return _Pass(system, ugv_routes, params).run()


@dataclass
class _Tally:
    """What a step's UAV actions add up to: what the UGVs pay, depot pads used, sites swept."""

    ugv_pay: dict[str, int]
    depot_load: dict[int, int] = field(default_factory=dict)
    swept: set[str] = field(default_factory=set)


class _Pass:
    """One constructive pass: the vehicles as they move, the sites left, the UAVs' tables."""

    def __init__(
        self,
        system: SampledSystem,
        ugv_routes: dict[str, list[int]] | None,
        params: GreedyParams,
    ) -> None:
        s = self.s = system
        p = s.problem
        rules = p.rules
        self.ugv_routes = ugv_routes
        self.params = params
        self.k_max = p.settings.max_horizon_steps
        self.charging_depots = {s.depot_node[d.id] for d in p.world.depots if d.charges_uavs}
        self.depot_nodes = set(s.depot_node.values())
        # Docking on a UGV is used only where the rules let a moving UGV take UAVs.
        self.ugv_docking = (
            rules.ugv_max_speed_docking_mps is None and rules.ugv_max_speed_charging_mps is None
        )
        # A UAV standing at the start takes off like one that spent the last step on the ground.
        standing = {v.id for v in p.start.vehicles if v.type == "uav" and not v.airborne}
        self.uavs = [
            GreedyUav(
                a.id, s.start_node[a.id], s.uav_levels[a.id].start, on_ground=a.id in standing
            )
            for a in p.uavs
        ]
        self.order = list(reversed(self.uavs)) if params.reverse_uavs else self.uavs
        self.ugvs = [GreedyUgv(a.id, s.start_node[a.id], s.ugv_levels[a.id].start) for a in p.ugvs]
        self.paths = {u.id: shortest_paths(s, u.id) for u in self.uavs}
        # Safe places: a charging depot, or any depot to end on (a UAV that lands on a depot that
        # does not charge has finished its work there).
        self.to_charge = {u.id: energy_to(s, u.id, self.depot_nodes) for u in self.uavs}
        self.carries = rules.ugv_carries_uavs
        # Steps each UGV has been held behind its route (never, where UGVs carry UAVs).
        self.delay = {g.id: 0 for g in self.ugvs}
        self.reach: dict[str, list[list[float]]] = {}
        self.update_reach()
        self.remaining = set(s.site_node)

    def update_reach(self) -> None:
        """The UAVs' tables of where they can recharge, for the UGVs' routes as delayed."""
        if self.ugv_routes is None or not self.ugv_docking:
            return
        routes = {g: [r[0]] * self.delay[g] + r for g, r in self.ugv_routes.items()}
        self.reach = {
            u.id: reach_charging(self.s, u.id, routes, self.k_max, self.to_charge[u.id])
            for u in self.uavs
        }

    def run(self) -> DiscreteTrajectory:
        """Step until every site is visited and every UAV has ended, or the horizon runs out."""
        self.mark_visited()
        for k in range(self.k_max + 1):
            if not self.remaining and all(self.ended(u) for u in self.uavs):
                return self.finish(k)
            if k == self.k_max:
                break
            self.step(k)
        raise InfeasibleError(f"the constructive rules did not finish within {self.k_max} steps")

    def need_for(self, uid: str) -> Need:
        """need(node, k): the UAV's least energy from node at step k to a safe place."""
        reach, to_charge, k_max = self.reach, self.to_charge, self.k_max

        def need(node: int, k_arrive: int) -> float:
            if uid in reach and k_arrive <= k_max:
                return reach[uid][k_arrive][node]
            return to_charge[uid][node]

        return need

    def mark_visited(self) -> None:
        s = self.s
        for site in list(self.remaining):
            node, road = s.site_node[site], s.site_road_node.get(site)
            if any(u.node == node for u in self.uavs) or (
                road is not None and any(g.node == road for g in self.ugvs)
            ):
                self.remaining.discard(site)

    def ended(self, u: GreedyUav) -> bool:
        return u.node in self.depot_nodes or u.host is not None

    def finish(self, k: int) -> DiscreteTrajectory:
        """The trajectory of K = k steps, checked against T_d."""
        for u in self.uavs:
            u.steps.append(UavStep(u.node, u.level, None))
        for g in self.ugvs:
            g.steps.append(UgvStep(g.node, g.level, False))
        traj = DiscreteTrajectory(
            self.s,
            k,
            {u.id: tuple(u.steps) for u in self.uavs},
            {g.id: tuple(g.steps) for g in self.ugvs},
        )
        errors = transition_errors(traj)
        if errors:
            raise InfeasibleError(f"constructive plan left T_d: {errors[0]}")
        return traj

    def step(self, k: int) -> None:
        """Step k: the UGVs choose first (their next nodes are where UAVs may dock), then the
        UAVs in order, then everybody moves."""
        claimed: set[str] = set()
        ugv_next = self.ugv_targets(k, claimed)
        planned = dict(ugv_next)
        if k == 0 and not self.carries:
            self.hold_for_takeoffs(ugv_next)
        ugv_load = {g.id: 0 for g in self.ugvs}
        tally = _Tally({g.id: 0 for g in self.ugvs})
        step = Step(
            self.s,
            k,
            self.remaining,
            claimed,
            self.charging_depots,
            self.depot_nodes,
            self.ugvs if self.ugv_docking else [],
            ugv_next,
            ugv_load,
            self.params.min_sweep_sites,
            self.carries,
        )
        for u in self.order:
            self.move_uav(step, u, tally)
        self.note_holds(ugv_next, planned)
        self.move_ugvs(k, ugv_next, tally.ugv_pay)
        self.check_depot_pads(k, tally.depot_load)
        self.remaining.difference_update(tally.swept)
        self.mark_visited()

    def ugv_targets(self, k: int, claimed: set[str]) -> dict[str, int]:
        """Each UGV's node at the end of step k: along its route, or by its own rule."""
        ugv_next: dict[str, int] = {}
        for g in self.ugvs:
            if self.ugv_routes is not None:
                route = self.ugv_routes[g.id]
                ugv_next[g.id] = route[min(k + 1 - self.delay[g.id], len(route) - 1)]
            else:
                far_weight = self.params.ugv_far_weight
                ugv_next[g.id] = ugv_choice(self.s, g, self.remaining, claimed, far_weight)
        return ugv_next

    def hold_for_takeoffs(self, ugv_next: dict[str, int]) -> None:
        """A UGV that cannot carry UAVs waits in step 0 while UAVs standing on it at the
        start may take off from it (their take-off windows)."""
        for u in self.uavs:
            host = takes_off_from_ugv_at_start(self.s, u.id)
            if host is not None:
                ugv_next[host] = next(g.node for g in self.ugvs if g.id == host)

    def note_holds(self, ugv_next: dict[str, int], planned: dict[str, int]) -> None:
        """A UGV held where its route moves on falls a step behind it (rule: no carrying)."""
        held = False
        for g in self.ugvs:
            if self.ugv_routes is not None and ugv_next[g.id] != planned[g.id]:
                self.delay[g.id] += 1
                held = True
        if held:
            self.update_reach()

    def move_uav(self, step: Step, u: GreedyUav, tally: _Tally) -> None:
        """UAV u chooses its action in the step and takes it."""
        s, k = self.s, step.k
        lv = s.uav_levels[u.id]
        # Taking off from a ground step costs that step the take-off energy: decide with
        # it deducted, and keep it deducted if the choice is airborne.
        on_pad_level = u.level
        if u.on_ground and lv.takeoff_cost:
            u.level -= lv.takeoff_cost
            u.pad_level = on_pad_level
        action, nxt, host = uav_choice(step, u, self.paths[u.id], self.need_for(u.id))
        u.pad_level = None
        if on_ground(s, UavStep(u.node, u.level, action, host)):
            u.level = on_pad_level
        elif u.level < lv.reserve:
            raise InfeasibleError(f"{u.id} cannot afford its take-off at step {k}")
        new_level = self.level_after(step, u, action, nxt, host, tally)
        if new_level < lv.reserve:
            raise InfeasibleError(f"{u.id} cannot keep its reserve at step {k}")
        # Step 0's boundary is the start itself: its flight pays the take-off
        # (planner.discrete.trajectory.start_takeoff_cost), the start level stays as it was.
        u.steps.append(UavStep(u.node, on_pad_level if k == 0 else u.level, action, host))
        u.node, u.level = nxt, new_level
        u.host = host
        u.charging = action is not UavAction.FLY and new_level > u.steps[-1].level
        u.on_ground = on_ground(s, u.steps[-1])

    def level_after(
        self,
        step: Step,
        u: GreedyUav,
        action: UavAction,
        nxt: int,
        host: str | None,
        tally: _Tally,
    ) -> int:
        """u's level after its action; books what the action uses (UGV charge, pads, sweeps)."""
        s, k = self.s, step.k
        lv = s.uav_levels[u.id]
        if action is UavAction.FLY:
            return u.level - lv.class_cost[s.uav_class_of(u.id, u.node, nxt)]
        if action is UavAction.SWEEP:
            sw = s.sweep(u.id, u.node, nxt)
            if sw is None:
                raise InfeasibleError(f"{u.id}: no sweep {u.node}->{nxt}")
            new_level = u.level - lv.class_cost[s.uav_class_of_distance(u.id, sw.length_m)]
            tally.swept.update(sw.covers)
            return new_level
        if action is UavAction.DOCK:
            if host is None:
                raise InfeasibleError(f"{u.id} docks at step {k} without a host")
            new_level = lv.charged(u.level)
            tally.ugv_pay[host] += s.ugv_levels[host].pay_per_charge
            step.ugv_load[host] += 1
            return new_level
        if u.node in self.charging_depots:
            new_level = lv.charged(u.level)
            tally.depot_load[u.node] = tally.depot_load.get(u.node, 0) + 1
            return new_level
        if u.node in self.depot_nodes:
            return u.level
        return u.level - lv.landed_cost

    def move_ugvs(self, k: int, ugv_next: dict[str, int], ugv_pay: dict[str, int]) -> None:
        """Every UGV drives (or waits) to its next node, paying for the UAVs it charges."""
        s = self.s
        for g in self.ugvs:
            lv_g = s.ugv_levels[g.id]
            nxt = ugv_next[g.id]
            moving = nxt != g.node
            cost = s.ugv_edge_cost[g.id][(g.node, nxt)] if moving else lv_g.wait_cost
            new_level = g.level - cost - ugv_pay[g.id]
            if new_level < lv_g.reserve:
                raise InfeasibleError(f"{g.id} runs out of energy at step {k}")
            g.steps.append(UgvStep(g.node, g.level, moving))
            g.node, g.level = nxt, new_level

    def check_depot_pads(self, k: int, depot_load: dict[int, int]) -> None:
        for d in self.s.problem.world.depots:
            node = self.s.depot_node[d.id]
            if d.uav_pads is not None and depot_load.get(node, 0) > d.uav_pads:
                raise InfeasibleError(f"depot {d.id} pads overbooked at step {k}")
