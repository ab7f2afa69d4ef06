"""The live loop: Algorithm 2 (shrinking-horizon execution) online, on vehicle time.

Every `step_s` of mission time (gamma_step), and at once when a lost link
comes back, the loop takes the state x from the latest telemetry and the task
sites not yet seen within the visit radius, and runs the iterative planner
(Algorithm 1) in a worker process within the budget. The worker also shifts
the incumbent to the same moment (`shift_plan`) and checks both with the
continuous-model verifier. A new plan is adopted only if it passed the check
and finishes earlier than the shifted incumbent; otherwise the incumbent
keeps flying.

Planning takes wall time, during which the vehicles fly on: a plan made
from the state at mission time T_k arrives at T_r > T_k. Its clock is kept
(plan time 0 is T_k), and it is adopted only if every vehicle is where the
plan has it at T_r - T_k (`fit`): a vehicle in the air within `AIR_TOL_M`
of its planned position, a UAV on the ground on the planned pad. A vehicle
that still stands where the plan starts it, while the plan has it moving
off already, fits too: it starts its missions of plan time 0 late, by at
most the compute lag, which the energy and rendezvous gates of
`execution.py` absorb and the next replan accounts for. No plan is adopted
while a UAV takes off, waits over a rendezvous or lands.

An incumbent that has a UAV on a UGV it is not on (`stale_hosts`: the plan
cannot be flown any more) is not kept for being short: any new plan that fits
replaces it.

Then only the vehicles whose missions changed get new uploads (`missions_changed`).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, replace

from gcs_bridge.hub import ActivePlan, Hub
from gcs_bridge.livestate import system_state
from gcs_bridge.missions import Hold, VehicleMissions, missions_changed, plan_to_missions
from planner.anytime.horizon import shift_plan
from planner.anytime.iterative import SolverNeeds, iterative_plan
from planner.continuous.implementation import AIRBORNE_MODES, GROUND_MODES, Simulation, simulate
from planner.model.errors import PlanningError
from planner.model.plan import Plan, SolverRecord
from planner.model.problem import PlanningProblem
from planner.solvers.api import Budget, verified
from planner.solvers.registry import make_solvers
from vehicle_models.fleet import FleetConfig

__all__ = [
    "LiveLoop",
    "StepRequest",
    "StepResult",
    "fit",
    "missed_rendezvous",
    "plan_step",
    "planning_reserve",
    "stale_hosts",
]

log = logging.getLogger(__name__)

AIR_TOL_M = 150.0
UGV_TOL_M = 60.0
IMPROVEMENT_S = 1.0  # a new plan must finish at least this much earlier than the incumbent
BUSY_PHASES = ("departing", "landing")


def planning_reserve(fleet: FleetConfig, margin_fraction: float) -> float:
    """The reserve the live planner plans with: the file's reserve plus an execution margin.

    The paper's model takes off and lands in no time; a real copter (and the mock)
    climbs to cruise altitude and descends again, and may hover over a rendezvous
    until the UGV is there. The margin keeps that energy in hand.
    """
    return min(0.9, fleet.planner.reserve_fraction + margin_fraction)


# The worker process ------------------------------------------------------------------


@dataclass(frozen=True)
class StepRequest:
    problem: PlanningProblem
    solvers: tuple[str, ...]
    budget_s: float
    incumbent: Plan | None = None
    shift_s: float = 0.0  # the incumbent's plan time at the moment of this request
    # What each solver needed in the earlier steps: the worker's chain is new every step,
    # so Algorithm 1's learned needs travel with the request and come back with the result.
    needs: SolverNeeds | None = None


@dataclass(frozen=True)
class StepResult:
    plan: Plan | None
    shifted_s: float | None  # remaining objective of the shifted incumbent, if it verified
    records: tuple[SolverRecord, ...]
    compute_s: float
    error: str | None = None
    needs: SolverNeeds | None = None  # updated with this step's runs


def plan_step(req: StepRequest) -> StepResult:
    """One step of Algorithm 2, in a worker process: new plan, shifted incumbent, both checked."""
    t0 = time.monotonic()
    budget = Budget.seconds(req.budget_s)  # the shifted incumbent's check is part of the step
    needs = req.needs if req.needs is not None else SolverNeeds()
    shifted_s = None
    shifted: Plan | None = None
    if req.incumbent is not None:
        try:
            sites = [s.id for s in req.problem.sites]
            shifted = shift_plan(req.incumbent, req.problem, req.shift_s, sites)
            verified(shifted, req.problem)
            shifted_s = shifted.mission_time_s
        except (PlanningError, ValueError) as exc:
            log.info("shifted incumbent dropped: %s", exc)
            shifted = None
    try:
        chain = make_solvers(req.solvers)
        # The shifted incumbent seeds the chain, so re-timing and AO can improve it even
        # when the constructive solvers find nothing from a mid-mission state.
        seed = shifted if shifted_s is not None else None
        result = iterative_plan(req.problem, chain, budget, incumbent=seed, needs=needs)
        verified(result.plan, req.problem)  # the chain checks; never upload on its word alone
    except PlanningError as exc:
        return StepResult(None, shifted_s, (), time.monotonic() - t0, str(exc), needs)
    return StepResult(result.plan, shifted_s, result.records, time.monotonic() - t0, None, needs)


def warm_up() -> bool:
    """Import the planner in the worker before the first real request."""
    return True


# Adoption ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Fit:
    """Whether a vehicle fits the new plan now, and from which plan time its missions start."""

    ok: bool
    from_plan_start: bool = False  # True: it stands where the plan starts it (late start)
    reason: str = ""


def fit(hub: Hub, plan: Plan, lag_s: float) -> dict[str, Fit]:
    """Match every vehicle's live state against the plan at plan time `lag_s` (see module doc)."""
    sim = simulate(plan, hub.model)
    lag = min(lag_s, plan.mission_time_s)
    out = {}
    for v in hub.fleet.vehicles:
        tel = hub.latest[v.id]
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
        if hub.airborne(v.id):
            d = math.dist(here, at_lag)
            good = planned_air and d <= AIR_TOL_M
            out[v.id] = Fit(good, reason="" if good else f"{v.id} flies {d:.0f} m off the plan")
            continue
        host = hub.placement(v.id).host
        if not planned_air and sim.host_at(v.id, lag) == host:
            out[v.id] = Fit(True)
        elif sim.host_at(v.id, 0.0) == host and math.dist(here, at_0) <= AIR_TOL_M:
            out[v.id] = Fit(True, from_plan_start=True)
        else:
            out[v.id] = Fit(False, reason=f"{v.id} is on the ground, not where planned")
    return out


def choose_missions(
    hub: Hub, plan: Plan, fits: Mapping[str, Fit], lag_s: float
) -> dict[str, VehicleMissions]:
    """Every vehicle's missions: from the adoption time, or from plan time 0 if it starts late."""
    at_lag = plan_to_missions(plan, hub.fleet, hub.frame, from_t=lag_s, world=hub.world)
    if not any(f.from_plan_start for f in fits.values()):
        return at_lag
    at_0 = plan_to_missions(plan, hub.fleet, hub.frame, from_t=0.0, world=hub.world)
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


def stale_hosts(hub: Hub, plan: Plan, plan_t: float) -> str | None:
    """Why `plan` no longer describes the fleet at plan time `plan_t`, or None.

    A UAV standing on a pad while the plan has it docked on a UGV out of the dock
    radius, or flying from one it was last docked on, cannot be brought back to the plan
    by waiting (the gates of `execution.py` absorb delays, not a UAV left behind): such
    an incumbent is not kept for being short, and is not handed to the planner as a seed.
    """
    sim = simulate(plan, hub.model)
    t = min(max(0.0, plan_t), plan.mission_time_s)
    radius = hub.fleet.rules.dock_radius_m
    for v in hub.fleet.uavs:
        tel = hub.latest.get(v.id)
        if tel is None or tel.x is None or tel.y is None or hub.airborne(v.id):
            continue
        planned = _last_host(sim, v.id, t)
        actual = hub.placement(v.id).host
        if actual is None or planned is None or planned == actual:
            continue  # off-pad it may be waiting for a late UGV: the gates handle that
        if sim.host_kind(planned) != "ugv":
            continue
        ugv = hub.latest.get(planned)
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


def busy(hub: Hub) -> str | None:
    """Why no plan may be adopted now (a take-off, landing or rendezvous under way), or None."""
    for v in hub.fleet.uavs:
        phase = hub.phase(v.id)
        if phase in BUSY_PHASES or phase.startswith("waiting for"):
            return f"{v.id} is {phase}"
    for v in hub.fleet.ugvs:
        parked = hub.parked.get(v.id)
        if isinstance(parked, Hold):
            for uav in parked.landing:
                if hub.placement(uav).host != v.id:
                    return f"{v.id} waits for {uav} to land"
    return None


# The loop ------------------------------------------------------------------------------


class LiveLoop:
    """Plans, replans every step, adopts better plans; see the module docstring."""

    def __init__(
        self,
        hub: Hub,
        problem: PlanningProblem,
        pool: Executor,
        *,
        solvers: Sequence[str],
        first_budget_s: float,
        step_budget_s: float,
        step_s: float,
        on_adopt: Callable[[int, float, Plan], None] | None = None,
    ) -> None:
        self.hub = hub
        self.on_adopt = on_adopt  # (version, mission time it starts at, plan): the records
        self.problem = problem
        self.pool = pool
        self.solvers = tuple(solvers)
        self.first_budget_s = first_budget_s
        self.step_budget_s = step_budget_s
        self.step_s = step_s
        self.version = 0
        self.last: StepResult | None = None
        self.needs = SolverNeeds()  # Algorithm 1's learned solver needs, from step to step

    async def _solve(self, req: StepRequest) -> StepResult:
        loop = asyncio.get_running_loop()
        res = await loop.run_in_executor(self.pool, plan_step, replace(req, needs=self.needs))
        if res.needs is not None:
            self.needs = res.needs
        return res

    def _problem_now(self) -> PlanningProblem:
        state = system_state(self.hub.fleet, self.hub.latest, self.hub.placements())
        return self.problem.with_state(state, self.hub.sites.left())

    async def first_plan(self) -> Plan:
        """Plan from the vehicles as they stand, start the mission clock and adopt the plan."""
        hub = self.hub
        hub.planner_status = f"planning the mission ({self.first_budget_s:g} s)"
        for v in hub.fleet.uavs:
            if not hub.airborne(v.id):
                hub.settle(v.id)  # on the start pad (a depot, when a UGV stands there too)
        problem = self._problem_now()
        res = await self._solve(StepRequest(problem, self.solvers, self.first_budget_s))
        self.last = res
        hub.counters.replans += 1
        if res.plan is None:
            raise PlanningError(f"no first plan: {res.error}")
        hub.clock.start(hub.latest)
        missions = plan_to_missions(res.plan, hub.fleet, hub.frame, world=hub.world)
        self._adopt(res.plan, 0.0, missions, frozenset(missions))
        hub.event(
            "replan",
            step=0,
            adopted=True,
            plan_min=round(res.plan.mission_time_s / 60, 1),
            compute_s=round(res.compute_s, 2),
        )
        return res.plan

    def _adopt(
        self,
        plan: Plan,
        t0: float,
        missions: Mapping[str, VehicleMissions],
        changed: frozenset[str],
    ) -> None:
        self.version += 1
        self.hub.counters.adopted += 1
        if self.on_adopt is not None:
            self.on_adopt(self.version, t0, plan)
        self.hub.publisher.plan(plan.dumps())
        for vid in changed:
            self.hub.publisher.mission(vid, missions[vid].to_json())
        self.hub.adopt(ActivePlan(plan, t0, missions, self.version, changed))
        end = (t0 + plan.mission_time_s) / 60
        self.hub.planner_status = f"plan v{self.version} adopted, ends at {end:.1f} min"

    async def run(self) -> None:
        """Replan every step until cancelled (the runner stops it when the mission is done)."""
        hub, step = self.hub, 1
        next_t = self.step_s
        while True:
            await hub.until(lambda t=next_t: hub.now() >= t or hub.replan_requested)
            hub.replan_requested = False
            if hub.lost:
                hub.planner_status = f"replan deferred: link lost ({', '.join(sorted(hub.lost))})"
                hub.event("replan", step=step, adopted=False, reason=hub.planner_status)
                next_t = hub.now() + self.step_s
                continue
            await self._outside_landings()
            await self._step(step)
            step += 1
            next_t = hub.now() + self.step_s

    async def _outside_landings(self) -> None:
        """Ground rules: plan only once no UAV is inside its landing window.

        A state carries no memory of a landing under way (the UAV stands on its pad, but
        does not charge for `landing_time_s`), so a plan from it would count on a charge
        that has not started (Algorithm 2 offline ends its steps the same way).
        """
        hub = self.hub
        with contextlib.suppress(TimeoutError):
            await hub.until(lambda: not hub.landing_under_way(), hub.fleet.rules.landing_time_s)

    async def _step(self, step: int) -> None:
        hub = self.hub
        active = hub.active
        if active is None or hub.sites.done:
            return
        t_k = hub.now()
        problem = self._problem_now()
        hub.planner_status = f"step {step}: planning {len(problem.sites)} sites"
        hub.poke()
        stale = stale_hosts(hub, active.plan, t_k - active.t0)
        if stale is not None:
            log.warning("step %d: the incumbent is stale (%s); any plan that fits replaces it",
                        step, stale)  # fmt: skip
        incumbent = None if stale is not None else active.plan
        req = StepRequest(problem, self.solvers, self.step_budget_s, incumbent, t_k - active.t0)
        res = await self._solve(req)
        self.last = res
        hub.counters.replans += 1
        if res.plan is None:
            log.debug(
                "step %d: no plan from %s, sites %s",
                step,
                problem.start,
                [s.id for s in problem.sites],
            )
        verdict = self._decide(res, active, t_k, keep_if_better=stale is None)
        if verdict is not None:
            hub.planner_status = f"step {step}: kept the incumbent ({verdict})"
            hub.event(
                "replan",
                step=step,
                adopted=False,
                reason=verdict,
                compute_s=round(res.compute_s, 2),
            )
            return
        hub.event(
            "replan",
            step=step,
            adopted=True,
            plan_min=round((res.plan.mission_time_s if res.plan else 0) / 60, 1),
            compute_s=round(res.compute_s, 2),
        )

    def _decide(
        self, res: StepResult, active: ActivePlan, t_k: float, *, keep_if_better: bool = True
    ) -> str | None:
        """Adopt the new plan if it is better (or the incumbent is stale) and fits; else why not."""
        hub = self.hub
        if res.plan is None:
            return f"no plan: {res.error}"
        inc_end = active.t0 + active.plan.mission_time_s
        if res.shifted_s is not None:
            inc_end = t_k + res.shifted_s
        if keep_if_better and t_k + res.plan.mission_time_s > inc_end - IMPROVEMENT_S:
            return "no better plan"
        why = busy(hub)
        if why is not None:
            return why
        lag = max(0.0, hub.now() - t_k)
        fits = fit(hub, res.plan, lag)
        bad = [f.reason for f in fits.values() if not f.ok]
        if bad:
            return "does not fit: " + "; ".join(bad)
        new = choose_missions(hub, res.plan, fits, lag)
        missed = missed_rendezvous(fits, new, lag)
        if missed is not None:
            return "does not fit: " + missed
        old = plan_to_missions(
            active.plan,
            hub.fleet,
            hub.frame,
            from_t=min(hub.now() - active.t0, active.plan.mission_time_s),
            world=hub.world,
        )
        changed = frozenset(missions_changed(old, new))
        self._adopt(res.plan, t_k, new, changed)
        return None
