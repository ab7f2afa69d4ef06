"""From AO routes back to a plan: each route's breakpoints spliced into the incumbent."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

from planner.continuous.implementation import Simulation, simulate
from planner.continuous.segments import segments_of
from planner.model.plan import Breakpoint, Mode, Plan, VehiclePlan
from planner.model.problem import PlanningProblem
from planner.solvers.ao.data import INF, XY, AoRoute, AoTask
from planner.solvers.ao.tasks import finish_time, first_visits

__all__ = ["assemble", "route_breakpoints"]


def _put(out: list[Breakpoint], bp: Breakpoint) -> None:
    """Append on the millisecond grid of the plan file; a later breakpoint at the same
    millisecond replaces the earlier one (it describes the segment that follows)."""
    bp = replace(bp, t=round(bp.t, 3))
    if out and bp.t <= out[-1].t:
        out[-1] = replace(bp, t=out[-1].t)
    else:
        out.append(bp)


def route_breakpoints(task: AoTask, route: AoRoute) -> list[Breakpoint]:
    """The UAV's timeline up to its final rest (the `end` is added by the caller)."""
    out: list[Breakpoint] = []
    visits = route.visits
    for k, v in enumerate(visits):
        node = task.nodes[v.node]
        final = k == len(visits) - 1
        xy = (node.x, node.y)
        e = v.energy_j
        if node.kind == "rdv":
            if not v.ride_in:
                if v.arrive_s < node.gamma - 1e-6:
                    mode: Mode = "landed" if v.prelanded else "hover"
                    _put(out, Breakpoint(v.arrive_s, *xy, mode, energy_j=e))
                _put(out, Breakpoint(node.gamma, *xy, "dock", host=node.host))
            elif not final and visits[k + 1].ride_in is False:
                _put(out, Breakpoint(node.gamma, *xy, "move"))
        elif node.kind == "start" and task.start_mode == "ugv":
            _put(out, Breakpoint(0.0, *xy, "dock", host=node.host, energy_j=e))
        elif v.leave_s > v.stay_s + 1e-6 or final or k == 0:
            if v.ground and node.kind in ("depot", "start") and node.host is not None:
                _put(out, Breakpoint(v.stay_s, *xy, "dock", host=node.host, energy_j=e))
            elif v.ground:
                _put(out, Breakpoint(v.stay_s, *xy, "landed", energy_j=e))
            else:
                _put(out, Breakpoint(v.stay_s, *xy, "hover", energy_j=e))
        if final or not v.splits:
            continue
        nxt = task.nodes[visits[k + 1].node]
        total = sum(m for _, m in v.splits)
        t, done = v.leave_s, 0.0
        for speed, metres in v.splits:
            if metres <= 1e-6:
                continue
            s = done / total
            p = (node.x + s * (nxt.x - node.x), node.y + s * (nxt.y - node.y))
            _put(out, Breakpoint(t, *p, "move"))
            t += metres / speed
            done += metres
    return out


def _ends(
    timeline: Sequence[Breakpoint], t_end: float, xy: XY, host: str | None, vtype: str = "uav"
) -> tuple[Breakpoint, ...]:
    kept = [bp for bp in timeline if round(bp.t, 3) < t_end]
    if kept and kept[-1].mode == "end":
        # The vehicle had ended earlier: it rests there until the new mission end.
        last = kept[-1]
        rest: Mode = "wait" if vtype == "ugv" else ("dock" if last.host else "landed")
        kept[-1] = replace(last, mode=rest)
    return (*kept, Breakpoint(t_end, xy[0], xy[1], "end", host=host))


def assemble(
    problem: PlanningProblem,
    incumbent: Plan,
    sim: Simulation,
    tasks: dict[str, AoTask],
    routes: dict[str, AoRoute],
) -> Plan | None:
    """The incumbent with these UAVs' routes; every timeline ends at the new mission end."""
    rules, world = problem.rules, problem.world
    ugvs = {g.id for g in problem.ugvs}
    r = world.visit_radius_m
    uav_tl: dict[str, list[Breakpoint]] = {}
    finish: dict[str, float] = {}
    for u in problem.uavs:
        if u.id in routes:
            uav_tl[u.id] = route_breakpoints(tasks[u.id], routes[u.id])
            finish[u.id] = routes[u.id].finish_s
        else:
            uav_tl[u.id] = list(incumbent.vehicle(u.id).timeline)
            finish[u.id] = finish_time(incumbent.vehicle(u.id), rules.landing_time_s)
    covered: set[str] = set()
    for uid, tl in uav_tl.items():
        if uid in routes:
            tl = [*tl, replace(tl[-1], t=tl[-1].t + 1.0, mode="end")]
        vp = VehiclePlan(uid, "uav", 0.0, tuple(tl))
        covered |= set(first_visits(segments_of(vp), tl[-1], ugvs, problem.sites, r))
    t_end = max([1e-3, *finish.values()])
    ugv_seen = {
        g: first_visits(sim.segments(g), incumbent.vehicle(g).timeline[-1], ugvs, problem.sites, r)
        for g in ugvs
    }
    for s in problem.sites:
        if s.id not in covered:
            first = min((ugv_seen[g][s.id] for g in ugvs if s.id in ugv_seen[g]), default=INF)
            t_end = max(t_end, first)
    if t_end == INF:
        return None  # a site nobody would visit (the model's coverage is only a model)
    t_end = math.ceil(t_end * 1000.0 - 1e-6) / 1000.0
    if not t_end < incumbent.mission_time_s - 1e-3:
        return None
    vehicles = []
    for vp in incumbent.vehicles:
        if vp.type == "ugv":
            ended = _ends(vp.timeline, t_end, sim.position_at(vp.id, t_end), None, "ugv")
        elif vp.id in routes:
            last = uav_tl[vp.id][-1]
            host = last.host
            xy = sim.position_at(host, t_end) if host in ugvs else (last.x, last.y)
            ended = _ends(uav_tl[vp.id], t_end, xy, host)
        else:
            host = sim.host_at(vp.id, t_end)
            ended = _ends(vp.timeline, t_end, sim.position_at(vp.id, t_end), host)
        vehicles.append(replace(vp, timeline=ended))
    draft = replace(
        incumbent,
        vehicles=tuple(vehicles),
        mission_time_s=t_end,
        coverage_time_s=None,
        solvers=(),
        compute_total_s=0.0,
    )
    new_sim = simulate(draft, problem.model)
    return replace(draft, coverage_time_s=new_sim.coverage_time_s)
