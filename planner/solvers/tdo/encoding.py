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
- a UGV carries at most its pad count of docked UAVs (the paper: two);
- where UGVs cannot carry UAVs (`rules.ugv_carries_uavs: false`), a UGV does not move
  in a step a UAV spends docked on it, nor in step 0 while a UAV standing on it at the
  start takes off from it (`planner.discrete.trajectory.riders`).

The model grows step by step with a `running_k` literal per step; a vehicle
frozen after the stop step keeps its state, and `not running_K` as an
assumption asks for a plan of at most K steps (the search over K is
`planner.solvers.tdo.search`; hints from and readings into trajectories of
S_d are `planner.solvers.tdo.assignment`).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable

import z3

from planner.discrete.system import SampledSystem, Sweep
from planner.discrete.trajectory import takes_off_from_ugv_at_start
from planner.solvers.tdo.connectives import and_, implies, never, not_, or_
from planner.solvers.tdo.uav_steps import uav_step

# No public names: `_Model` is built by `planner.solvers.tdo.search`, its UAV steps are
# `planner.solvers.tdo.uav_steps` and `planner.solvers.tdo.assignment` reads it.
__all__: list[str] = []


_TAKE_IN_TIMEOUT_MS = 600_000  # a safety net only: taking in a boundary takes ~0.07 s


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
            add(implies(self.running[k], self.running[k - 1]))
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
            self.solver.add(implies(lits[k], or_(reasons)))

    def _stop_rule(self, k: int) -> None:
        """Where the plan stops (running_{k-1} and not running_k), every UAV has ended and
        every site has been visited."""
        stop = not_(self.running[k]) if k == 0 else and_(self.running[k - 1], not_(self.running[k]))
        done = [self._ended(u, k) for u in self.uavs] + [self.vis[s][k] for s in self.vis]
        self.solver.add(implies(stop, and_(done)))

    def _at_site(self, site: str, k: int) -> z3.BoolRef:
        node = self.sys.site_node[site]
        lits = [self.at[u][k][node] for u in self.uavs]
        road = self.sys.site_road_node.get(site)
        if road is not None:
            lits += [self.atg[g][k][road] for g in self.ugvs]
        return or_(lits) if lits else z3.BoolVal(False)

    def _ended(self, u: str, k: int) -> z3.BoolRef:
        """A UAV ends landed at a depot or on a UGV."""
        opts = [self.at[u][k][d] for d in self.depot_nodes]
        for g in self.ugvs:
            if k > 0:
                opts.append(self.dock[(u, g)][k - 1])
            opts.append(
                or_(
                    [
                        and_(self.at[u][k][self.sys.ugv_to_uav[p]], self.atg[g][k][p])
                        for p in range(self.n_road)
                    ]
                )
            )
        return or_(opts)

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
        stopped: Callable[[], bool] = never,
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
        self.solver.check(not_(self.running[0]))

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
            uav_step(self, u, k, run)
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
                        *[and_(self.stay[u][k], self.at[u][k][node]) for u in self.uavs], d.uav_pads
                    )
                )
        if rules.single_pad_operations:
            self._one_at_a_time(k)
        if rules.ugv_max_speed_docking_mps is not None:
            self._slow_while_docking(k, rules.ugv_max_speed_docking_mps)
        if not rules.ugv_carries_uavs:
            self._parked_while_docked(k)

    def _ugv_step(self, g: str, k: int, run: z3.BoolRef) -> None:
        add = self.solver.add
        s = self.sys
        lv = s.ugv_levels[g]
        mv = self.mv[g][k]
        here, nxt = self.atg[g][k], self.atg[g][k + 1]
        b0, b1 = self.bg[g][k], self.bg[g][k + 1]
        add(implies(not_(run), and_(not_(mv), b1 == b0)))
        charging = [
            z3.If(and_(self.dock[(u, g)][k], not_(self.nocharge[g][k])), lv.pay_per_charge, 0)
            for u in self.uavs
        ]
        pay = z3.Sum(charging) if charging else z3.IntVal(0)
        limit = s.problem.rules.ugv_max_speed_charging_mps
        fast_edges = []
        for p in range(self.n_road):
            neigh = s.ugv_neighbours[g][p]
            add(
                implies(
                    and_(mv, here[p]), or_([nxt[q] for q in neigh]) if neigh else z3.BoolVal(False)
                )
            )
            add(implies(and_(not_(mv), here[p]), nxt[p]))
            for q in neigh:
                cost = s.ugv_edge_cost[g][(p, q)]
                add(implies(and_(run, mv, here[p], nxt[q]), b1 <= b0 - cost - pay))
                if limit is not None and s.ugv_road_dist[p, q] / s.step_s > limit:
                    fast_edges.append(and_(mv, here[p], nxt[q]))
        add(implies(and_(run, not_(mv)), b1 <= b0 - lv.wait_cost - pay))
        # A UGV too fast to charge does not charge; otherwise it may.
        add(self.nocharge[g][k] == (or_(fast_edges) if fast_edges else z3.BoolVal(False)))

    def _one_at_a_time(self, k: int) -> None:
        """One UAV lands on (takes off from) a host at a time: at most one per boundary."""
        if k == 0:
            return
        add = self.solver.add
        for g in self.ugvs:
            lands = [and_(self.dock[(u, g)][k], not_(self.dock[(u, g)][k - 1])) for u in self.uavs]
            offs = [and_(self.dock[(u, g)][k - 1], not_(self.dock[(u, g)][k])) for u in self.uavs]
            add(z3.AtMost(*lands, 1), z3.AtMost(*offs, 1))
        for d in self.depot_nodes:
            lands = [and_(self.stay[u][k], self.at[u][k][d], self.fly[u][k - 1]) for u in self.uavs]
            offs = [
                and_(self.stay[u][k - 1], self.at[u][k - 1][d], self.fly[u][k]) for u in self.uavs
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
                        fast.append(and_(self.mv[g][k], self.atg[g][k][p], self.atg[g][k + 1][q]))
            if not fast:
                continue
            slow = not_(or_(fast))
            for u in self.uavs:
                d = self.dock[(u, g)]
                landing = d[k] if k == 0 else and_(d[k], not_(d[k - 1]))
                add(implies(landing, slow))
                if k > 0:
                    prev_fast = [
                        and_(self.mv[g][k - 1], self.atg[g][k - 1][p], self.atg[g][k][q])
                        for p in range(self.n_road)
                        for q in s.ugv_neighbours[g][p]
                        if s.ugv_road_dist[p, q] / s.step_s > limit
                    ]
                    add(implies(and_(d[k - 1], not_(d[k])), not_(or_(prev_fast))))

    def _parked_while_docked(self, k: int) -> None:
        """No UGV carries a UAV: one docked on it in step k (whole step: both of its
        boundaries) keeps it parked, and so, in step 0, does one that stands on it at the
        start and flies off through its take-off window."""
        add = self.solver.add
        for g in self.ugvs:
            for u in self.uavs:
                add(implies(self.dock[(u, g)][k], not_(self.mv[g][k])))
                if k == 0 and takes_off_from_ugv_at_start(self.sys, u) == g:
                    add(implies(or_([self.fly[u][0], self.sweep[u][0]]), not_(self.mv[g][0])))

    # -- solving ---------------------------------------------------------------

    def check(self, horizon: int, timeout_s: float, stopped: Callable[[], bool] = never) -> str:
        deadline = time.monotonic() + timeout_s
        if not self.grow_to(horizon, deadline, stopped):
            return "unknown"
        # Growing took part of the time: Z3 gets what is left of it (the new boundaries are
        # taken in already, so a short timeout only cuts the search).
        self.solver.set("timeout", max(1, int((deadline - time.monotonic()) * 1000)))
        return str(self.solver.check(not_(self.running[horizon])))
