"""A UAV's step k in the TDO encoding: fly, sweep a road, stay, or dock, each with its energy.

Part of `planner.solvers.tdo.encoding`'s model (it adds to the model's solver and
reads the model's variables): a flight's end node and cost by distance class (an
order encoding), a road sweep by its length, a stay that charges on a charging
depot's pad, sits on another depot or lands / hovers off-pad, a dock that rides
and charges on a UGV, and the take-off a ground step pays when the next step flies.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import z3

from planner.discrete.system import Sweep, UavLevels
from planner.discrete.trajectory import start_takeoff_cost
from planner.solvers.tdo.connectives import and_, implies, not_, or_

if TYPE_CHECKING:
    from planner.solvers.tdo.encoding import _Model

__all__ = ["uav_step"]


def uav_step(m: _Model, u: str, k: int, run: z3.BoolRef) -> None:
    """A UAV's step k: exactly one of fly / sweep / stay / dock, each with its energy."""
    add = m.solver.add
    fly, stay = m.fly[u][k], m.stay[u][k]
    docks = [m.dock[(u, g)][k] for g in m.ugvs]
    sweep = z3.Bool(f"sweep_{u}_{k}")
    m.sweep[u].append(sweep)
    add(z3.PbEq([(fly, 1), (stay, 1), (sweep, 1)] + [(d, 1) for d in docks], 1))
    _sweeps(m, u, k, run, sweep)
    add(implies(not_(run), stay))
    b0, b1 = m.b[u][k], m.b[u][k + 1]
    add(implies(not_(run), b1 == b0))
    _flight(m, u, k, run)
    # (guard, charges) of this step's ground modes
    grounds = _stays(m, u, k, run) + _docked(m, u, k, run)
    m.grounds[u].append(grounds)
    m.ground[u].append(or_([gd for gd, _ in grounds]) if grounds else z3.BoolVal(False))
    _takeoff_after_ground(m, u, k, run)


def _flight(m: _Model, u: str, k: int, run: z3.BoolRef) -> None:
    """Where a flight (by distance class) or a stay ends, and what a flight costs."""
    add = m.solver.add
    s = m.sys
    lv = s.uav_levels[u]
    fly, stay = m.fly[u][k], m.stay[u][k]
    b0, b1 = m.b[u][k], m.b[u][k + 1]
    here, nxt = m.at[u][k], m.at[u][k + 1]
    # Flight classes, order-encoded: le[j] means "distance class <= j".
    classes = len(lv.class_radius_m)
    le = [z3.Bool(f"le_{u}_{k}_{j}") for j in range(classes - 1)] + [z3.BoolVal(True)]
    for j in range(classes - 2):
        add(implies(le[j], le[j + 1]))
    for p in range(m.n_air):
        neigh = s.uav_neighbours[u][p]
        for j in range(classes):
            r = lv.class_radius_m[j]
            within = [q for q in neigh if s.uav_dist[p, q] <= r + 1e-6]
            guard = [fly, here[p]] + ([le[j]] if j < classes - 1 else [])
            add(
                implies(and_(guard), or_([nxt[q] for q in within]) if within else z3.BoolVal(False))
            )
        add(implies(and_(stay, here[p]), nxt[p]))
    lift = start_takeoff_cost(s, u) if k == 0 else 0  # a take-off from the start's pad
    add(implies(and_(run, fly), b1 <= b0 - lv.class_cost[0] - lift))
    for j in range(1, classes):
        cost = lv.class_cost[j] + lift
        add(implies(and_(run, fly, not_(le[j - 1])), b1 <= b0 - cost))


def _stays(m: _Model, u: str, k: int, run: z3.BoolRef) -> list[tuple[z3.BoolRef, bool]]:
    """Staying: charge on a charging depot's pad, sit on another depot, else landed/hover.

    Returns the (guard, charges) of the stays that are on the ground.
    """
    add = m.solver.add
    lv = m.sys.uav_levels[u]
    stay = m.stay[u][k]
    b0, b1 = m.b[u][k], m.b[u][k + 1]
    here = m.at[u][k]
    at_depot = or_([here[d] for d in m.depot_nodes]) if m.depot_nodes else z3.BoolVal(False)
    grounds: list[tuple[z3.BoolRef, bool]] = []
    for d in m.depot_nodes:
        guard = and_(run, stay, here[d])
        if d in m.charging_depots:
            _charge(m, guard, b0, b1, lv)
        else:
            add(implies(guard, b1 <= b0))
        grounds.append((guard, d in m.charging_depots))
    off_depot = and_(run, stay, not_(at_depot))
    add(implies(off_depot, b1 <= b0 - lv.landed_cost))
    if m.sys.problem.rules.off_pad_landing:
        grounds.append((off_depot, False))
    return grounds


def _docked(m: _Model, u: str, k: int, run: z3.BoolRef) -> list[tuple[z3.BoolRef, bool]]:
    """Docked on UGV g: with it at both ends of the step; charges unless the UGV is too fast.

    Returns the (guard, charges) of charging and of resting on each UGV.
    """
    add = m.solver.add
    s = m.sys
    lv = s.uav_levels[u]
    b0, b1 = m.b[u][k], m.b[u][k + 1]
    here, nxt = m.at[u][k], m.at[u][k + 1]
    grounds: list[tuple[z3.BoolRef, bool]] = []
    for g in m.ugvs:
        dock = m.dock[(u, g)][k]
        for p in range(m.n_road):
            a = s.ugv_to_uav[p]
            add(implies(and_(dock, m.atg[g][k][p]), here[a]))
            add(implies(and_(dock, m.atg[g][k + 1][p]), nxt[a]))
        charging = and_(run, dock, not_(m.nocharge[g][k]))
        _charge(m, charging, b0, b1, lv)
        resting = and_(run, dock, m.nocharge[g][k])
        add(implies(resting, b1 <= b0))
        grounds += [(charging, True), (resting, False)]
    return grounds


def _takeoff_after_ground(m: _Model, u: str, k: int, run: z3.BoolRef) -> None:
    """A ground step the next step takes off from pays the take-off (continuous model:
    the take-off window closes the ground segment)."""
    lv = m.sys.uav_levels[u]
    if not (k > 0 and lv.takeoff_cost > 0):
        return
    b0 = m.b[u][k]
    up = and_(run, not_(m.ground[u][k]))
    for guard, charges in m.grounds[u][k - 1]:
        prev0 = m.b[u][k - 1]
        if charges:
            _charge(m, and_(guard, up), prev0, b0, lv, shift=lv.takeoff_cost)
        else:
            m.solver.add(implies(and_(guard, up), b0 <= prev0 - lv.takeoff_cost))


def _sweeps(m: _Model, u: str, k: int, run: z3.BoolRef, sweep: z3.BoolRef) -> None:
    """A road sweep i -> j: from road node i at k to j at k + 1, cost by road length."""
    add = m.solver.add
    s = m.sys
    lv = s.uav_levels[u]
    here, nxt = m.at[u][k], m.at[u][k + 1]
    b0, b1 = m.b[u][k], m.b[u][k + 1]
    edges: list[tuple[int, Sweep, z3.BoolRef]] = []
    for p in range(m.n_air):
        options = s.uav_sweeps[u].get(p, ()) if p < m.n_road else ()
        lits = []
        for sw in options:
            e = z3.Bool(f"sw_{u}_{k}_{p}_{sw.target}")
            lits.append(e)
            edges.append((p, sw, e))
            cost = lv.class_cost[s.uav_class_of_distance(u, sw.length_m)]
            cost += start_takeoff_cost(s, u) if k == 0 else 0
            add(implies(e, and_(sweep, here[p], nxt[sw.target])))
            add(implies(and_(run, e), b1 <= b0 - cost))
        add(implies(and_(sweep, here[p]), or_(lits)))
    m.sweep_edges[u].append(edges)


def _charge(
    m: _Model, guard: z3.BoolRef, b0: z3.ArithRef, b1: z3.ArithRef, lv: UavLevels, shift: int = 0
) -> None:
    """b1 <= table[b0] - shift, the exact floor of one charging step (Eq. aircharge)."""
    table = lv.charge_table
    gain = lv.charge_gain
    add = m.solver.add
    add(implies(guard, b1 <= b0 + gain - shift))
    n = len(table) - 1
    tail = next((b for b in range(n + 1) if table[b] < b + gain), n + 1)
    for b in range(tail, n + 1):
        if b == n or table[b] < table[b + 1]:
            add(implies(and_(guard, b0 <= b), b1 <= table[b] - shift))
