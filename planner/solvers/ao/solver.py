"""AO as a solver of Algorithm 1: rounds of per-UAV problems in a process pool."""

from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing
import os
import time
from dataclasses import dataclass

from planner.continuous.implementation import Simulation, simulate
from planner.continuous.verify import VerificationReport
from planner.model.errors import VerificationFailed
from planner.model.plan import Plan
from planner.model.problem import PlanningProblem
from planner.solvers.ao.assemble import assemble
from planner.solvers.ao.data import AoNeedsIncumbent, AoRoute, AoTask
from planner.solvers.ao.search import solve_task
from planner.solvers.ao.tasks import ao_tasks
from planner.solvers.api import Budget, SolverResult, verified

__all__ = ["AoSolver"]


@dataclass
class AoSolver:
    """Agent-level optimisation of an incumbent plan, one Z3 problem per UAV, in parallel."""

    name: str = "ao"
    workers: int | None = None
    align_depot_charging: bool = True
    reserve_s: float = 1.5  # kept back from the budget to build and verify candidates
    min_round_s: float = 2.0  # a round builds the models (~2 s on arl-corridor) and solves

    def solve(
        self, problem: PlanningProblem, budget: Budget, incumbent: Plan | None = None
    ) -> SolverResult:
        if incumbent is None:
            raise AoNeedsIncumbent("AO needs an incumbent")
        best, report = incumbent, verified(incumbent, problem)
        info: dict[str, object] = {"rounds": 0, "objective_in_s": incumbent.mission_time_s}
        history: list[dict[str, object]] = []
        rejected: list[str] = []
        rounds = 0
        while budget.remaining() > self.reserve_s + self.min_round_s:
            sim = simulate(best, problem.model)
            tasks = {
                t.uav: t
                for t in ao_tasks(problem, best, align_depot_charging=self.align_depot_charging)
            }
            routes = self._run(list(tasks.values()), budget.remaining() - self.reserve_s)
            history.append(
                {
                    u: {"finish_s": r.finish_s, "bound_s": r.bound_s, "checks": r.checks}
                    for u, r in routes.items()
                }
            )
            found = self._best_candidate(problem, best, sim, tasks, routes, rejected)
            rounds += 1
            if found is None:
                break
            best, report = found
        info.update(rounds=rounds, routes=history, rejected=rejected)
        info["objective_out_s"] = best.mission_time_s
        return SolverResult(best, report, info)

    def _run(
        self, tasks: list[AoTask], seconds: float, workers: int | None = None
    ) -> dict[str, AoRoute]:
        t0 = time.monotonic()
        if seconds <= 0.2 or not tasks:
            return {}
        if workers is None:
            workers = self.workers if self.workers is not None else min(len(tasks), _cpus())
        out: dict[str, AoRoute] = {}
        if workers <= 1 or len(tasks) == 1:
            deadline = time.monotonic() + seconds
            for t in tasks:
                left = (deadline - time.monotonic()) / max(1, len(tasks) - len(out))
                r = solve_task(t, left)
                if r is not None:
                    out[t.uav] = r
            return out
        try:
            return self._pool(tasks, seconds, workers)
        except (cf.process.BrokenProcessPool, OSError, RuntimeError):
            # No worker processes here (a daemon, a restricted sandbox): solve in turn.
            return self._run(tasks, seconds - (time.monotonic() - t0), workers=1)

    def _pool(self, tasks: list[AoTask], seconds: float, workers: int) -> dict[str, AoRoute]:
        # Workers get plain data and build their own Z3 model. "fork" starts them without
        # re-importing the caller's main module; nothing of the parent's Z3 state is used.
        methods = multiprocessing.get_all_start_methods()
        ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
        out: dict[str, AoRoute] = {}
        with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            rounds = math.ceil(len(tasks) / workers)
            per = max(0.2, seconds / rounds - 0.3)
            futures = {pool.submit(_solve_entry, t, per): t.uav for t in tasks}
            for fut in cf.as_completed(futures, timeout=seconds + 30.0):
                r = fut.result()
                if r is not None:
                    out[futures[fut]] = r
        return out

    def _best_candidate(
        self,
        problem: PlanningProblem,
        inc: Plan,
        sim: Simulation,
        tasks: dict[str, AoTask],
        routes: dict[str, AoRoute],
        rejected: list[str],
    ) -> tuple[Plan, VerificationReport] | None:
        """The best verified plan among all improved UAVs together and each alone."""
        subsets = [dict(routes)] if len(routes) > 1 else []
        subsets += [{u: r} for u, r in routes.items()]
        plans: list[Plan] = []
        for sub in subsets:
            plan = assemble(problem, inc, sim, tasks, sub)
            if plan is not None:
                plans.append(plan)
        failures = []
        for plan in sorted(plans, key=lambda p: p.mission_time_s):
            try:
                return plan, verified(plan, problem)
            except VerificationFailed as exc:
                failures.append(str(exc))
        rejected.extend(failures)
        return None


def _cpus() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1)


def _solve_entry(task: AoTask, seconds: float) -> AoRoute | None:
    return solve_task(task, seconds)
