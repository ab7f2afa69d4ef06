"""Trajectories of the sampled system S_d, and the transition relation T_d they must follow.

A discrete trajectory gives, at every step boundary k = 0..K, each vehicle's
node and energy level and the action it takes during step k. `transition_errors`
decides membership of T_d independently of any solver's encoding, so a
solver's output can be checked, and tests can generate trajectories of S_d.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from planner.discrete.system import SampledSystem

__all__ = [
    "DiscreteTrajectory",
    "UavAction",
    "UavStep",
    "UgvStep",
    "airborne",
    "on_ground",
    "riders",
    "start_takeoff_cost",
    "takes_off_from_ugv_at_start",
    "transition_errors",
]


class UavAction(Enum):
    FLY = "fly"  # to another node within reach, cost by flight class
    SWEEP = "sweep"  # along the road to another road node, passing the sites between
    STAY = "stay"  # at a depot: charge on a pad; elsewhere: landed (if allowed) or hover
    DOCK = "dock"  # on a UGV for the whole step: rides along and charges


@dataclass(frozen=True, slots=True)
class UavStep:
    node: int  # index in P_a
    level: int
    action: UavAction | None  # during the step that starts here; None at the last boundary
    host: str | None = None  # the UGV, for DOCK


@dataclass(frozen=True, slots=True)
class UgvStep:
    node: int  # index in P_g
    level: int
    moving: bool  # during the step that starts here


@dataclass(frozen=True)
class DiscreteTrajectory:
    system: SampledSystem
    horizon: int  # K: the number of steps
    uav: dict[str, tuple[UavStep, ...]]  # K + 1 entries each
    ugv: dict[str, tuple[UgvStep, ...]]

    def visited_sites(self) -> dict[str, int]:
        """Task site id -> first step at which a vehicle stands on it (key state classes)."""
        s = self.system
        out: dict[str, int] = {}
        swept: dict[str, int] = {}
        for uid, steps in self.uav.items():
            for k, st in enumerate(steps[:-1]):
                if st.action is UavAction.SWEEP:
                    sw = s.sweep(uid, st.node, steps[k + 1].node)
                    for site in sw.covers if sw is not None else ():
                        swept[site] = min(swept.get(site, k + 1), k + 1)
        for site, node in s.site_node.items():
            road = s.site_road_node.get(site)
            for k in range(self.horizon + 1):
                if any(steps[k].node == node for steps in self.uav.values()) or (
                    road is not None and any(steps[k].node == road for steps in self.ugv.values())
                ):
                    out[site] = k
                    break
            if site in swept and swept[site] < out.get(site, self.horizon + 1):
                out[site] = swept[site]
        return out


def _depot_at(system: SampledSystem, node: int) -> str | None:
    for depot, n in system.depot_node.items():
        if n == node:
            return depot
    return None


def on_ground(system: SampledSystem, step: UavStep) -> bool:
    """A step spent on the ground: docked, on a depot, or landed off-pad where allowed."""
    if step.action is UavAction.DOCK:
        return True
    if step.action is UavAction.STAY:
        return _depot_at(system, step.node) is not None or system.problem.rules.off_pad_landing
    return False


def airborne(system: SampledSystem, step: UavStep) -> bool:
    """A step in the air: a flight, a sweep, or a hover."""
    return step.action is not None and not on_ground(system, step)


def start_takeoff_cost(system: SampledSystem, uav: str) -> int:
    """Levels a UAV on the ground at the start pays if it flies in step 0.

    The paper's T_d starts every vehicle in x_0 and charges no take-off there; the
    continuous model (ground rules) makes a UAV standing on a pad at t = 0 stand its
    take-off window and pay its energy before it flies, so step 0's flight pays it.
    """
    if system.problem.start.vehicle(uav).airborne:
        return 0
    return system.uav_levels[uav].takeoff_cost


def takes_off_from_ugv_at_start(system: SampledSystem, uav: str) -> str | None:
    """The UGV a UAV stands on at the start, if a flight in step 0 stands its take-off there.

    `planner.discrete.to_plan` starts such a flight with the take-off window on the
    start's pad (the ground rules), so the UAV is docked on the UGV for the first
    moments of step 0.
    """
    p = system.problem
    rules = p.rules
    start = p.start.vehicle(uav)
    if start.airborne or start.host is None or start.host not in system.ugv_levels:
        return None
    if rules.takeoff_time_s <= 0.0 and rules.takeoff_energy_j <= 0.0:
        return None
    return start.host


def riders(traj: DiscreteTrajectory, ugv: str, k: int) -> list[str]:
    """The UAVs docked on `ugv` at some time of step k: those that dock on it for the step,
    and in step 0 those that take off from it (`takes_off_from_ugv_at_start`)."""
    out = []
    for uid, steps in traj.uav.items():
        act = steps[k].action
        if (act is UavAction.DOCK and steps[k].host == ugv) or (
            k == 0
            and act in (UavAction.FLY, UavAction.SWEEP)
            and takes_off_from_ugv_at_start(traj.system, uid) == ugv
        ):
            out.append(uid)
    return out


def transition_errors(traj: DiscreteTrajectory) -> list[str]:
    """Every way `traj` leaves T_d (empty: it is an execution trajectory of S_d)."""
    s = traj.system
    errors: list[str] = []
    charging_depots = {d.id for d in s.problem.world.depots if d.charges_uavs}
    for uid, steps in traj.uav.items():
        errors += _uav_errors(traj, uid, steps, charging_depots)
    for gid, g_steps in traj.ugv.items():
        errors += _ugv_errors(traj, gid, g_steps)
    return errors


def _uav_errors(
    traj: DiscreteTrajectory, uid: str, steps: tuple[UavStep, ...], charging_depots: set[str]
) -> list[str]:
    """How UAV uid's steps leave T_d: its boundaries, its start, each step."""
    s = traj.system
    k_max = traj.horizon
    lv = s.uav_levels[uid]
    if len(steps) != k_max + 1:
        return [f"{uid}: {len(steps)} boundaries for {k_max} steps"]
    errors: list[str] = []
    if steps[0].node != s.start_node[uid] or steps[0].level > lv.start:
        errors.append(f"{uid}: does not start at its start node/level")
    for k in range(k_max):
        errors += _uav_step_errors(traj, uid, k, steps[k], steps[k + 1], charging_depots)
    return errors


def _uav_step_errors(
    traj: DiscreteTrajectory, uid: str, k: int, a: UavStep, b: UavStep, charging_depots: set[str]
) -> list[str]:
    """How UAV uid's step k, from boundary a to boundary b, leaves T_d."""
    s = traj.system
    lv = s.uav_levels[uid]
    errors: list[str] = []
    # A ground step that the next step takes off from pays the take-off (its last
    # seconds in the continuous model).
    takeoff = lv.takeoff_cost if on_ground(s, a) and airborne(s, b) else 0
    lift = start_takeoff_cost(s, uid) if k == 0 else 0  # paid by step 0's flight
    if b.level < lv.reserve or b.level > lv.levels:
        errors.append(f"{uid} step {k}: level {b.level} outside [{lv.reserve}, {lv.levels}]")
    if a.action is UavAction.FLY:
        if b.node not in s.uav_neighbours[uid][a.node]:
            errors.append(f"{uid} step {k}: {a.node}->{b.node} is not a neighbour")
            return errors
        cost = lv.class_cost[s.uav_class_of(uid, a.node, b.node)] + lift
        if b.level > a.level - cost:
            errors.append(f"{uid} step {k}: flight costs {cost}, level {a.level}->{b.level}")
    elif a.action is UavAction.SWEEP:
        sw = s.sweep(uid, a.node, b.node)
        if sw is None:
            errors.append(f"{uid} step {k}: {a.node}->{b.node} is not a road sweep")
            return errors
        cost = lv.class_cost[s.uav_class_of_distance(uid, sw.length_m)] + lift
        if b.level > a.level - cost:
            errors.append(f"{uid} step {k}: sweep costs {cost}, level {a.level}->{b.level}")
    elif a.action is UavAction.STAY:
        errors += _stay_errors(s, uid, k, a, b, charging_depots, takeoff)
    elif a.action is UavAction.DOCK:
        errors += _dock_errors(traj, uid, k, a, b, takeoff)
    else:
        errors.append(f"{uid} step {k}: no action")
    return errors


def _stay_errors(
    s: SampledSystem,
    uid: str,
    k: int,
    a: UavStep,
    b: UavStep,
    charging_depots: set[str],
    takeoff: int,
) -> list[str]:
    """A stay: in place; it charges on a charging depot, keeps its level on another, else
    pays for landing or hovering (and, before a flight, the take-off)."""
    lv = s.uav_levels[uid]
    errors: list[str] = []
    if b.node != a.node:
        errors.append(f"{uid} step {k}: moved while staying")
    depot = _depot_at(s, a.node)
    if depot in charging_depots:
        limit = lv.charged(a.level)
    elif depot is not None:
        limit = a.level
    else:
        limit = a.level - lv.landed_cost
    if b.level > limit - takeoff:
        errors.append(f"{uid} step {k}: level {a.level}->{b.level} while staying")
    return errors


def _dock_errors(
    traj: DiscreteTrajectory, uid: str, k: int, a: UavStep, b: UavStep, takeoff: int
) -> list[str]:
    """A dock: with its host at both ends of the step, gaining at most a charging step."""
    s = traj.system
    lv = s.uav_levels[uid]
    host = traj.ugv.get(a.host or "")
    if host is None:
        return [f"{uid} step {k}: docked on unknown host {a.host}"]
    errors: list[str] = []
    if s.ugv_to_uav[host[k].node] != a.node or s.ugv_to_uav[host[k + 1].node] != b.node:
        errors.append(f"{uid} step {k}: not with its host {a.host}")
    if b.level > lv.charged(a.level) - takeoff:
        errors.append(f"{uid} step {k}: gained more than a charging step")
    return errors


def _ugv_errors(traj: DiscreteTrajectory, gid: str, g_steps: tuple[UgvStep, ...]) -> list[str]:
    """How UGV gid's steps leave T_d: its boundaries, its start, its pads, each step's energy."""
    s = traj.system
    k_max = traj.horizon
    lv_g = s.ugv_levels[gid]
    if len(g_steps) != k_max + 1:
        return [f"{gid}: {len(g_steps)} boundaries for {k_max} steps"]
    errors: list[str] = []
    if g_steps[0].node != s.start_node[gid] or g_steps[0].level > lv_g.start:
        errors.append(f"{gid}: does not start at its start node/level")
    for k in range(k_max):
        a_g, b_g = g_steps[k], g_steps[k + 1]
        charging = sum(
            1 for u in traj.uav.values() if u[k].action is UavAction.DOCK and u[k].host == gid
        )
        if charging > s.problem.ugv(gid).spec.pads:
            errors.append(f"{gid} step {k}: {charging} UAVs on its pads")
        pay = charging * lv_g.pay_per_charge
        if a_g.moving:
            edge_cost = s.ugv_edge_cost[gid].get((a_g.node, b_g.node))
            if edge_cost is None:
                errors.append(f"{gid} step {k}: {a_g.node}->{b_g.node} is not a road neighbour")
                continue
            cost_g = edge_cost
        else:
            cost_g = lv_g.wait_cost
            if b_g.node != a_g.node:
                errors.append(f"{gid} step {k}: moved while waiting")
        if b_g.level > a_g.level - cost_g - pay or b_g.level < lv_g.reserve:
            errors.append(f"{gid} step {k}: level {a_g.level}->{b_g.level} (cost {cost_g}+{pay})")
        if a_g.moving and not s.problem.rules.ugv_carries_uavs and (on := riders(traj, gid, k)):
            errors.append(f"{gid} step {k}: moves while {on[0]} is docked on it")
    return errors
