"""The sampled system S_d: nodes, neighbours, levels, and conservativeness."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import MultiPoint, Point

from planner.continuous.implementation import simulate
from planner.discrete.system import build_sampled_system
from planner.discrete.to_plan import trajectory_to_plan
from planner.discrete.trajectory import (
    DiscreteTrajectory,
    UavAction,
    UavStep,
    UgvStep,
    airborne,
    on_ground,
    start_takeoff_cost,
    transition_errors,
)
from planner.model.problem import PlanningProblem
from tests.paths import ROOT
from tests.planner.scenarios import small_fleet
from vehicle_models.fleet import load_fleet


@pytest.fixture(scope="module")
def corridor():
    problem = PlanningProblem.from_fleet(load_fleet(ROOT / "configs/fleet.yaml"))
    return build_sampled_system(problem)


def test_road_points_are_uav_nodes(corridor):
    """P_g is a subset of P_a, so UAVs and UGVs can meet on road points."""
    for g, a in enumerate(corridor.ugv_to_uav):
        assert corridor.uav_nodes[a] == corridor.ugv_nodes[g]


def test_grid_inside_hull_and_not_duplicating_road(corridor):
    """Grid points lie in the convex hull and away from road points."""
    hull = MultiPoint(list(corridor.uav_nodes)).convex_hull.buffer(2)
    for g in corridor.grid:
        assert hull.contains(Point(g))
        assert min(math.dist(g, r) for r in corridor.ugv_nodes) > 0.3 * 1500 - 1e-6
    assert 30 <= len(corridor.grid) <= 80


def test_neighbours_within_one_step(corridor):
    """UAV neighbours are within 16 m/s * 300 s; UGV neighbours within 4.5 m/s * 300 s of road."""
    for p, neigh in enumerate(corridor.uav_neighbours["uav1"]):
        assert all(0 < corridor.uav_dist[p, q] <= 4800 + 1e-6 for q in neigh)
    for p, neigh in enumerate(corridor.ugv_neighbours["ugv1"]):
        assert neigh, "every road point has a neighbour"
        assert all(0 < corridor.ugv_road_dist[p, q] <= 1350 + 1e-6 for q in neigh)


def test_levels_round_costs_up_and_gains_down(corridor):
    """Costs are ceil, gains floor: a 4.8 km step costs ceil(Pe_a(16)*300/2877) = 27 levels."""
    lv = corridor.uav_levels["uav1"]
    assert lv.class_cost[-1] == math.ceil(251.01 * 300 / 2877)
    assert lv.charge_gain == math.floor(310.8 * 300 / 2877)
    assert all(b2 >= b1 for b1, b2 in zip(lv.charge_table, lv.charge_table[1:], strict=False))
    assert lv.charge_table[-1] == lv.levels


def _random_trajectory(system, choices):
    """A random execution trajectory of S_d for one UAV and one UGV, driven by `choices`."""
    u, g = "uav1", "ugv1"
    lv, lvg = system.uav_levels[u], system.ugv_levels[g]
    node, level = system.start_node[u], lv.start
    gnode, glevel = system.start_node[g], lvg.start
    depots = {n: d for d, n in system.depot_node.items()}
    uav, ugv = [], []
    docked = False
    prev_ground = False
    for c in choices:
        gneigh = system.ugv_neighbours[g][gnode]
        g_moving = bool(gneigh) and c % 2 == 0
        gnext = gneigh[c % len(gneigh)] if g_moving else gnode
        colocated = system.ugv_to_uav[gnode] == node
        pay = 0
        neigh = system.uav_neighbours[u][node]
        options = []
        for q in neigh:
            cost = lv.class_cost[system.uav_class_of(u, node, q)]
            if level - cost >= lv.reserve:
                options.append((UavAction.FLY, q, level - cost))
        stay_level = lv.charged(level) if node in depots else level - lv.landed_cost
        if node in depots and not system.problem.world.depot(depots[node]).charges_uavs:
            stay_level = level
        if stay_level >= lv.reserve:
            options.append((UavAction.STAY, node, stay_level))
        if colocated and (docked or c % 3 == 0):
            options.append((UavAction.DOCK, system.ugv_to_uav[gnext], lv.charged(level)))
        if not options:
            break
        action, nxt, new_level = options[(c // 7) % len(options)]
        step = UavStep(node, level, action, g if action is UavAction.DOCK else None)
        if not uav and airborne(system, step):
            # Step 0's flight pays a take-off from the start's pad (start_takeoff_cost).
            new_level -= start_takeoff_cost(system, u)
            if new_level < lv.reserve:
                break
        if prev_ground and airborne(system, step):
            # The ground step before pays this take-off (T_d's cross-step rule).
            level -= lv.takeoff_cost
            new_level -= lv.takeoff_cost
            if level < lv.reserve or new_level < lv.reserve:
                break
        prev_ground = on_ground(system, step)
        if action is UavAction.DOCK:
            pay = lvg.pay_per_charge
        cost_g = system.ugv_edge_cost[g][(gnode, gnext)] if g_moving else lvg.wait_cost
        if glevel - cost_g - pay < lvg.reserve:
            break
        uav.append(UavStep(node, level, action, g if action is UavAction.DOCK else None))
        ugv.append(UgvStep(gnode, glevel, g_moving))
        node, level, docked = nxt, new_level, action is UavAction.DOCK
        gnode, glevel = gnext, glevel - cost_g - pay
    uav.append(UavStep(node, level, None))
    ugv.append(UgvStep(gnode, glevel, False))
    return DiscreteTrajectory(system, len(uav) - 1, {u: tuple(uav)}, {g: tuple(ugv)})


@pytest.mark.parametrize("strict", [False, True])
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 3), choices=st.lists(st.integers(0, 10_000), min_size=1, max_size=12))
def test_discrete_energy_never_exceeds_continuous(strict, seed, choices):
    """Along any trajectory of S_d, level * unit <= the continuous model's energy at each step.

    At k = 0 that energy is the start's, before anything happens at t = 0 (a take-off from the
    start's pad pays its energy at t = 0: it belongs to step 0)."""
    fleet = small_fleet(seed, uavs=1, strict=strict)
    system = build_sampled_system(PlanningProblem.from_fleet(fleet))
    traj = _random_trajectory(system, choices)
    assert transition_errors(traj) == []
    plan = trajectory_to_plan(traj, trim=False)
    sim = simulate(plan, system.problem.model)
    step = system.step_s
    for vid, steps in [*traj.uav.items(), *traj.ugv.items()]:
        unit = (system.uav_levels.get(vid) or system.ugv_levels[vid]).unit_j
        start = plan.vehicle(vid).initial_energy_j
        for k, st_k in enumerate(steps):
            t = min(k * step, plan.mission_time_s)
            energy = start if k == 0 else sim.energy_at(vid, t)
            assert st_k.level * unit <= energy + 1e-6, (vid, k)
