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
the executors absorb and the next replan accounts for. No plan is adopted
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
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Executor
from dataclasses import replace

from gcs_bridge.missions.items import VehicleMissions, missions_changed
from gcs_bridge.missions.legs import plan_to_missions
from gcs_bridge.replanning.adoption import (
    busy,
    choose_missions,
    fit,
    missed_rendezvous,
    stale_hosts,
)
from gcs_bridge.replanning.step import StepRequest, StepResult, plan_step
from gcs_bridge.session import LiveState
from gcs_bridge.state.plans import ActivePlan
from planner.anytime.iterative import SolverNeeds
from planner.model.errors import PlanningError
from planner.model.plan import Plan
from planner.model.problem import PlanningProblem

__all__ = ["LiveLoop"]

log = logging.getLogger(__name__)

IMPROVEMENT_S = 1.0  # a new plan must finish at least this much earlier than the incumbent


class LiveLoop:
    """Plans, replans every step, adopts better plans; see the module docstring."""

    def __init__(
        self,
        state: LiveState,
        problem: PlanningProblem,
        pool: Executor,
        *,
        solvers: Sequence[str],
        first_budget_s: float,
        step_budget_s: float,
        step_s: float,
        on_adopt: Callable[[int, float, Plan], None] | None = None,
    ) -> None:
        self.state = state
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
        """The problem from the fleet as it is now, with each vehicle's model as measured."""
        x0 = self.state.telemetry.system_state()
        model = self.state.energy.corrected(self.problem.model)
        return replace(self.problem, model=model).with_state(x0, self.state.sites.left())

    async def first_plan(self) -> Plan:
        """Plan from the vehicles as they stand, start the mission clock and adopt the plan."""
        state = self.state
        state.plans.status = f"planning the mission ({self.first_budget_s:g} s)"
        for v in state.fleet.uavs:
            if not state.telemetry.airborne(v.id):
                state.telemetry.settle(
                    v.id
                )  # on the start pad (a depot, when a UGV stands there too)
        problem = self._problem_now()
        res = await self._solve(StepRequest(problem, self.solvers, self.first_budget_s))
        self.last = res
        state.counters.replans += 1
        if res.plan is None:
            raise PlanningError(f"no first plan: {res.error}")
        state.telemetry.clock.start(state.telemetry.latest)
        missions = plan_to_missions(res.plan, state.fleet, state.frame, world=state.world)
        self._adopt(res.plan, 0.0, missions, frozenset(missions))
        state.events.event(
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
        self.state.counters.adopted += 1
        if self.on_adopt is not None:
            self.on_adopt(self.version, t0, plan)
        self.state.publisher.plan(plan.dumps())
        for vid in changed:
            self.state.publisher.mission(vid, missions[vid].to_json())
        self.state.plans.adopt(ActivePlan(plan, t0, missions, self.version, changed))
        end = (t0 + plan.mission_time_s) / 60
        self.state.plans.status = f"plan v{self.version} adopted, ends at {end:.1f} min"

    async def run(self) -> None:
        """Replan every step until cancelled (the runner stops it when the mission is done)."""
        state, step = self.state, 1
        next_t = self.step_s
        while True:

            def due(t: float = next_t) -> bool:
                return state.telemetry.now() >= t or state.plans.replan_requested

            await state.waiter.until(due)
            state.plans.take_request()
            if state.telemetry.lost:
                state.plans.status = (
                    f"replan deferred: link lost ({', '.join(sorted(state.telemetry.lost))})"
                )
                state.events.event("replan", step=step, adopted=False, reason=state.plans.status)
                next_t = state.telemetry.now() + self.step_s
                continue
            await self._outside_landings()
            await self._step(step)
            step += 1
            next_t = state.telemetry.now() + self.step_s

    async def _outside_landings(self) -> None:
        """Ground rules: plan only once no UAV is inside its landing window.

        A state carries no memory of a landing under way (the UAV stands on its pad, but
        does not charge for `landing_time_s`), so a plan from it would count on a charge
        that has not started (Algorithm 2 offline ends its steps the same way).
        """
        state = self.state
        with contextlib.suppress(TimeoutError):
            await state.waiter.until(
                lambda: not state.pads.landing_under_way(), state.fleet.rules.landing_time_s
            )

    async def _step(self, step: int) -> None:
        state = self.state
        active = state.plans.active
        if active is None or state.sites.done:
            return
        t_k = state.telemetry.now()
        problem = self._problem_now()
        state.plans.status = f"step {step}: planning {len(problem.sites)} sites"
        state.waiter.poke()
        stale = state.plans.stale or stale_hosts(state, active.plan, t_k - active.t0)
        if stale is not None:
            log.warning("step %d: the incumbent is stale (%s); any plan that fits replaces it",
                        step, stale)  # fmt: skip
        incumbent = None if stale is not None else active.plan
        req = StepRequest(problem, self.solvers, self.step_budget_s, incumbent, t_k - active.t0)
        res = await self._solve(req)
        self.last = res
        state.counters.replans += 1
        if res.plan is None:
            log.debug(
                "step %d: no plan from %s, sites %s",
                step,
                problem.start,
                [s.id for s in problem.sites],
            )
        verdict = self._decide(res, active, t_k, keep_if_better=stale is None)
        if verdict is not None:
            state.plans.status = f"step {step}: kept the incumbent ({verdict})"
            state.events.event(
                "replan",
                step=step,
                adopted=False,
                reason=verdict,
                compute_s=round(res.compute_s, 2),
            )
            return
        state.events.event(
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
        state = self.state
        if res.plan is None:
            return f"no plan: {res.error}"
        inc_end = active.t0 + active.plan.mission_time_s
        if res.shifted_s is not None:
            inc_end = t_k + res.shifted_s
        if keep_if_better and t_k + res.plan.mission_time_s > inc_end - IMPROVEMENT_S:
            return "no better plan"
        why = busy(state)
        if why is not None:
            return why
        lag = max(0.0, state.telemetry.now() - t_k)
        fits = fit(state, res.plan, lag)
        bad = [f.reason for f in fits.values() if not f.ok]
        if bad:
            return "does not fit: " + "; ".join(bad)
        new = choose_missions(state, res.plan, fits, lag)
        missed = missed_rendezvous(fits, new, lag)
        if missed is not None:
            return "does not fit: " + missed
        old = plan_to_missions(
            active.plan,
            state.fleet,
            state.frame,
            from_t=min(state.telemetry.now() - active.t0, active.plan.mission_time_s),
            world=state.world,
        )
        changed = frozenset(missions_changed(old, new))
        self._adopt(res.plan, t_k, new, changed)
        return None
