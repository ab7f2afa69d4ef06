"""AO's per-UAV SMT problem in Z3 (its conservative choices: see `planner.solvers.ao`)."""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence

import z3

from planner.model.errors import PlanningError
from planner.solvers.ao.data import INF, AoRoute, AoTask, Visit

__all__ = ["AoModel", "build_model"]


class AoModel:
    """The per-UAV SMT problem; `bound` is the objective's upper bound B."""

    def __init__(self, task: AoTask) -> None:
        self.task = task
        self.s = z3.SimpleSolver()  # the SMT core: it takes initial values (warm start)
        n = len(task.nodes)
        self.bound = z3.Real("B")
        self.finish = z3.Real("F")
        self.x = [z3.Bool(f"x{k}") for k in range(len(task.arcs))]
        self.used = [z3.Bool(f"u{i}") for i in range(n)]
        self.gnd = [z3.Bool(f"g{i}") for i in range(n)]
        self.pre = [z3.Bool(f"p{i}") for i in range(n)]
        self.fa = [z3.Real(f"fa{i}") for i in range(n)]
        self.a = [z3.Real(f"a{i}") for i in range(n)]
        self.d = [z3.Real(f"d{i}") for i in range(n)]
        self.e = [z3.Real(f"e{i}") for i in range(n)]
        self.f = [z3.Real(f"f{i}") for i in range(n)]
        self.c = [z3.Real(f"c{i}") for i in range(n)]
        self.cr = [z3.Real(f"cr{i}") for i in range(n)]
        self.split = [[z3.Real(f"D{i}_{s}") for s in range(len(task.speeds))] for i in range(n)]
        sp = task.speeds
        self.length = [z3.Real(f"L{i}") for i in range(n)]
        self.leg_time = [
            z3.Sum([d / v for d, (v, _) in zip(row, sp, strict=True)]) for row in self.split
        ]
        self.leg_energy = [
            z3.Sum([d * w for d, (_, w) in zip(row, sp, strict=True)]) for row in self.split
        ]
        self.outs: list[list[int]] = [[] for _ in range(n)]
        self.ins: list[list[int]] = [[] for _ in range(n)]
        for k, arc in enumerate(task.arcs):
            self.outs[arc.i].append(k)
            self.ins[arc.j].append(k)
        self.last = [
            z3.And(self.used[i], z3.Not(z3.Or([self.x[k] for k in self.outs[i]] or [False])))
            for i in range(n)
        ]
        self._graph()
        for i in range(n):
            self._node(i)
        self._objective()
        self._guards: list[z3.BoolRef] = []

    # helpers
    def _any(self, ks: Iterable[int], ride: bool | None = None) -> z3.BoolRef:
        terms = [self.x[k] for k in ks if ride is None or self.task.arcs[k].ride == ride]
        return z3.Or(terms) if terms else z3.BoolVal(False)

    def _graph(self) -> None:
        t, s, x = self.task, self.s, self.x
        for i, node in enumerate(t.nodes):
            if node.kind == "start":
                s.add(self.used[i])
            else:
                s.add(self.used[i] == self._any(self.ins[i]))
                if len(self.ins[i]) > 1:
                    s.add(z3.AtMost(*[x[k] for k in self.ins[i]], 1))
            if len(self.outs[i]) > 1:
                s.add(z3.AtMost(*[x[k] for k in self.outs[i]], 1))
            if not node.final_ok:
                s.add(z3.Not(self.last[i]))
        for k, arc in enumerate(t.arcs):
            i, j = arc.i, arc.j
            cond = [self.used[i]]
            if arc.ride:
                # Docked from gamma_i to gamma_j: charge at most P * (sure charging time),
                # and only up to the knee (conservative, see the module docstring).
                cond += [
                    self.e[j] == self.f[i] + self.cr[i],
                    self.cr[i] >= 0,
                    self.cr[i] <= t.charge_w * arc.charge_s,
                    z3.Or(self.cr[i] == 0, self.f[i] + self.cr[i] <= t.knee_j),
                ]
            else:
                cond += [
                    self.length[i] == arc.length_m,
                    self.fa[j] == self.d[i] + self.leg_time[i],
                    self.e[j] == self.f[i] - self.leg_energy[i],
                ]
            s.add(z3.Implies(x[k], z3.And(cond)))
        for i in range(len(t.nodes)):
            s.add([v >= 0 for v in self.split[i]])
            s.add(self.length[i] == z3.Sum(self.split[i]))
        for g, cap in t.allowance:
            draws = [
                z3.If(x[k], z3.RealVal(t.charge_w * a.span_s), z3.RealVal(0))
                for k, a in enumerate(t.arcs)
                if a.ride and t.nodes[a.i].host == g
            ]
            if draws:
                s.add(z3.Sum(draws) <= cap)

    def _node(self, i: int) -> None:
        t, s, node = self.task, self.s, self.task.nodes[i]
        u, last = self.used[i], self.last[i]
        e, f, a, d, c, fa = self.e[i], self.f[i], self.a[i], self.d[i], self.c[i], self.fa[i]
        lt, le = t.landing
        tt, te = t.takeoff
        res = t.reserve_j
        s.add(z3.Implies(u, z3.And(e >= res, f >= res, c >= 0, d >= a)))
        if node.kind != "rdv":
            s.add(z3.Implies(u, a == fa))
        if node.kind == "start":
            s.add(fa == 0, e == t.energy0_j)
            self._start(i)
            return
        if node.kind == "rdv":
            self._rdv(i)
            return
        if node.kind == "site" or not node.charges:
            s.add(c == 0)
        ground_ok = node.kind == "depot" or t.off_pad
        if not ground_ok:
            s.add(z3.Not(self.gnd[i]))
        hover = f == e - t.hover_w * (d - a)
        s.add(z3.Implies(z3.And(u, z3.Not(self.gnd[i])), z3.And(hover, c == 0)))
        stay = z3.And(
            d - a >= lt + tt,
            f == e - le - te + c,
            e - le >= res,
            self._charge(i, a + lt, d - tt, e - le),
        )
        s.add(z3.Implies(z3.And(u, self.gnd[i], z3.Not(last)), stay))
        s.add(z3.Implies(last, z3.And(self.gnd[i], e - le >= res, self.finish == a + lt)))
        if node.kind == "depot":
            self._pads(i)

    def _charge(self, i: int, w0: z3.ArithRef, w1: z3.ArithRef, base: z3.ArithRef) -> z3.BoolRef:
        t, c = self.task, self.c[i]
        knee = z3.Or(c == 0, base + c <= t.knee_j)
        if t.depot_step_s is None:
            return z3.And(knee, z3.Or(c == 0, c <= t.charge_w * (w1 - w0)))
        # The paper's depot-timing constraint: a depot charge starts at m * gamma_d.
        m = z3.Int(f"m{i}")
        start = m * z3.RealVal(t.depot_step_s)
        return z3.And(
            knee, m >= 0, z3.Or(c == 0, z3.And(start >= w0, c <= t.charge_w * (w1 - start)))
        )

    def _pads(self, i: int) -> None:
        t, s, node = self.task, self.s, self.task.nodes[i]
        a, d = self.a[i], self.d[i]
        on = z3.And(self.used[i], self.gnd[i])
        lt, tt = t.landing[0], t.takeoff[0]
        for o0, o1 in node.windows:  # single-pad operations: one landing/take-off at a time
            if lt > 0:
                s.add(z3.Implies(on, z3.Or(a + lt <= o0, a >= o1)))
            if tt > 0:
                s.add(z3.Implies(z3.And(on, z3.Not(self.last[i])), z3.Or(d <= o0, d - tt >= o1)))
        for f0, f1 in node.full:
            leaves_before = z3.And(z3.Not(self.last[i]), d <= f0)
            s.add(z3.Implies(on, z3.Or(leaves_before, a >= f1) if f1 < INF else leaves_before))

    def _start(self, i: int) -> None:
        t, s = self.task, self.s
        e, f, a, d, c, last = self.e[i], self.f[i], self.a[i], self.d[i], self.c[i], self.last[i]
        tt, te = t.takeoff
        s.add(z3.Implies(last, self.finish == 0))
        if t.start_mode == "ugv":
            s.add(d == 0, f == e, c == 0)
            return
        if t.start_mode == "air":
            s.add(z3.Not(self.gnd[i]), c == 0, f == e - t.hover_w * (d - a))
            return
        s.add(self.gnd[i])
        if not t.nodes[i].charges:
            s.add(c == 0)
        s.add(
            z3.Implies(
                z3.Not(last), z3.And(d >= tt, f == e - te + c, self._charge(i, a, d - tt, e))
            )
        )

    def _rdv(self, i: int) -> None:
        t, s, node = self.task, self.s, self.task.nodes[i]
        u, last = self.used[i], self.last[i]
        e, f, fa = self.e[i], self.f[i], self.fa[i]
        lt, le = t.landing
        te = t.takeoff[1]
        gamma = node.gamma
        rin = self._any(self.ins[i], ride=True)
        fout = self._any(self.outs[i], ride=False)
        s.add(z3.Implies(u, z3.And(self.a[i] == gamma, self.d[i] == gamma, self.c[i] == 0)))
        # Flown in: wait for the UGV (hover, or landed off-pad), land on it at gamma^g_q,
        # then ride on (a take-off straight away would gain nothing) or end here.
        wait = gamma - fa
        pre = self.pre[i]
        if not t.off_pad:
            s.add(z3.Not(pre))
        if not node.can_land:
            s.add(z3.Implies(z3.And(u, z3.Not(rin)), pre))
        flown = z3.And(u, z3.Not(rin))
        s.add(z3.Implies(flown, z3.And(fa <= gamma, z3.Not(fout))))
        s.add(z3.Implies(z3.And(flown, pre), z3.And(wait >= lt, f == e - le)))
        hover_left = e - t.hover_w * wait
        s.add(
            z3.Implies(
                z3.And(flown, z3.Not(pre)), z3.And(hover_left >= t.reserve_j, f == hover_left - le)
            )
        )
        s.add(z3.Implies(last, self.finish == gamma + z3.If(pre, 0, lt)))
        # Ridden in: docked at gamma; take off (its energy) or ride further.
        ridden = z3.And(u, rin)
        s.add(z3.Implies(ridden, z3.And(fa == gamma, z3.Not(last), z3.Not(pre))))
        s.add(z3.Implies(z3.And(ridden, fout), f == e - te))
        s.add(z3.Implies(z3.And(ridden, z3.Not(fout)), f == e))

    def _objective(self) -> None:
        t, s = self.task, self.s
        s.add(self.finish <= self.bound, self.bound >= t.floor_s)
        for sid in t.required:
            s.add(self.covered(sid))
        for sid, c in t.optional:
            s.add(z3.Or(self.covered(sid), self.bound >= c))

    def covered(self, sid: str) -> z3.BoolRef:
        if sid in self.task.start_covers:
            return z3.BoolVal(True)
        return self._any(k for k, a in enumerate(self.task.arcs) if sid in a.covers)

    # using the model
    def fix_route(self, route: Sequence[tuple[int, bool]]) -> list[z3.BoolRef]:
        """The arcs of `route` (node, arrived by ride) as literals."""
        lits = []
        for (i, _), (j, ride) in itertools.pairwise(route):
            k = next(
                (
                    k
                    for k in self.outs[i]
                    if self.task.arcs[k].j == j and self.task.arcs[k].ride == ride
                ),
                None,
            )
            if k is None:
                raise PlanningError(f"incumbent arc {i}->{j} (ride={ride}) is not in the model")
            lits.append(self.x[k])
        return lits

    def check(self, bound: float | None, timeout_s: float, extra: Sequence[z3.BoolRef] = ()) -> str:
        """Check under assumptions (a bound, fixed arcs), so learnt lemmas carry over."""
        lits = list(extra)
        if bound is not None:
            lit = z3.Bool(f"bound<={bound!r}")
            self.s.add(z3.Implies(lit, self.bound <= bound))
            lits.append(lit)
        guards = []
        for k, c in enumerate(lits):
            if z3.is_const(c) and c.decl().kind() == z3.Z3_OP_UNINTERPRETED:
                guards.append(c)
            else:
                g = z3.Bool(f"assume{len(self._guards)}_{k}")
                self.s.add(z3.Implies(g, c))
                guards.append(g)
        self._guards.extend(guards)
        self.s.set("timeout", max(1, int(timeout_s * 1000)))
        result = self.s.check(*guards)
        if result == z3.sat:
            self._model = self.s.model()
        return str(result)

    def route(self) -> AoRoute:
        m, t = self._model, self.task

        def val(v: z3.ExprRef) -> float:
            r = m.eval(v, model_completion=True)
            return (
                float(r.as_fraction())
                if z3.is_rational_value(r)
                else float(r.as_decimal(12).rstrip("?"))
            )

        def true(b: z3.ExprRef) -> bool:
            return bool(z3.is_true(m.eval(b, model_completion=True)))

        start = next(i for i, n in enumerate(t.nodes) if n.kind == "start")
        visits, cur, ride_in = [], start, False
        for _ in range(len(t.nodes)):
            out = next((k for k in self.outs[cur] if true(self.x[k])), None)
            splits: tuple[tuple[float, float], ...] = ()
            if out is not None and not t.arcs[out].ride:
                splits = tuple(
                    (v, val(dv)) for dv, (v, _) in zip(self.split[cur], t.speeds, strict=True)
                )
            visits.append(
                Visit(
                    cur,
                    ride_in,
                    val(self.fa[cur]),
                    val(self.a[cur]),
                    val(self.d[cur]),
                    val(self.e[cur]),
                    true(self.gnd[cur]),
                    true(self.pre[cur]),
                    splits,
                )
            )
            if out is None:
                break
            cur, ride_in = t.arcs[out].j, t.arcs[out].ride
        finish = val(self.finish)
        uncovered = [c for sid, c in t.optional if not true(self.covered(sid))]
        bound = max([finish, t.floor_s, *uncovered])
        return AoRoute(t.uav, tuple(visits), finish, bound)


def build_model(task: AoTask) -> AoModel:
    return AoModel(task)
