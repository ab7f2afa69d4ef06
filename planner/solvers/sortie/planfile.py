"""A decoded candidate as a plan file (`uavugv-plan/1`), times rounded up to whole milliseconds."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import replace

from planner.continuous.implementation import simulate
from planner.model.plan import Breakpoint, Plan, VehiclePlan
from planner.model.problem import PlanningProblem
from planner.solvers.sortie.model import XY, Decoded, UavBreakpoint

__all__ = ["ceil_ms", "plan_of", "put"]

_T_TOL = 1e-6


def plan_of(problem: PlanningProblem, dec: Decoded) -> Plan:
    """The implementation of `dec`: every timeline closed at the (rounded) mission end."""
    ids = {v.id for v in problem.start.vehicles}
    t_end = ceil_ms(max(dec.mission_s, 1e-3)) + 0.05  # room for the rounding below
    vehicles: list[VehiclePlan] = []
    for v in problem.agents:
        if v.id not in ids:
            continue
        start = problem.start.vehicle(v.id)
        if v.id in dec.ugvs:
            g = dec.ugvs[v.id]
            # A track stands still only where it holds for UAVs on it (the rules): a wait.
            pts: list[UavBreakpoint] = [
                (t, p, "move" if p != q else "wait", None, None)
                for t, p, q in zip(g.ts, g.ps, [*g.ps[1:], g.ps[-1]], strict=True)
            ]
            t_last, p_last, *_ = pts[-1]
            pts[-1] = (t_last, p_last, "wait", None, None)
            tl = _timeline(pts, t_end)
            vehicles.append(VehiclePlan(v.id, "ugv", start.energy_j, tl))
        else:
            u = dec.uavs[v.id]
            last = u.bps[-1]
            end_at = None
            if last[2] == "dock" and last[3] in dec.ugvs:
                end_at = dec.ugvs[last[3]].pos(t_end)  # it rides its host to the end
            tl = _timeline(u.bps, t_end, end_at)
            vehicles.append(VehiclePlan(v.id, "uav", start.energy_j, tl))
    draft = Plan(
        scenario=problem.world.scenario,
        origin_lat=problem.world.origin_lat,
        origin_lon=problem.world.origin_lon,
        task_sites=tuple(problem.sites),
        vehicles=tuple(vehicles),
        mission_time_s=t_end,
        coverage_time_s=None,
    )
    sim = simulate(draft, problem.model)
    return replace(draft, coverage_time_s=sim.coverage_time_s, mission_time_s=sim.mission_time_s)


def put(bps: list[UavBreakpoint], bp: UavBreakpoint) -> None:
    """Append a breakpoint; one at the same instant replaces the previous one (keeps its site)."""
    if bps and bp[0] <= bps[-1][0] + _T_TOL:
        t_prev = bps[-1][0]
        site = bp[4] if bp[4] is not None else bps[-1][4]
        bps[-1] = (max(t_prev, bp[0]), bp[1], bp[2], bp[3], site)
        return
    bps.append(bp)


def ceil_ms(t: float) -> float:
    return math.ceil(t * 1000.0 - 1e-6) / 1000.0


def _timeline(
    pts: Iterable[UavBreakpoint],
    t_end: float,
    end_at: XY | None = None,
) -> tuple[Breakpoint, ...]:
    """Breakpoints rounded up to whole milliseconds (never faster than planned), closed at t_end."""
    out: list[Breakpoint] = []
    t_raw = 0.0
    for t, p, mode, host, _site in pts:
        tr = ceil_ms(t)
        if out and out[-1].mode == "move":
            # every rounded move lasts at least as long as planned
            tr = max(tr, out[-1].t + ceil_ms(t - t_raw))
        t_raw = t
        if out and tr <= out[-1].t:
            if mode != "move" or out[-1].mode == "move":
                out[-1] = replace(out[-1], x=p[0], y=p[1], mode=mode, host=host)
            continue
        if tr >= t_end:
            break
        out.append(Breakpoint(tr, p[0], p[1], mode, host=host))
    last = out[-1]
    if last.mode == "move":
        raise ValueError("a timeline cannot end moving")
    x, y = (last.x, last.y) if end_at is None else end_at
    out.append(Breakpoint(t_end, x, y, "end", host=last.host if last.mode == "dock" else None))
    return tuple(out)
