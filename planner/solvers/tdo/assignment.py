"""Trajectories of S_d and assignments of the TDO model, both ways.

`warm_start` hints Z3's phases with a known trajectory (a warm start's, or the
incumbent's) and `decode` reads the trajectory of the model Z3 found. Both walk
the variables of `planner.solvers.tdo.encoding`'s model boundary by boundary.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import z3

from planner.discrete.trajectory import DiscreteTrajectory, UavAction, UavStep, UgvStep
from planner.solvers.tdo.connectives import CTX, never
from planner.solvers.tdo.encoding import _Model

__all__ = ["decode", "warm_start"]

_Hint = Callable[[z3.ExprRef, object], None]


def warm_start(
    model: _Model,
    traj: DiscreteTrajectory,
    deadline: float = math.inf,
    stopped: Callable[[], bool] = never,
) -> bool:
    """Hint Z3's phases with a known trajectory (`Solver.set_initial_value`).

    False, and as early as that is clear, if the model cannot be built before the
    deadline or a stop: no search could follow, so neither building nor hints are
    worth their time.
    """
    if not model.grow_to(traj.horizon + 1, deadline, stopped, whole=True):
        return False
    if time.monotonic() >= deadline or stopped():
        return False
    hint = _hinter(model)
    for k in range(model.built + 1):
        kk = min(k, traj.horizon)
        hint(model.running[k], k < traj.horizon)
        for u in model.uavs:
            _hint_uav(model, hint, traj, u, k, kk)
        for g in model.ugvs:
            _hint_ugv(model, hint, traj, g, k, kk)
    visited = traj.visited_sites()
    for site, lits in model.vis.items():
        for k, v in enumerate(lits):
            hint(v, site in visited and visited[site] <= k)
    return True


def _hinter(model: _Model) -> _Hint:
    """hint(x, value): Z3's initial phase for x (a Boolean, or a Z3 value)."""
    solver, ctx = model.solver.solver, CTX.ref()
    true, false = z3.BoolVal(True).as_ast(), z3.BoolVal(False).as_ast()

    def hint(x: z3.ExprRef, value: object) -> None:
        # Solver.set_initial_value casts each value anew: ~9000 hints on arl-corridor
        # take 0.16 s through it and 0.03 s through the C API.
        v = value.as_ast() if isinstance(value, z3.ExprRef) else (true if value else false)
        z3.Z3_solver_set_initial_value(ctx, solver, x.as_ast(), v)

    return hint


def _hint_uav(
    model: _Model, hint: _Hint, traj: DiscreteTrajectory, u: str, k: int, kk: int
) -> None:
    """UAV u at boundary k: the trajectory's boundary kk (its last, past its horizon)."""
    st = traj.uav[u][kk]
    for i, x in enumerate(model.at[u][k]):
        hint(x, i == st.node)
    hint(model.b[u][k], z3.IntVal(st.level))
    if k < model.built:
        act = st.action if k < traj.horizon else UavAction.STAY
        hint(model.fly[u][k], act is UavAction.FLY)
        hint(model.sweep[u][k], act is UavAction.SWEEP)
        nxt_node = traj.uav[u][min(k + 1, traj.horizon)].node
        for p_, sw, e in model.sweep_edges[u][k]:
            hint(e, act is UavAction.SWEEP and p_ == st.node and sw.target == nxt_node)
        hint(model.stay[u][k], act is UavAction.STAY)
        for g in model.ugvs:
            hint(model.dock[(u, g)][k], act is UavAction.DOCK and st.host == g)


def _hint_ugv(
    model: _Model, hint: _Hint, traj: DiscreteTrajectory, g: str, k: int, kk: int
) -> None:
    """UGV g at boundary k: the trajectory's boundary kk (its last, past its horizon)."""
    st_g = traj.ugv[g][kk]
    for i, x in enumerate(model.atg[g][k]):
        hint(x, i == st_g.node)
    hint(model.bg[g][k], z3.IntVal(st_g.level))
    if k < model.built:
        hint(model.mv[g][k], k < traj.horizon and st_g.moving)


def decode(model: _Model) -> DiscreteTrajectory:
    """The trajectory of the model Z3 found last, up to the step where it stops."""
    m = model.solver.model()
    stop = next(k for k in range(model.built + 1) if not _true(m, model.running[k]))
    uav = {u: _uav_steps(model, m, u, stop) for u in model.uavs}
    ugv = {g: _ugv_steps(model, m, g, stop) for g in model.ugvs}
    return DiscreteTrajectory(system=model.sys, horizon=stop, uav=uav, ugv=ugv)


def _true(m: z3.ModelRef, x: z3.BoolRef) -> bool:
    return bool(z3.is_true(m.eval(x, model_completion=True)))


def _node(m: z3.ModelRef, lits: list[z3.BoolRef]) -> int:
    return next(i for i, x in enumerate(lits) if _true(m, x))


def _val(m: z3.ModelRef, x: z3.ArithRef) -> int:
    return int(m.eval(x, model_completion=True).as_long())


def _uav_steps(model: _Model, m: z3.ModelRef, u: str, stop: int) -> tuple[UavStep, ...]:
    steps = []
    for k in range(stop + 1):
        action: UavAction | None = None
        host = None
        if k < stop:
            action, host = _uav_action(model, m, u, k)
        steps.append(UavStep(_node(m, model.at[u][k]), _val(m, model.b[u][k]), action, host))
    return tuple(steps)


def _uav_action(model: _Model, m: z3.ModelRef, u: str, k: int) -> tuple[UavAction, str | None]:
    if _true(m, model.fly[u][k]):
        return UavAction.FLY, None
    if _true(m, model.sweep[u][k]):
        return UavAction.SWEEP, None
    if _true(m, model.stay[u][k]):
        return UavAction.STAY, None
    return UavAction.DOCK, next(g for g in model.ugvs if _true(m, model.dock[(u, g)][k]))


def _ugv_steps(model: _Model, m: z3.ModelRef, g: str, stop: int) -> tuple[UgvStep, ...]:
    return tuple(
        UgvStep(
            _node(m, model.atg[g][k]),
            _val(m, model.bg[g][k]),
            k < stop and _true(m, model.mv[g][k]),
        )
        for k in range(stop + 1)
    )
