"""Discrete trajectory -> implementation: the plan file of a trajectory of S_d.

Every step of gamma_d seconds becomes continuous segments:

- a UGV drives the road path between its nodes (every bend of the polyline,
  never a shortcut) at the constant speed that takes the whole step, or waits;
- a UAV flies straight to its next node in the cheapest way the sampled
  system's flight cost allows (`planner.discrete.system.flight_energy`): cruising
  for the whole step, or dashing at top speed and then hovering, or landing
  (on a depot pad if there is one); staying is a depot dock, an off-pad
  landing or a hover; docking rides on the UGV;
- the mission ends when the last vehicle finishes its last move (plus a
  landing when the scenario charges time for one).

A take-off's window (ground rules) is the end of the ground step before the
flight; a UAV on the ground at the start that flies in step 0 has no such
step, so it first stands its take-off window on its pad (one UAV after
another on the same host when the rules allow one pad operation at a time)
and the flight takes the rest of the step. The discrete model does not charge
that take-off (its time nor its energy): the belief after it is lowered by the
take-off energy and the continuous-model check decides.

The energies at step boundaries are the discrete levels, recorded as the
planner's beliefs (`energy_j`), which the verifier checks against the
continuous model.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

from planner.continuous.flight import FlightOption, flight_energy
from planner.continuous.implementation import simulate
from planner.discrete.trajectory import DiscreteTrajectory, UavAction
from planner.model.plan import Breakpoint, Mode, Plan, TaskSitePoint, VehiclePlan
from vehicle_models.specs import GroundRules, UavSpec

__all__ = ["trajectory_to_plan"]

XY = tuple[float, float]


def _ceil_ms(t: float) -> float:
    return math.ceil(t * 1000.0 - 1e-6) / 1000.0


def _depot_at(traj: DiscreteTrajectory, xy: XY) -> str | None:
    d = traj.system.problem.world.depot_at(*xy)
    return None if d is None else d.id


def _merge(points: list[Breakpoint]) -> list[Breakpoint]:
    """Drop breakpoints that only repeat the stationary segment before them."""
    out: list[Breakpoint] = []
    for bp in points:
        if out:
            prev = out[-1]
            if bp.t <= prev.t + 1e-9:
                out[-1] = replace(bp, site=bp.site or prev.site, energy_j=bp.energy_j)
                continue
            stationary = prev.mode in ("wait", "hover", "landed", "dock")
            same_place = math.dist((prev.x, prev.y), (bp.x, bp.y)) < 1e-6
            if (
                stationary
                and bp.mode == prev.mode
                and bp.host == prev.host
                and same_place
                and bp.site is None
            ):
                continue
        out.append(bp)
    return out


def _ugv_timeline(traj: DiscreteTrajectory, gid: str) -> list[Breakpoint]:
    s = traj.system
    step = s.step_s
    roads = s.problem.world.roads
    unit = s.ugv_levels[gid].unit_j
    visited = _site_at_boundaries(traj)
    out: list[Breakpoint] = []
    steps = traj.ugv[gid]
    for k, st in enumerate(steps[:-1]):
        t0 = k * step
        here = s.ugv_nodes[st.node]
        nxt = s.ugv_nodes[steps[k + 1].node]
        site = visited.get((gid, k))
        if st.moving:
            path = roads.path(here, nxt)
            length = sum(math.dist(a, b) for a, b in itertools.pairwise(path))
            speed = length / step
            out.append(
                Breakpoint(t0, here[0], here[1], "move", energy_j=st.level * unit, site=site)
            )
            cum = 0.0
            for a, b in itertools.pairwise(path):
                cum += math.dist(a, b)
                out.append(Breakpoint(t0 + cum / speed, b[0], b[1], "move"))
        else:
            out.append(
                Breakpoint(t0, here[0], here[1], "wait", energy_j=st.level * unit, site=site)
            )
    last = steps[-1]
    end_xy = s.ugv_nodes[last.node]
    out.append(
        Breakpoint(
            traj.horizon * step,
            end_xy[0],
            end_xy[1],
            "wait",
            energy_j=last.level * unit,
            site=visited.get((gid, traj.horizon)),
        )
    )
    return out


def _uav_timeline(traj: DiscreteTrajectory, uid: str) -> list[Breakpoint]:
    s = traj.system
    p = s.problem
    step = s.step_s
    spec = p.uav(uid).spec
    unit = s.uav_levels[uid].unit_j
    visited = _site_at_boundaries(traj)
    out: list[Breakpoint] = []
    steps = traj.uav[uid]
    for k, st in enumerate(steps[:-1]):
        t0 = k * step
        here = s.uav_nodes[st.node]
        nxt = s.uav_nodes[steps[k + 1].node]
        belief = st.level * unit
        site = visited.get((uid, k))
        if st.action in (UavAction.FLY, UavAction.SWEEP):
            path = [here, nxt]
            if st.action is UavAction.SWEEP:
                sw = s.sweep(uid, st.node, steps[k + 1].node)
                if sw is None:
                    raise ValueError(f"{uid} step {k}: not a sweep of the sampled system")
                path = [here, *sw.path[1:-1], nxt]
            lift = _first_takeoff_s(traj, uid) if k == 0 else 0.0
            if lift > 0.0:
                start = p.start.vehicle(uid)
                ground: Mode = "dock" if start.host else "landed"
                out.append(
                    Breakpoint(
                        0.0, here[0], here[1], ground, host=start.host, energy_j=belief, site=site
                    )
                )
                belief = max(0.0, belief - p.rules.takeoff_energy_j)
                site = None  # visited standing there, at t = 0
            out += _flight(path, t0 + lift, step - lift, spec, p.rules, traj, belief, site)
        elif st.action is UavAction.DOCK:
            out.append(
                Breakpoint(t0, here[0], here[1], "dock", host=st.host, energy_j=belief, site=site)
            )
        else:
            depot = _depot_at(traj, here)
            mode: Mode = "dock" if depot else ("landed" if p.rules.off_pad_landing else "hover")
            out.append(
                Breakpoint(t0, here[0], here[1], mode, host=depot, energy_j=belief, site=site)
            )
    last = steps[-1]
    end_xy = s.uav_nodes[last.node]
    t_end = traj.horizon * step
    prev = steps[-2] if len(steps) > 1 else None
    host: str | None
    if prev is not None and prev.action is UavAction.DOCK:
        host = prev.host
    else:
        host = _depot_at(traj, end_xy) or _ugv_host_at(traj, end_xy, traj.horizon)
    out.append(
        Breakpoint(
            t_end,
            end_xy[0],
            end_xy[1],
            "dock",
            host=host,
            energy_j=last.level * unit,
            site=visited.get((uid, traj.horizon)),
        )
    )
    return out


def _flight(
    path: list[XY],
    t0: float,
    step: float,
    spec: UavSpec,
    rules: GroundRules,
    traj: DiscreteTrajectory,
    belief: float,
    site: str | None,
) -> list[Breakpoint]:
    """One step of flight along `path` in the cheapest way its cost class allows."""
    legs = [math.dist(a, b) for a, b in itertools.pairwise(path)]
    d = sum(legs)
    _, option = flight_energy(spec, rules, d, step)
    first = Breakpoint(t0, path[0][0], path[0][1], "move", energy_j=belief, site=site)
    out = [first]
    t = t0
    for (x, y), leg in zip(path[1:-1], legs, strict=False):
        if option is FlightOption.CRUISE:
            t += step * leg / d
        else:
            t += _ceil_ms(leg / spec.max_speed_mps)
        out.append(Breakpoint(t, x, y, "move"))
    if option is FlightOption.CRUISE:
        return out
    arrive = t + _ceil_ms(legs[-1] / spec.max_speed_mps)
    if arrive >= t0 + step - 1e-3:
        return out
    end = path[-1]
    depot = _depot_at(traj, end)
    if option is FlightOption.DASH_HOVER:
        out.append(Breakpoint(arrive, end[0], end[1], "hover"))
    elif depot is not None:
        out.append(Breakpoint(arrive, end[0], end[1], "dock", host=depot))
    else:
        out.append(Breakpoint(arrive, end[0], end[1], "landed"))
    return out


def _first_takeoff_s(traj: DiscreteTrajectory, uid: str) -> float:
    """When a UAV on the ground at the start that flies in step 0 can be airborne."""
    p = traj.system.problem
    rules = p.rules
    if rules.takeoff_time_s <= 0.0 and rules.takeoff_energy_j <= 0.0:
        return 0.0

    def lifts(vid: str) -> bool:
        first = traj.uav[vid][0]
        return not p.start.vehicle(vid).airborne and first.action in (
            UavAction.FLY,
            UavAction.SWEEP,
        )

    if not lifts(uid):
        return 0.0
    w = max(rules.takeoff_time_s, 1e-3)
    if not rules.single_pad_operations:
        return _ceil_ms(w)
    host = p.start.vehicle(uid).host
    before = [v for v in sorted(traj.uav) if v < uid and lifts(v)]
    before = [v for v in before if p.start.vehicle(v).host == host]
    return _ceil_ms(w * (1 + len(before)))


def _ugv_host_at(traj: DiscreteTrajectory, xy: XY, k: int) -> str | None:
    s = traj.system
    for gid, steps in traj.ugv.items():
        if math.dist(s.ugv_nodes[steps[k].node], xy) < 1.0:
            return gid
    return None


def _site_at_boundaries(traj: DiscreteTrajectory) -> dict[tuple[str, int], str]:
    """(vehicle, step) -> the task site it stands on for the first time there."""
    s = traj.system
    out: dict[tuple[str, int], str] = {}
    first = traj.visited_sites()
    for site, k in first.items():
        node = s.site_node[site]
        road = s.site_road_node.get(site)
        for uid, steps in traj.uav.items():
            if steps[k].node == node and (uid, k) not in out:
                out[(uid, k)] = site
                break
        else:
            for gid, g_steps in traj.ugv.items():
                if road is not None and g_steps[k].node == road and (gid, k) not in out:
                    out[(gid, k)] = site
                    break
    return out


def _finish(timeline: list[Breakpoint], t_end: float) -> tuple[Breakpoint, ...]:
    """Cut a timeline at the mission end and close it with an `end` breakpoint."""
    kept = [bp for bp in timeline if bp.t < t_end - 1e-9]
    last = timeline[-1]
    for bp in timeline:
        if bp.t >= t_end - 1e-9:
            last = bp
            break
    end = replace(last, t=t_end, mode="end")
    return tuple(_merge([*kept, end]))


def _last_activity(timeline: list[Breakpoint]) -> float:
    """When a vehicle's final move is over: the start of the segment after its last move."""
    t = 0.0
    for a, b in itertools.pairwise(timeline):
        if a.mode == "move":
            t = b.t
    return t


def trajectory_to_plan(traj: DiscreteTrajectory, *, trim: bool = True) -> Plan:
    """The implementation zeta of `traj`, as a plan file.

    With `trim` the mission ends when the last vehicle has finished its last
    move; without it, at the trajectory's last step boundary (so every step,
    including trailing charging, is part of the implementation).
    """
    s = traj.system
    p = s.problem
    rules = p.rules
    timelines: dict[str, list[Breakpoint]] = {}
    for gid in traj.ugv:
        timelines[gid] = _merge(_ugv_timeline(traj, gid))
    for uid in traj.uav:
        timelines[uid] = _merge(_uav_timeline(traj, uid))
    t_end = 0.0
    for vid, tl in timelines.items():
        finish = _last_activity(tl)
        if vid in traj.uav and tl[-1].mode == "dock" and finish > 0:
            # A UAV whose last move ends the step lands after it.
            arrive_kind = [bp for bp in tl if bp.t <= finish + 1e-9]
            if arrive_kind and arrive_kind[-1].mode in ("dock", "landed"):
                finish += rules.landing_time_s
        t_end = max(t_end, finish)
    if not trim:
        t_end = max(t_end, traj.horizon * s.step_s)
    t_end = _ceil_ms(max(t_end, 1e-3))
    by_id = {a.id: a for a in p.agents}
    vehicles = []
    for v in p.agents:
        if v.id not in timelines:
            continue
        tl = timelines[v.id]
        if t_end > tl[-1].t:
            # Extend the final stationary segment up to the mission end.
            tl = [*tl, replace(tl[-1], t=t_end, site=None, energy_j=None)]
        start = p.start.vehicle(v.id)
        vehicles.append(VehiclePlan(v.id, by_id[v.id].type, start.energy_j, _finish(tl, t_end)))
    sites = tuple(TaskSitePoint(site.id, site.x, site.y) for site in p.sites)
    draft = Plan(
        scenario=p.world.scenario,
        origin_lat=p.world.origin_lat,
        origin_lon=p.world.origin_lon,
        task_sites=sites,
        vehicles=tuple(vehicles),
        mission_time_s=t_end,
        coverage_time_s=None,
        solvers=(),
    )
    sim = simulate(draft, p.model)
    coverage = sim.coverage_time_s
    return replace(draft, coverage_time_s=coverage, mission_time_s=sim.mission_time_s)
