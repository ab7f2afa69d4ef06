"""Algorithm 2 (Shrinking Horizon Execution), offline in the continuous model.

Each step of `step_s` seconds: plan from the current state for the task sites
still unvisited with the solver chain (Algorithm 1), keep the better of the
new plan and the incumbent shifted by one step (recursive feasibility:
Theorem 3 keeps the shifted incumbent feasible), execute one step of it in
the continuous model, and drop the sites that step visited. The executed
pieces, joined, are the executed implementation.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

from planner.anytime.iterative import SolverNeeds, iterative_plan
from planner.continuous.implementation import Simulation, simulate
from planner.model.errors import PlanningError
from planner.model.plan import Breakpoint, Mode, Plan, SolverRecord, VehiclePlan
from planner.model.problem import PlanningProblem
from planner.model.transition import SystemState
from planner.solvers.api import Budget, Solver, verified

__all__ = ["ExecutionResult", "StepRecord", "shift_plan", "shrinking_horizon", "state_after"]


@dataclass(frozen=True)
class StepRecord:
    step: int
    t_s: float  # mission time at the start of the step
    sites_left: int
    incumbent_s: float | None  # remaining objective of the shifted incumbent
    planned_s: float | None  # remaining objective of the new plan
    chosen_s: float  # remaining objective of the plan executed
    delta_f: float | None  # (f_first - f_last) / f_first over the chain of this step
    solvers: tuple[SolverRecord, ...]
    compute_s: float


@dataclass(frozen=True)
class ExecutionResult:
    executed: Plan
    steps: tuple[StepRecord, ...]


def state_after(sim: Simulation, plan: Plan, t: float) -> SystemState:
    """zeta(t) as a start state for replanning (time re-based to 0)."""
    state = sim.state_at(min(t, plan.mission_time_s))
    return SystemState(tuple(replace(v) for v in state.vehicles), 0.0)


def _cut(vp: VehiclePlan, sim: Simulation, t: float) -> list[Breakpoint]:
    """The part of a timeline from t on, re-based so that t becomes 0."""
    tl = vp.timeline
    x, y = sim.position_at(vp.id, t)
    if t >= tl[-1].t:
        last = tl[-2] if len(tl) > 1 else tl[-1]
        # Ended: the vehicle rests where it ended (a UAV on its depot or UGV).
        if vp.type == "ugv":
            return [Breakpoint(0.0, x, y, "wait")]
        host = last.host if last.mode == "dock" else sim.host_at(vp.id, tl[-1].t)
        if host is None:
            return [Breakpoint(0.0, x, y, "landed")]
        return [Breakpoint(0.0, x, y, "dock", host=host)]
    seg = sim.segment_at(vp.id, t)
    mode = seg.mode if seg is not None else tl[0].mode
    host = seg.host if seg is not None else None
    out = [Breakpoint(0.0, x, y, mode, host=host)]
    out += [replace(bp, t=bp.t - t, energy_j=None) for bp in tl if bp.t > t + 1e-6]
    return out


def shift_plan(plan: Plan, problem: PlanningProblem, t: float, sites_left: Sequence[str]) -> Plan:
    """The incumbent shifted by t: zeta(gamma) <- zeta(gamma + t), for the sites left.

    Every vehicle keeps its own end; one that had already ended rests where it
    ended (a UAV on its pad or UGV) and ends again at once.
    """
    sim = simulate(plan, problem.model)
    out = []
    for vp in plan.vehicles:
        pts = _cut(vp, sim, t)
        if pts[-1].mode != "end":
            rest = pts[-1]
            pts = [*pts, replace(rest, t=rest.t + 1e-3, mode="end")]
        energy = sim.energy_at(vp.id, min(t, plan.mission_time_s))
        out.append(VehiclePlan(vp.id, vp.type, energy, tuple(pts)))
    keep = set(sites_left)
    shifted = replace(
        plan,
        vehicles=tuple(out),
        task_sites=tuple(s for s in plan.task_sites if s.id in keep),
        mission_time_s=max(v.end_time for v in out),
        coverage_time_s=None,
        solvers=(),
        compute_total_s=0.0,
    )
    cov = simulate(shifted, problem.model).coverage_time_s
    return replace(shifted, coverage_time_s=cov)


def _piece(plan: Plan, upto: float, offset: float) -> dict[str, list[Breakpoint]]:
    """Breakpoints of [0, upto) of every timeline, moved to start at offset.

    A vehicle that ends inside the piece rests from then on (a UAV on its pad
    or UGV, a UGV waiting), so the joined record keeps its timing. Beliefs
    belong to the plan they came from and are dropped.
    """
    out: dict[str, list[Breakpoint]] = {}
    for vp in plan.vehicles:
        pts = []
        for bp in vp.timeline:
            if bp.t >= upto - 1e-9:
                break
            moved = replace(bp, t=bp.t + offset, energy_j=None)
            if bp.mode == "end":
                rest: Mode = "wait" if vp.type == "ugv" else ("dock" if bp.host else "landed")
                moved = replace(moved, mode=rest)
            pts.append(moved)
        out[vp.id] = pts
    return out


def shrinking_horizon(
    problem: PlanningProblem,
    solvers: Sequence[Solver],
    *,
    step_s: float,
    budget_s: float,
    max_steps: int = 200,
    on_step: Callable[[StepRecord], None] | None = None,
) -> ExecutionResult:
    """Run Algorithm 2 to the end of the mission in the continuous model."""
    current = problem
    incumbent: Plan | None = None
    pieces: list[dict[str, list[Breakpoint]]] = []
    records: list[StepRecord] = []
    offset = 0.0
    visited: set[str] = set()
    all_sites = problem.sites
    needs = SolverNeeds()  # what each solver took to return, carried from step to step
    cut = step_s  # how far the last step executed
    for k in range(max_steps):
        left = tuple(s for s in all_sites if s.id not in visited)
        current = current.with_state(current.start, left)
        shifted = shift_plan(incumbent, current, cut, [s.id for s in left]) if incumbent else None
        if shifted is not None:
            try:
                verified(shifted, current)
            except PlanningError:
                shifted = None
        new = None
        records_k: tuple[SolverRecord, ...] = ()
        compute = 0.0
        try:
            result = iterative_plan(
                current, solvers, Budget.seconds(budget_s), incumbent=shifted, needs=needs
            )
            new, records_k, compute = result.plan, result.records, result.compute_s
        except PlanningError:
            if shifted is None:
                raise
        choices = [p for p in (new, shifted) if p is not None]
        chosen = min(choices, key=lambda p: p.mission_time_s)
        objectives = [r.objective_s for r in records_k if r.objective_s is not None]
        delta = (objectives[0] - min(objectives)) / objectives[0] if objectives else None
        rec = StepRecord(
            step=k,
            t_s=offset,
            sites_left=len(left),
            incumbent_s=None if shifted is None else shifted.mission_time_s,
            planned_s=None if new is None else new.mission_time_s,
            chosen_s=chosen.mission_time_s,
            delta_f=delta,
            solvers=records_k,
            compute_s=compute,
        )
        records.append(rec)
        if on_step is not None:
            on_step(rec)
        sim = simulate(chosen, problem.model)
        if chosen.mission_time_s <= step_s:
            pieces.append(_piece(chosen, chosen.mission_time_s + 1.0, offset))
            visited |= set(sim.visit_times)
            offset += chosen.mission_time_s
            break
        cut = _outside_windows(sim, step_s)
        pieces.append(_piece(chosen, cut, offset))
        visited |= {s for s, t in sim.visit_times.items() if t <= cut}
        current = current.with_state(state_after(sim, chosen, cut))
        incumbent = chosen
        offset += cut
    else:
        raise PlanningError(f"the mission did not finish within {max_steps} steps")
    executed = _join(problem, pieces, offset)
    return ExecutionResult(executed, tuple(records))


def _outside_windows(sim: Simulation, t: float) -> float:
    """The first time from t on at which no UAV is inside a landing or take-off window.

    A state x carries no memory of a window under way, so a step that ended inside
    one would let the next plan charge a UAV that is still landing (or take off one
    that already is): the step runs on to the window's end (at most a few windows).
    """
    for _ in range(10):
        inside = [
            hi
            for vid in sim.uav_specs
            for ph in sim.ground_phases(vid)
            for lo, hi in ph.windows
            if lo + 1e-9 < t < hi - 1e-9
        ]
        if not inside:
            return t
        t = max(inside)
    return t


def _join(
    problem: PlanningProblem, pieces: list[dict[str, list[Breakpoint]]], t_end: float
) -> Plan:
    vehicles = []
    for v in problem.agents:
        pts: list[Breakpoint] = []
        for piece in pieces:
            for bp in piece.get(v.id, []):
                if pts and bp.t <= pts[-1].t + 1e-9:
                    pts[-1] = bp if bp.mode != "end" else pts[-1]
                    continue
                if bp.mode == "end":
                    continue
                pts.append(bp)
        last = pts[-1]
        pts.append(replace(last, t=max(t_end, last.t + 1e-3), mode="end", site=None, energy_j=None))
        vehicles.append(VehiclePlan(v.id, v.type, problem.start.vehicle(v.id).energy_j, tuple(pts)))
    plan = Plan(
        scenario=problem.world.scenario,
        origin_lat=problem.world.origin_lat,
        origin_lon=problem.world.origin_lon,
        task_sites=problem.sites,
        vehicles=tuple(vehicles),
        mission_time_s=max(v.end_time for v in vehicles),
        coverage_time_s=None,
    )
    sim = simulate(plan, problem.model)
    return replace(plan, coverage_time_s=sim.coverage_time_s)
