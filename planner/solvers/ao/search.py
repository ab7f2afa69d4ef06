"""Solving one UAV's AO model: f(new) <= f(incumbent), then strict improvement in time.

The incumbent's order first (a feasible point, Theorem 3), then bisection on
the team bound B and on the UAV's own finish; each target is tried with
cheap moves (fixed-arc insertions, fixed prefixes) before the whole problem.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import z3

from planner.model.errors import PlanningError
from planner.solvers.ao.data import AoRoute, AoTask
from planner.solvers.ao.model import AoModel

__all__ = ["solve_task"]

# One check of the model: (phase, target, timeout_s, assumptions) -> "sat" | "unsat" | "unknown".
_Run = Callable[[str, float, float, Sequence[z3.BoolRef]], str]


def solve_task(task: AoTask, seconds: float, tol_s: float = 1.0) -> AoRoute | None:
    """Bisection on B, then on the UAV's own finish: the best route found in time, if any."""
    deadline = time.monotonic() + seconds
    t_build = time.monotonic()
    model = AoModel(task)
    checks: list[tuple[str, float, str, float]] = [("build", 0.0, "ok", time.monotonic() - t_build)]
    best: AoRoute | None = None

    def run(phase: str, target: float, timeout_s: float, extra: Sequence[z3.BoolRef] = ()) -> str:
        t0 = time.monotonic()
        res = model.check(target if phase != "finish" else None, timeout_s, extra)
        checks.append((phase, round(target, 3), res, round(time.monotonic() - t0, 3)))
        return res

    if task.route is not None:
        # The incumbent's order is a feasible point (Theorem 3): start the descent there.
        try:
            fixed = model.fix_route(task.route)
        except PlanningError:
            fixed = []
        if fixed and run("incumbent", task.ceiling_s, _check_s(deadline, True), fixed) == "sat":
            best = model.route()

    # Phase 1: the team bound B. Descend from the incumbent's objective in steps that
    # grow while Z3 answers sat and halve when it does not (unsat raises the floor).
    # Each target is tried as a large-neighbourhood search: the best route's first p
    # arcs fixed (longest prefix first), Z3 re-plans the rest; p = 0 is the full problem.
    lo, hi = task.floor_s, task.ceiling_s if best is None else best.bound_s
    step = max(tol_s, 0.1 * (hi - lo))
    while hi - lo > tol_s and time.monotonic() < deadline - 0.05:
        target = hi if best is None else max(lo + 0.5 * tol_s, hi - step)
        res = _try_target(model, best, target, deadline, run)
        if res == "sat":
            best = model.route()
            hi = min(hi, best.bound_s)
            step *= 2.0
            continue
        if best is None:
            return None  # not even the incumbent's objective in time: nothing to offer
        if res == "unsat":
            lo = target
        step = min(0.5 * step, 0.5 * (hi - lo))
        if step < 0.5 * tol_s:
            break
    if best is None:
        return None
    # Phase 2: the UAV's own finish, under the bound found (finishing earlier frees pads).
    lo_f, hi_f = 0.0, best.finish_s
    step = max(5 * tol_s, 0.1 * hi_f)
    cap = best.bound_s
    while hi_f - lo_f > 5 * tol_s and time.monotonic() < deadline - 0.05:
        target = max(lo_f, hi_f - step)
        extra = [model.bound <= cap, model.finish <= target]
        res = run("finish", target, _check_s(deadline, False), extra)
        if res == "sat":
            best, hi_f = model.route(), min(hi_f, model.route().finish_s)
            step *= 2.0
        else:
            if res == "unsat":
                lo_f = target
            step *= 0.5
            if step < 5 * tol_s:
                break
    return replace(best, checks=tuple(checks))


def _try_target(
    model: AoModel, best: AoRoute | None, target: float, deadline: float, run: _Run
) -> str:
    """Moves for one target bound, cheapest first; "sat" leaves the model for `route()`."""
    route = [] if best is None else [(v.node, v.ride_in) for v in best.visits]
    for cand in _insertions(model, route, target)[:4]:
        left = deadline - time.monotonic()
        if left <= 0.05:
            return "unknown"
        if run("insert", target, min(left, 2.0), model.fix_route(cand)) == "sat":
            return "sat"
    n = len(route)
    prefixes = sorted({p for p in (n - 2, (2 * n) // 3, n // 3) if p > 0}, reverse=True)
    for p in [*prefixes, 0]:
        left = deadline - time.monotonic()
        if left <= 0.05:
            return "unknown"
        timeout = left / 3.0 if p == 0 else min(left, 1.0 + 0.2 * (len(route) - p))
        res = run("bound", target, timeout, model.fix_route(route[: p + 1]) if p else [])
        if res == "sat" or (res == "unsat" and p == 0):
            return res
    return "unknown"


def _insertions(
    model: AoModel, route: list[tuple[int, bool]], target: float
) -> list[list[tuple[int, bool]]]:
    """Routes that add the sites a bound of `target` requires, each at its cheapest place.

    With an extra charging stop (an unused charging depot copy) before the first one as a
    second variant. Z3 then only has to time them (fixed arcs), which it does in ~1 s.
    """
    t = model.task
    if not route:
        return []
    used = {n for n, _ in route}
    arcs = {(a.i, a.j): a for a in t.arcs if not a.ride}
    have = set(t.start_covers)
    for (i, _), (j, ride) in itertools.pairwise(route):
        if not ride and (i, j) in arcs:
            have |= set(arcs[i, j].covers)
    missing = [sid for sid, c in t.optional if c > target and sid not in have]
    out = list(route)
    for sid in missing:
        if sid in have:
            continue
        options = []
        for node in range(len(t.nodes)):
            if node in used:
                continue
            for k in range(len(out) - 1):
                (i, _), (j, ride) = out[k], out[k + 1]
                a1, a2 = arcs.get((i, node)), arcs.get((node, j))
                if ride or a1 is None or a2 is None or sid not in a1.covers + a2.covers:
                    continue
                if t.nodes[i].kind == "rdv" and not out[k][1]:
                    continue  # flown onto a UGV: it rides on before it flies again
                extra = a1.length_m + a2.length_m - (arcs[i, j].length_m if (i, j) in arcs else 0)
                options.append((extra, k, node))
        if not options:
            return []
        _, k, node = min(options)
        out.insert(k + 1, (node, False))
        used.add(node)
        have |= set(arcs[out[k][0], node].covers) | set(arcs[node, out[k + 2][0]].covers)
    if out == route:
        return []
    cands = [out]
    first = next((k for k, (n, _) in enumerate(out) if n not in {m for m, _ in route}), None)
    depots = [i for i, n in enumerate(t.nodes) if n.kind == "depot" and n.charges and i not in used]
    if first is not None and depots:
        best_extra: tuple[float, int, int] | None = None
        for k in range(first):
            (i, _), (j, ride) = out[k], out[k + 1]
            if ride or (t.nodes[i].kind == "rdv" and not out[k][1]):
                continue
            for dep in depots:
                a1, a2 = arcs.get((i, dep)), arcs.get((dep, j))
                if a1 and a2:
                    extra = a1.length_m + a2.length_m
                    if best_extra is None or extra < best_extra[0]:
                        best_extra = (extra, k, dep)
        if best_extra is not None:
            _, k, dep = best_extra
            cands.append([*out[: k + 1], (dep, False), *out[k + 1 :]])
    return cands


def _check_s(deadline: float, first: bool) -> float:
    """The first check may use everything left; later ones a third, so that several run."""
    left = deadline - time.monotonic()
    return left if first else max(min(left, 2.0), left / 3.0)
