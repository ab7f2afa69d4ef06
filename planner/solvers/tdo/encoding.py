"""Team-level discrete optimisation (TDO) in Z3 (paper, Section VI-B, Eqs. cons10-cons24).

The paper's constraints, generalised to any number of UGVs and UAVs and to
each UGV's pad count, on the sampled system of `planner.discrete.system`:

- positions are one-hot Booleans per vehicle and step (exactly one), moves
  stay within the neighbour sets P^next (Eq. cons10 and the UAV analogue);
- a UAV's step is exactly one of fly / stay / dock-on-UGV g; a docked UAV is
  where its UGV is at both ends of the step (s^i(k) => p_a = p_g);
- energies are integer levels; a flight's cost depends on its distance class
  (an order encoding of four classes), charging follows the exact floor table
  of the charging curve, and the UGV pays for every UAV charging on it;
- the monitoring task (Eq. cons24) asks every task site to be stood on at some
  step boundary.

Where the paper's discrete model is not conservative with respect to its own
continuous model, this encoding follows the continuous model:

- the paper keeps a stationary UGV's energy constant; it draws Pe_g(0) = 200 W,
  so a waiting step costs ceil(Pe_g(0) gamma_d) levels;
- the paper keeps a stationary off-dock UAV's energy constant, which holds only
  for a landed UAV: where the fleet file forbids off-pad landings the UAV
  hovers and pays ceil(Pe_a(0) gamma_d) levels;
- the paper's charging step gains a constant B_charge even near full; here the
  gain is the exact floor of the charging curve's integral (constant then
  exponential tail), and UAVs cannot charge and fly in the same step;
- a UGV carries at most its pad count of docked UAVs (the paper: two).

The horizon is searched incrementally: the model grows step by step with a
`running_k` literal per step; a vehicle frozen after the stop step keeps its
state, and `not running_K` as an assumption asks for a plan of at most K
steps. The search goes up from a lower bound until a plan is found, then
down until Z3 proves the next smaller horizon infeasible (unsat) or the
deadline passes (unknown).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import z3

from planner.discrete.system import SampledSystem, Sweep, UavLevels
from planner.discrete.trajectory import (
    DiscreteTrajectory,
    UavAction,
    UavStep,
    UgvStep,
    start_takeoff_cost,
)
from planner.model.errors import InfeasibleError, SolverTimeout

__all__ = ["TdoCheck", "TdoResult", "solve_tdo"]


# The z3 Python wrappers coerce and sort-check every argument; building the
# model through the C API directly is several times faster for these large
# clause sets. Every argument here is already a Boolean expression.
_CTX = z3.main_ctx()


def _arr(args: Sequence[z3.BoolRef]) -> object:
    arr = (z3.Ast * len(args))()
    for i, a in enumerate(args):
        arr[i] = a.as_ast()
    return arr


def _or(*args: z3.BoolRef | Sequence[z3.BoolRef]) -> z3.BoolRef:
    flat = _flatten(args)
    if not flat:
        return z3.BoolVal(False)
    return z3.BoolRef(z3.Z3_mk_or(_CTX.ref(), len(flat), _arr(flat)), _CTX)


def _and(*args: z3.BoolRef | Sequence[z3.BoolRef]) -> z3.BoolRef:
    flat = _flatten(args)
    if not flat:
        return z3.BoolVal(True)
    return z3.BoolRef(z3.Z3_mk_and(_CTX.ref(), len(flat), _arr(flat)), _CTX)


def _implies(a: z3.BoolRef, b: z3.BoolRef) -> z3.BoolRef:
    return z3.BoolRef(z3.Z3_mk_implies(_CTX.ref(), a.as_ast(), b.as_ast()), _CTX)


def _not(a: z3.BoolRef) -> z3.BoolRef:
    return z3.BoolRef(z3.Z3_mk_not(_CTX.ref(), a.as_ast()), _CTX)


def _never() -> bool:
    return False


_TAKE_IN_TIMEOUT_MS = 600_000  # a safety net only: taking in a boundary takes ~0.07 s


def _flatten(args: tuple[z3.BoolRef | Sequence[z3.BoolRef], ...]) -> list[z3.BoolRef]:
    if len(args) == 1 and isinstance(args[0], (list, tuple)):
        return list(args[0])
    return list(args)


@dataclass(frozen=True, slots=True)
class TdoCheck:
    horizon: int
    result: str  # "sat", "unsat" or "unknown"
    seconds: float


@dataclass(frozen=True)
class TdoResult:
    trajectory: DiscreteTrajectory
    horizon: int
    proven_optimal: bool
    checks: tuple[TdoCheck, ...] = field(default=())


class _Model:
    """The incremental Z3 encoding; boundaries 0..built exist."""

    def __init__(self, system: SampledSystem, seed: int = 0) -> None:
        self.sys = system
        # QF_FD: Booleans, pseudo-Booleans and bounded integers go to the SAT core, which
        # finds plans several times faster than the general SMT core on this encoding.
        self.solver = z3.SolverFor("QF_FD")
        self.solver.set("random_seed", seed)
        p = system.problem
        self.uavs = [a.id for a in p.uavs]
        self.ugvs = [a.id for a in p.ugvs]
        self.n_air = len(system.uav_nodes)
        self.n_road = len(system.ugv_nodes)
        self.at: dict[str, list[list[z3.BoolRef]]] = {u: [] for u in self.uavs}
        self.b: dict[str, list[z3.ArithRef]] = {u: [] for u in self.uavs}
        self.fly: dict[str, list[z3.BoolRef]] = {u: [] for u in self.uavs}
        self.stay: dict[str, list[z3.BoolRef]] = {u: [] for u in self.uavs}
        self.dock: dict[tuple[str, str], list[z3.BoolRef]] = {
            (u, g): [] for u in self.uavs for g in self.ugvs
        }
        self.atg: dict[str, list[list[z3.BoolRef]]] = {g: [] for g in self.ugvs}
        self.bg: dict[str, list[z3.ArithRef]] = {g: [] for g in self.ugvs}
        self.mv: dict[str, list[z3.BoolRef]] = {g: [] for g in self.ugvs}
        self.nocharge: dict[str, list[z3.BoolRef]] = {g: [] for g in self.ugvs}
        self.running: list[z3.BoolRef] = []
        self.vis: dict[str, list[z3.BoolRef]] = {s: [] for s in system.site_node}
        self.charging_depots = {system.depot_node[d.id] for d in p.world.depots if d.charges_uavs}
        self.depot_nodes = set(system.depot_node.values())
        self.built = -1
        self.pace_s = 0.0  # how long the last boundary took to build
        self.sweep: dict[str, list[z3.BoolRef]] = {u: [] for u in self.uavs}
        self.grounds: dict[str, list[list[tuple[z3.BoolRef, bool]]]] = {u: [] for u in self.uavs}
        self.ground: dict[str, list[z3.BoolRef]] = {u: [] for u in self.uavs}
        self.sweep_edges: dict[str, list[list[tuple[int, Sweep, z3.BoolRef]]]] = {
            u: [] for u in self.uavs
        }
        self._add_boundary(0)
        self._visit_rule(0)
        self._stop_rule(0)
        self._initial()

    # -- variables at a step boundary ---------------------------------------

    def _add_boundary(self, k: int) -> None:
        add = self.solver.add
        for u in self.uavs:
            lits = [z3.Bool(f"at_{u}_{k}_{i}") for i in range(self.n_air)]
            self.at[u].append(lits)
            add(z3.PbEq([(x, 1) for x in lits], 1))
            lv = self.sys.uav_levels[u]
            b = z3.Int(f"b_{u}_{k}")
            self.b[u].append(b)
            add(b >= lv.reserve, b <= lv.levels)
        for g in self.ugvs:
            lits = [z3.Bool(f"atg_{g}_{k}_{i}") for i in range(self.n_road)]
            self.atg[g].append(lits)
            add(z3.PbEq([(x, 1) for x in lits], 1))
            lv_g = self.sys.ugv_levels[g]
            bg = z3.Int(f"bg_{g}_{k}")
            self.bg[g].append(bg)
            add(bg >= lv_g.reserve, bg <= lv_g.levels)
        self.running.append(z3.Bool(f"running_{k}"))
        if k > 0:
            add(_implies(self.running[k], self.running[k - 1]))
        for site in self.vis:
            self.vis[site].append(z3.Bool(f"vis_{site}_{k}"))
        self.built = k

    def _visit_rule(self, k: int) -> None:
        """vis(s, k): site s stood on at a boundary <= k, or swept along in a step before k."""
        swept: dict[str, list[z3.BoolRef]] = {}
        if k > 0:
            for u in self.uavs:
                for _, sw, lit in self.sweep_edges[u][k - 1]:
                    for site in sw.covers:
                        swept.setdefault(site, []).append(lit)
        for site, lits in self.vis.items():
            prev = lits[k - 1] if k > 0 else z3.BoolVal(False)
            reasons = [prev, self._at_site(site, k), *swept.get(site, [])]
            self.solver.add(_implies(lits[k], _or(reasons)))

    def _stop_rule(self, k: int) -> None:
        """Where the plan stops (running_{k-1} and not running_k), every UAV has ended and
        every site has been visited."""
        stop = _not(self.running[k]) if k == 0 else _and(self.running[k - 1], _not(self.running[k]))
        done = [self._ended(u, k) for u in self.uavs] + [self.vis[s][k] for s in self.vis]
        self.solver.add(_implies(stop, _and(done)))

    def _at_site(self, site: str, k: int) -> z3.BoolRef:
        node = self.sys.site_node[site]
        lits = [self.at[u][k][node] for u in self.uavs]
        road = self.sys.site_road_node.get(site)
        if road is not None:
            lits += [self.atg[g][k][road] for g in self.ugvs]
        return _or(lits) if lits else z3.BoolVal(False)

    def _ended(self, u: str, k: int) -> z3.BoolRef:
        """A UAV ends landed at a depot or on a UGV."""
        opts = [self.at[u][k][d] for d in self.depot_nodes]
        for g in self.ugvs:
            if k > 0:
                opts.append(self.dock[(u, g)][k - 1])
            opts.append(
                _or(
                    [
                        _and(self.at[u][k][self.sys.ugv_to_uav[p]], self.atg[g][k][p])
                        for p in range(self.n_road)
                    ]
                )
            )
        return _or(opts)

    def _initial(self) -> None:
        add = self.solver.add
        s = self.sys
        for u in self.uavs:
            add(self.at[u][0][s.start_node[u]])
            add(self.b[u][0] == s.uav_levels[u].start)
        for g in self.ugvs:
            add(self.atg[g][0][s.start_node[g]])
            add(self.bg[g][0] == s.ugv_levels[g].start)
        self._break_symmetry()

    def _break_symmetry(self) -> None:
        """Identical UAVs with identical starts are interchangeable: order their first moves."""
        s = self.sys
        groups: dict[tuple[object, ...], list[str]] = {}
        for a in s.problem.uavs:
            st = s.problem.start.vehicle(a.id)
            key = (a.spec, a.reserve_j, s.start_node[a.id], s.uav_levels[a.id].start, st.host)
            groups.setdefault(key, []).append(a.id)
        self.symmetric = [g for g in groups.values() if len(g) > 1]

    def _symmetry_at_step_one(self) -> None:
        for group in self.symmetric:
            for u1, u2 in itertools.pairwise(group):
                idx1 = z3.Sum([z3.If(x, i, 0) for i, x in enumerate(self.at[u1][1])])
                idx2 = z3.Sum([z3.If(x, i, 0) for i, x in enumerate(self.at[u2][1])])
                self.solver.add(idx1 <= idx2)

    # -- transitions of a step ----------------------------------------------

    def grow_to(
        self,
        horizon: int,
        deadline: float = math.inf,
        stopped: Callable[[], bool] = _never,
        *,
        whole: bool = False,
    ) -> bool:
        """Build boundaries up to `horizon`; False if the deadline or a stop came first.

        A boundary takes ~0.25 s on arl-corridor (Z3's take-in included); one is started
        only if, at the pace of the one before, it ends before the deadline. With `whole`
        the caller has no use for a part of the model: building stops as soon as the
        last boundary would end after the deadline.
        """
        while self.built < horizon:
            t0 = time.monotonic()
            ahead = horizon - self.built if whole else 1
            if stopped() or t0 + self.pace_s * ahead >= deadline:
                return False
            k = self.built
            self._add_boundary(k + 1)
            self._add_step(k)
            self._visit_rule(k + 1)
            self._stop_rule(k + 1)
            if k == 0:
                self._symmetry_at_step_one()
            self._take_in()
            self.pace_s = time.monotonic() - t0
        return True

    def _take_in(self) -> None:
        """Let Z3 take in the constraints just added, with no timeout.

        Z3 takes in new constraints at the next check, and a check whose timeout falls in
        that phase can leave the solver answering wrongly from then on (z3 5.4.1, QF_FD:
        later models lack the new boundaries' variables). Asking for a plan that stops at
        step 0 is answered as soon as the constraints are in (~0.07 s a boundary on
        arl-corridor; it is otherwise paid by the next check), so no search check is ever
        interrupted before its search.
        """
        self.solver.set("timeout", _TAKE_IN_TIMEOUT_MS)
        self.solver.check(_not(self.running[0]))

    def _add_step(self, k: int) -> None:
        add = self.solver.add
        s = self.sys
        rules = s.problem.rules
        run = self.running[k]
        for g in self.ugvs:
            self.mv[g].append(z3.Bool(f"mv_{g}_{k}"))
            self.nocharge[g].append(z3.Bool(f"nochg_{g}_{k}"))
        for u in self.uavs:
            self.fly[u].append(z3.Bool(f"fly_{u}_{k}"))
            self.stay[u].append(z3.Bool(f"stay_{u}_{k}"))
            for g in self.ugvs:
                self.dock[(u, g)].append(z3.Bool(f"dock_{u}_{g}_{k}"))
        for u in self.uavs:
            self._uav_step(u, k, run)
        for g in self.ugvs:
            self._ugv_step(g, k, run)
        # Pads: a UGV carries at most its pad count; a depot at most its uav_pads.
        for g in self.ugvs:
            pads = s.problem.ugv(g).spec.pads
            add(z3.AtMost(*[self.dock[(u, g)][k] for u in self.uavs], pads))
        for d in s.problem.world.depots:
            if d.uav_pads is not None:
                node = s.depot_node[d.id]
                add(
                    z3.AtMost(
                        *[_and(self.stay[u][k], self.at[u][k][node]) for u in self.uavs], d.uav_pads
                    )
                )
        if rules.single_pad_operations:
            self._one_at_a_time(k)
        if rules.ugv_max_speed_docking_mps is not None:
            self._slow_while_docking(k, rules.ugv_max_speed_docking_mps)

    def _uav_step(self, u: str, k: int, run: z3.BoolRef) -> None:
        add = self.solver.add
        s = self.sys
        lv = s.uav_levels[u]
        fly, stay = self.fly[u][k], self.stay[u][k]
        docks = [self.dock[(u, g)][k] for g in self.ugvs]
        sweep = z3.Bool(f"sweep_{u}_{k}")
        self.sweep[u].append(sweep)
        add(z3.PbEq([(fly, 1), (stay, 1), (sweep, 1)] + [(d, 1) for d in docks], 1))
        self._sweeps(u, k, run, sweep)
        add(_implies(_not(run), stay))
        b0, b1 = self.b[u][k], self.b[u][k + 1]
        add(_implies(_not(run), b1 == b0))
        here, nxt = self.at[u][k], self.at[u][k + 1]
        # Flight classes, order-encoded: le[j] means "distance class <= j".
        classes = len(lv.class_radius_m)
        le = [z3.Bool(f"le_{u}_{k}_{j}") for j in range(classes - 1)] + [z3.BoolVal(True)]
        for j in range(classes - 2):
            add(_implies(le[j], le[j + 1]))
        for p in range(self.n_air):
            neigh = s.uav_neighbours[u][p]
            for j in range(classes):
                r = lv.class_radius_m[j]
                within = [q for q in neigh if s.uav_dist[p, q] <= r + 1e-6]
                guard = [fly, here[p]] + ([le[j]] if j < classes - 1 else [])
                add(
                    _implies(
                        _and(guard), _or([nxt[q] for q in within]) if within else z3.BoolVal(False)
                    )
                )
            add(_implies(_and(stay, here[p]), nxt[p]))
        lift = start_takeoff_cost(s, u) if k == 0 else 0  # a take-off from the start's pad
        add(_implies(_and(run, fly), b1 <= b0 - lv.class_cost[0] - lift))
        for j in range(1, classes):
            cost = lv.class_cost[j] + lift
            add(_implies(_and(run, fly, _not(le[j - 1])), b1 <= b0 - cost))
        # Staying: charge on a charging depot's pad, sit on another depot, else landed/hover.
        at_depot = (
            _or([here[d] for d in self.depot_nodes]) if self.depot_nodes else z3.BoolVal(False)
        )
        grounds: list[tuple[z3.BoolRef, bool]] = []  # (guard, charges) of this step's ground modes
        for d in self.depot_nodes:
            guard = _and(run, stay, here[d])
            if d in self.charging_depots:
                self._charge(guard, b0, b1, lv)
            else:
                add(_implies(guard, b1 <= b0))
            grounds.append((guard, d in self.charging_depots))
        off_depot = _and(run, stay, _not(at_depot))
        add(_implies(off_depot, b1 <= b0 - lv.landed_cost))
        if s.problem.rules.off_pad_landing:
            grounds.append((off_depot, False))
        # Docked on UGV g: with it at both ends of the step; charges unless the UGV is too fast.
        for g, dock in zip(self.ugvs, docks, strict=True):
            for p in range(self.n_road):
                a = s.ugv_to_uav[p]
                add(_implies(_and(dock, self.atg[g][k][p]), here[a]))
                add(_implies(_and(dock, self.atg[g][k + 1][p]), nxt[a]))
            charging = _and(run, dock, _not(self.nocharge[g][k]))
            self._charge(charging, b0, b1, lv)
            resting = _and(run, dock, self.nocharge[g][k])
            add(_implies(resting, b1 <= b0))
            grounds += [(charging, True), (resting, False)]
        self.grounds[u].append(grounds)
        self.ground[u].append(_or([gd for gd, _ in grounds]) if grounds else z3.BoolVal(False))
        # A ground step the next step takes off from pays the take-off (continuous model:
        # the take-off window closes the ground segment).
        if k > 0 and lv.takeoff_cost > 0:
            up = _and(run, _not(self.ground[u][k]))
            for guard, charges in self.grounds[u][k - 1]:
                prev0 = self.b[u][k - 1]
                if charges:
                    self._charge(_and(guard, up), prev0, b0, lv, shift=lv.takeoff_cost)
                else:
                    add(_implies(_and(guard, up), b0 <= prev0 - lv.takeoff_cost))

    def _sweeps(self, u: str, k: int, run: z3.BoolRef, sweep: z3.BoolRef) -> None:
        """A road sweep i -> j: from road node i at k to j at k + 1, cost by road length."""
        add = self.solver.add
        s = self.sys
        lv = s.uav_levels[u]
        here, nxt = self.at[u][k], self.at[u][k + 1]
        b0, b1 = self.b[u][k], self.b[u][k + 1]
        edges: list[tuple[int, Sweep, z3.BoolRef]] = []
        for p in range(self.n_air):
            options = s.uav_sweeps[u].get(p, ()) if p < self.n_road else ()
            lits = []
            for sw in options:
                e = z3.Bool(f"sw_{u}_{k}_{p}_{sw.target}")
                lits.append(e)
                edges.append((p, sw, e))
                cost = lv.class_cost[s.uav_class_of_distance(u, sw.length_m)]
                cost += start_takeoff_cost(s, u) if k == 0 else 0
                add(_implies(e, _and(sweep, here[p], nxt[sw.target])))
                add(_implies(_and(run, e), b1 <= b0 - cost))
            add(_implies(_and(sweep, here[p]), _or(lits)))
        self.sweep_edges[u].append(edges)

    def _charge(
        self, guard: z3.BoolRef, b0: z3.ArithRef, b1: z3.ArithRef, lv: UavLevels, shift: int = 0
    ) -> None:
        """b1 <= table[b0] - shift, the exact floor of one charging step (Eq. aircharge)."""
        table = lv.charge_table
        gain = lv.charge_gain
        add = self.solver.add
        add(_implies(guard, b1 <= b0 + gain - shift))
        n = len(table) - 1
        tail = next((b for b in range(n + 1) if table[b] < b + gain), n + 1)
        for b in range(tail, n + 1):
            if b == n or table[b] < table[b + 1]:
                add(_implies(_and(guard, b0 <= b), b1 <= table[b] - shift))

    def _ugv_step(self, g: str, k: int, run: z3.BoolRef) -> None:
        add = self.solver.add
        s = self.sys
        lv = s.ugv_levels[g]
        mv = self.mv[g][k]
        here, nxt = self.atg[g][k], self.atg[g][k + 1]
        b0, b1 = self.bg[g][k], self.bg[g][k + 1]
        add(_implies(_not(run), _and(_not(mv), b1 == b0)))
        charging = [
            z3.If(_and(self.dock[(u, g)][k], _not(self.nocharge[g][k])), lv.pay_per_charge, 0)
            for u in self.uavs
        ]
        pay = z3.Sum(charging) if charging else z3.IntVal(0)
        limit = s.problem.rules.ugv_max_speed_charging_mps
        fast_edges = []
        for p in range(self.n_road):
            neigh = s.ugv_neighbours[g][p]
            add(
                _implies(
                    _and(mv, here[p]), _or([nxt[q] for q in neigh]) if neigh else z3.BoolVal(False)
                )
            )
            add(_implies(_and(_not(mv), here[p]), nxt[p]))
            for q in neigh:
                cost = s.ugv_edge_cost[g][(p, q)]
                add(_implies(_and(run, mv, here[p], nxt[q]), b1 <= b0 - cost - pay))
                if limit is not None and s.ugv_road_dist[p, q] / s.step_s > limit:
                    fast_edges.append(_and(mv, here[p], nxt[q]))
        add(_implies(_and(run, _not(mv)), b1 <= b0 - lv.wait_cost - pay))
        # A UGV too fast to charge does not charge; otherwise it may.
        add(self.nocharge[g][k] == (_or(fast_edges) if fast_edges else z3.BoolVal(False)))

    def _one_at_a_time(self, k: int) -> None:
        """One UAV lands on (takes off from) a host at a time: at most one per boundary."""
        if k == 0:
            return
        add = self.solver.add
        for g in self.ugvs:
            lands = [_and(self.dock[(u, g)][k], _not(self.dock[(u, g)][k - 1])) for u in self.uavs]
            offs = [_and(self.dock[(u, g)][k - 1], _not(self.dock[(u, g)][k])) for u in self.uavs]
            add(z3.AtMost(*lands, 1), z3.AtMost(*offs, 1))
        for d in self.depot_nodes:
            lands = [_and(self.stay[u][k], self.at[u][k][d], self.fly[u][k - 1]) for u in self.uavs]
            offs = [
                _and(self.stay[u][k - 1], self.at[u][k - 1][d], self.fly[u][k]) for u in self.uavs
            ]
            add(z3.AtMost(*lands, 1), z3.AtMost(*offs, 1))

    def _slow_while_docking(self, k: int, limit: float) -> None:
        """The UGV must be slow while a UAV lands on it (start of a dock span) or takes off."""
        add = self.solver.add
        s = self.sys
        for g in self.ugvs:
            fast = []
            for p in range(self.n_road):
                for q in s.ugv_neighbours[g][p]:
                    if s.ugv_road_dist[p, q] / s.step_s > limit:
                        fast.append(_and(self.mv[g][k], self.atg[g][k][p], self.atg[g][k + 1][q]))
            if not fast:
                continue
            slow = _not(_or(fast))
            for u in self.uavs:
                d = self.dock[(u, g)]
                landing = d[k] if k == 0 else _and(d[k], _not(d[k - 1]))
                add(_implies(landing, slow))
                if k > 0:
                    prev_fast = [
                        _and(self.mv[g][k - 1], self.atg[g][k - 1][p], self.atg[g][k][q])
                        for p in range(self.n_road)
                        for q in s.ugv_neighbours[g][p]
                        if s.ugv_road_dist[p, q] / s.step_s > limit
                    ]
                    add(_implies(_and(d[k - 1], _not(d[k])), _not(_or(prev_fast))))

    def warm_start(
        self,
        traj: DiscreteTrajectory,
        deadline: float = math.inf,
        stopped: Callable[[], bool] = _never,
    ) -> bool:
        """Hint Z3's phases with a known trajectory (`Solver.set_initial_value`).

        False, and as early as that is clear, if the model cannot be built before the
        deadline or a stop: no search could follow, so neither building nor hints are
        worth their time.
        """
        if not self.grow_to(traj.horizon + 1, deadline, stopped, whole=True):
            return False
        if time.monotonic() >= deadline or stopped():
            return False
        solver, ctx = self.solver.solver, _CTX.ref()
        true, false = z3.BoolVal(True).as_ast(), z3.BoolVal(False).as_ast()

        def hint(x: z3.ExprRef, value: object) -> None:
            # Solver.set_initial_value casts each value anew: ~9000 hints on arl-corridor
            # take 0.16 s through it and 0.03 s through the C API.
            v = value.as_ast() if isinstance(value, z3.ExprRef) else (true if value else false)
            z3.Z3_solver_set_initial_value(ctx, solver, x.as_ast(), v)

        s = self.sys
        for k in range(self.built + 1):
            kk = min(k, traj.horizon)
            hint(self.running[k], k < traj.horizon)
            for u in self.uavs:
                st = traj.uav[u][kk]
                for i, x in enumerate(self.at[u][k]):
                    hint(x, i == st.node)
                hint(self.b[u][k], z3.IntVal(st.level))
                if k < self.built:
                    act = st.action if k < traj.horizon else UavAction.STAY
                    hint(self.fly[u][k], act is UavAction.FLY)
                    hint(self.sweep[u][k], act is UavAction.SWEEP)
                    nxt_node = traj.uav[u][min(k + 1, traj.horizon)].node
                    for p_, sw, e in self.sweep_edges[u][k]:
                        hint(e, act is UavAction.SWEEP and p_ == st.node and sw.target == nxt_node)
                    hint(self.stay[u][k], act is UavAction.STAY)
                    for g in self.ugvs:
                        hint(self.dock[(u, g)][k], act is UavAction.DOCK and st.host == g)
            for g in self.ugvs:
                st_g = traj.ugv[g][kk]
                for i, x in enumerate(self.atg[g][k]):
                    hint(x, i == st_g.node)
                hint(self.bg[g][k], z3.IntVal(st_g.level))
                if k < self.built:
                    hint(self.mv[g][k], k < traj.horizon and st_g.moving)
        visited = traj.visited_sites()
        for site, lits in self.vis.items():
            for k, v in enumerate(lits):
                hint(v, site in visited and visited[site] <= k)
        del s
        return True

    # -- solving ---------------------------------------------------------------

    def check(self, horizon: int, timeout_s: float, stopped: Callable[[], bool] = _never) -> str:
        deadline = time.monotonic() + timeout_s
        if not self.grow_to(horizon, deadline, stopped):
            return "unknown"
        # Growing took part of the time: Z3 gets what is left of it (the new boundaries are
        # taken in already, so a short timeout only cuts the search).
        self.solver.set("timeout", max(1, int((deadline - time.monotonic()) * 1000)))
        return str(self.solver.check(_not(self.running[horizon])))

    def decode(self) -> DiscreteTrajectory:
        m = self.solver.model()
        s = self.sys
        stop = next(
            k
            for k in range(self.built + 1)
            if not z3.is_true(m.eval(self.running[k], model_completion=True))
        )

        def node(lits: list[z3.BoolRef]) -> int:
            return next(
                i for i, x in enumerate(lits) if z3.is_true(m.eval(x, model_completion=True))
            )

        def val(x: z3.ArithRef) -> int:
            return int(m.eval(x, model_completion=True).as_long())

        uav: dict[str, tuple[UavStep, ...]] = {}
        for u in self.uavs:
            steps = []
            for k in range(stop + 1):
                action: UavAction | None = None
                host = None
                if k < stop:
                    if z3.is_true(m.eval(self.fly[u][k], model_completion=True)):
                        action = UavAction.FLY
                    elif z3.is_true(m.eval(self.sweep[u][k], model_completion=True)):
                        action = UavAction.SWEEP
                    elif z3.is_true(m.eval(self.stay[u][k], model_completion=True)):
                        action = UavAction.STAY
                    else:
                        action = UavAction.DOCK
                        host = next(
                            g
                            for g in self.ugvs
                            if z3.is_true(m.eval(self.dock[(u, g)][k], model_completion=True))
                        )
                steps.append(UavStep(node(self.at[u][k]), val(self.b[u][k]), action, host))
            uav[u] = tuple(steps)
        ugv: dict[str, tuple[UgvStep, ...]] = {}
        for g in self.ugvs:
            ugv[g] = tuple(
                UgvStep(
                    node(self.atg[g][k]),
                    val(self.bg[g][k]),
                    k < stop and z3.is_true(m.eval(self.mv[g][k], model_completion=True)),
                )
                for k in range(stop + 1)
            )
        return DiscreteTrajectory(system=s, horizon=stop, uav=uav, ugv=ugv)


def _neighbourhoods(
    model: _Model,
    best: DiscreteTrajectory,
    deadline: float,
    checks: list[TdoCheck],
    stopped: Callable[[], bool] = lambda: False,
) -> DiscreteTrajectory | None:
    """Large-neighbourhood search: keep some vehicles on the incumbent, let Z3 re-plan the rest.

    Each neighbourhood fixes the positions of the vehicles outside it (as
    assumptions, so the model is shared) and asks for one step less. Smaller
    neighbourhoods are tried first; the first improvement is returned.
    """
    target = best.horizon - 1
    vehicles = [*model.ugvs, *model.uavs]
    free_sets = [[v] for v in vehicles] + [
        [a, b] for i, a in enumerate(vehicles) for b in vehicles[i + 1 :]
    ]
    for free in free_sets:
        left = deadline - time.monotonic()
        if left <= 0 or stopped():
            return None
        fixed: list[z3.BoolRef] = []
        for u in model.uavs:
            if u not in free:
                fixed += [model.at[u][k][best.uav[u][k].node] for k in range(target + 1)]
        for g in model.ugvs:
            if g not in free:
                fixed += [model.atg[g][k][best.ugv[g][k].node] for k in range(target + 1)]
        model.solver.set("timeout", max(1, int(min(left, 1.5 * len(free)) * 1000)))
        t0 = time.monotonic()
        r = str(model.solver.check(_not(model.running[target]), *fixed))
        checks.append(TdoCheck(target, f"{r} (free {'+'.join(free)})", time.monotonic() - t0))
        if r == "sat":
            return model.decode()
    return None


def lower_bound(system: SampledSystem) -> int:
    """Steps no plan can beat: each vehicle stands on at most one new site per step."""
    p = system.problem
    start_nodes = {system.start_node[a.id] for a in p.uavs}
    start_road = {system.start_node[a.id] for a in p.ugvs}
    todo = [
        site
        for site, node in system.site_node.items()
        if node not in start_nodes and system.site_road_node.get(site) not in start_road
    ]
    vehicles = max(1, len(p.agents))
    return max(1, math.ceil(len(todo) / vehicles))


def solve_tdo(
    system: SampledSystem,
    deadline: float,
    *,
    warm: DiscreteTrajectory | None = None,
    max_horizon: int | None = None,
    seed: int = 0,
    stopped: Callable[[], bool] = lambda: False,
) -> TdoResult:
    """The smallest-horizon plan Z3 finds before `deadline` (a `time.monotonic()` instant).

    With a `warm` trajectory (a known plan of S_d) the search starts below its
    horizon and Z3's phases are initialised from it. Raises `InfeasibleError`
    if Z3 proves there is no plan within `max_horizon` steps, and
    `SolverTimeout` if the deadline passes before any plan is found.
    """
    k_max = max_horizon or system.problem.settings.max_horizon_steps
    if warm is not None and (time.monotonic() >= deadline or stopped()):
        # No time to search: building the model (a step at a time) would only overrun.
        return TdoResult(trajectory=warm, horizon=warm.horizon, proven_optimal=False)
    model = _Model(system, seed=seed)
    checks: list[TdoCheck] = []
    if warm is not None and not model.warm_start(warm, deadline, stopped):
        # Building the model took the whole budget: the warm start is the answer.
        return TdoResult(trajectory=warm, horizon=warm.horizon, proven_optimal=False)

    def run(k: int, share: float) -> str:
        left = deadline - time.monotonic()
        if left <= 0 or stopped():
            return "unknown"
        t0 = time.monotonic()
        r = model.check(k, min(left, max(0.5, share * left)), stopped)
        checks.append(TdoCheck(k, r, time.monotonic() - t0))
        return r

    k = min(lower_bound(system), k_max)
    lowest_open = k  # every horizon below this is proven infeasible
    best: DiscreteTrajectory | None = None
    saw_unknown = False
    if warm is not None:
        best = warm
    while best is None:
        r = run(k, 0.25)
        if r == "sat":
            best = model.decode()
        elif r == "unsat":
            lowest_open = k + 1
        else:
            saw_unknown = True
            if time.monotonic() >= deadline:
                break
        if best is None:
            if k >= k_max:
                break
            k = min(k_max, k + max(1, round(0.2 * k)))
    if best is None:
        if saw_unknown or time.monotonic() >= deadline:
            raise SolverTimeout(f"TDO found no plan within the deadline (horizons up to {k} steps)")
        raise InfeasibleError(f"no plan of at most {k_max} steps exists in the sampled system")

    proven = False
    while best.horizon > lowest_open and time.monotonic() < deadline and not stopped():
        # Neighbourhoods of the incumbent first (fast), then the whole team.
        improved = _neighbourhoods(model, best, deadline, checks, stopped)
        if improved is not None:
            best = improved
            continue
        r = run(best.horizon - 1, 1.0)
        if r == "sat":
            best = model.decode()
        elif r == "unsat":
            lowest_open = best.horizon
            proven = True
        else:
            break
    if best.horizon == lowest_open and lowest_open > 0 and not proven:
        proven = any(c.result == "unsat" and c.horizon == best.horizon - 1 for c in checks)
    return TdoResult(
        trajectory=best, horizon=best.horizon, proven_optimal=proven, checks=tuple(checks)
    )
