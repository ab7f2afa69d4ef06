"""Whether a new plan may replace the incumbent now, and the missions it starts with.

Planning takes wall time, during which the vehicles fly on: a plan made from
the state at mission time T_k arrives at T_r > T_k. It is adopted only if
every vehicle is where the plan has it at T_r - T_k (`fit`), no take-off,
landing or rendezvous is under way (`busy`), and no late-starting UAV would
fly to a rendezvous already past (`missed_rendezvous`). An incumbent that has
a UAV on a UGV it is not on is stale (`stale_hosts`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from gcs_bridge.missions.items import Hold, VehicleMissions
from gcs_bridge.missions.legs import plan_to_missions
from gcs_bridge.session import LiveState
from planner.continuous.implementation import Simulation, simulate
from planner.continuous.segments import AIRBORNE_MODES, GROUND_MODES
from planner.model.plan import Plan

__all__ = ["Fit", "busy", "choose_missions", "fit", "missed_rendezvous", "stale_hosts"]

AIR_TOL_M = 150.0
UGV_TOL_M = 60.0
BUSY_PHASES = ("departing", "landing")


@dataclass(frozen=True)
class Fit:
    """Whether a vehicle fits the new plan now, and from which plan time its missions start."""

    ok: bool
    from_plan_start: bool = False  # True: it stands where the plan starts it (late start)
    reason: str = ""


def fit(state: LiveState, plan: Plan, lag_s: float) -> dict[str, Fit]:
    """Match every vehicle's live state against the plan at plan time `lag_s` (see module doc)."""
    sim = simulate(plan, state.model)
    lag = min(lag_s, plan.mission_time_s)
    out = {}
    for v in state.fleet.vehicles:
        tel = state.telemetry.latest[v.id]
        if tel.x is None or tel.y is None:
            out[v.id] = Fit(False, reason=f"{v.id}: no position")
            continue
        here = (tel.x, tel.y)
        at_lag, at_0 = sim.position_at(v.id, lag), sim.position_at(v.id, 0.0)
        if v.type == "ugv":
            if math.dist(here, at_lag) <= UGV_TOL_M:
                out[v.id] = Fit(True)
            elif math.dist(here, at_0) <= UGV_TOL_M:
                out[v.id] = Fit(True, from_plan_start=True)
            else:
                out[v.id] = Fit(False, reason=f"{v.id} is {math.dist(here, at_lag):.0f} m off")
            continue
        seg = sim.segment_at(v.id, lag)
        planned_air = seg is not None and seg.mode in AIRBORNE_MODES
        if state.telemetry.airborne(v.id):
            d = math.dist(here, at_lag)
            good = planned_air and d <= AIR_TOL_M
            out[v.id] = Fit(good, reason="" if good else f"{v.id} flies {d:.0f} m off the plan")
            continue
        host = state.telemetry.placement(v.id).host
        first = sim.segment_at(v.id, 0.0)
        # A plan that sends a grounded UAV off at t = 0 opens with the flight: it starts the
        # UAV where it stands, on whatever it stands on.
        at_once = first is not None and first.mode in AIRBORNE_MODES
        if not planned_air and sim.host_at(v.id, lag) == host:
            out[v.id] = Fit(True)
        elif (at_once or sim.host_at(v.id, 0.0) == host) and math.dist(here, at_0) <= AIR_TOL_M:
            out[v.id] = Fit(True, from_plan_start=True)
        else:
            out[v.id] = Fit(False, reason=f"{v.id} is on the ground, not where planned")
    return out


def choose_missions(
    state: LiveState, plan: Plan, fits: Mapping[str, Fit], lag_s: float
) -> dict[str, VehicleMissions]:
    """Every vehicle's missions: from the adoption time, or from plan time 0 if it starts late."""
    at_lag = plan_to_missions(plan, state.fleet, state.frame, from_t=lag_s, world=state.world)
    if not any(f.from_plan_start for f in fits.values()):
        return at_lag
    at_0 = plan_to_missions(plan, state.fleet, state.frame, from_t=0.0, world=state.world)
    return {vid: (at_0 if fits[vid].from_plan_start else at_lag)[vid] for vid in at_lag}


def missed_rendezvous(
    fits: Mapping[str, Fit], missions: Mapping[str, VehicleMissions], lag_s: float
) -> str | None:
    """Why a late-starting UAV would fly to a UGV rendezvous that is already past, or None.

    A UAV that starts its missions from plan time 0 (`from_plan_start`) reaches its
    rendezvous up to the compute lag late; a UGV whose missions start at the lag has no
    hold for a rendezvous before it (`plan_to_missions` drops it), so it drives on and
    the UAV would wait for a UGV that does not come.
    """
    for vid, vm in missions.items():
        if vm.type != "uav" or not fits[vid].from_plan_start:
            continue
        for leg in vm.legs:
            r = leg.rendezvous
            if r is not None and r.t_s < lag_s and not fits[r.ugv].from_plan_start:
                return f"{vid} would meet {r.ugv} at plan time {r.t_s:.0f} s, before {lag_s:.0f} s"
    return None


def stale_hosts(state: LiveState, plan: Plan, plan_t: float) -> str | None:
    """Why `plan` no longer describes the fleet at plan time `plan_t`, or None.

    A UAV standing on a pad while the plan has it docked on a UGV out of the dock
    radius, or flying from one it was last docked on, cannot be brought back to the plan
    by waiting (the gates of `execution.py` absorb delays, not a UAV left behind): such
    an incumbent is not kept for being short, and is not handed to the planner as a seed.
    """
    sim = simulate(plan, state.model)
    t = min(max(0.0, plan_t), plan.mission_time_s)
    radius = state.fleet.rules.dock_radius_m
    for v in state.fleet.uavs:
        tel = state.telemetry.latest.get(v.id)
        if tel is None or tel.x is None or tel.y is None or state.telemetry.airborne(v.id):
            continue
        planned = _last_host(sim, v.id, t)
        actual = state.telemetry.placement(v.id).host
        if actual is None or planned is None or planned == actual:
            continue  # off-pad it may be waiting for a late UGV: the gates handle that
        if sim.host_kind(planned) != "ugv":
            continue
        ugv = state.telemetry.latest.get(planned)
        if ugv is None or ugv.x is None or ugv.y is None:
            continue
        gap = math.dist((tel.x, tel.y), (ugv.x, ugv.y))
        if gap > radius:
            return f"{v.id} is on {actual}, not on {planned} ({gap:.0f} m away)"
    return None


def _last_host(sim: Simulation, vid: str, t: float) -> str | None:
    """The host the plan has the UAV on at t, or, if it flies then, the one it last left."""
    host = sim.host_at(vid, t)
    if host is not None:
        return host
    grounds = [s for s in sim.segments(vid) if s.mode in GROUND_MODES and s.t0 <= t]
    return grounds[-1].host if grounds and grounds[-1].mode == "dock" else None


def busy(state: LiveState) -> str | None:
    """Why no plan may be adopted now (a take-off, landing or rendezvous under way), or None."""
    for vid, mode in state.telemetry.taken_over.items():
        if state.telemetry.types[vid] == "uav":  # a UGV's next plan hands it back
            return f"{vid}'s autopilot flies it ({mode})"
    for v in state.fleet.uavs:
        phase = state.activity.phase(v.id)
        if phase in BUSY_PHASES or phase.startswith("waiting for"):
            return f"{v.id} is {phase}"
    for v in state.fleet.ugvs:
        parked = state.rendezvous.parked.get(v.id)
        if isinstance(parked, Hold):
            for uav in parked.landing:
                if state.telemetry.placement(uav).host != v.id:
                    return f"{v.id} waits for {uav} to land"
    return None
