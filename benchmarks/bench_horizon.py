"""Direct vs proposed (the paper's Table "Direct Implementation vs Proposed").

    python benchmarks/bench_horizon.py [--fleet configs/fleet.yaml] [--seeds 5]
        [--budget 10] [--chains tdo,retime tdo,ao]

For every seeded perturbation of the start state (UAV and UGV energies, the
UGV's start moved along the road), the direct approach plans once with TDO
and flies that plan open loop; each proposed chain runs Algorithm 2 (replan
every step with Algorithm 1, keep the better of the new plan and the shifted
incumbent). Every executed plan is verified. Each step's planning should end
within its budget plus TOLERANCE_S; the table counts the steps that did not.
Prints a table, saves `benchmarks/results/horizon-<scenario>.json` and `.csv`,
and plots delta_f per step (mean and interquartile range) to
`benchmarks/results/horizon-<scenario>.png`.
"""

from __future__ import annotations

import argparse
import csv
import json
import random
import statistics
import time
from dataclasses import replace
from pathlib import Path

from rich.console import Console
from rich.table import Table

from planner.anytime.horizon import shrinking_horizon
from planner.anytime.iterative import iterative_plan
from planner.continuous.verify import verify
from planner.model.problem import PlanningModel, PlanningProblem
from planner.model.transition import SystemState
from planner.solvers.api import Budget
from planner.solvers.registry import make_solvers
from vehicle_models.fleet import load_fleet

TOLERANCE_S = 0.5  # a step's planning may end this much after its budget


def perturbed(problem: PlanningProblem, seed: int) -> PlanningProblem:
    """Energies between 90 % and 100 % of capacity, the UGV up to 1 km along its road."""
    if seed == 0:
        return problem
    rng = random.Random(seed)
    vehicles = []
    for v in problem.start.vehicles:
        cap = problem.agent(v.id).capacity_j
        energy = cap * rng.uniform(0.9, 1.0)
        x, y = v.x, v.y
        if v.type == "ugv":
            road = problem.world.roads
            path = road.path(
                (v.x, v.y), (problem.world.task_sites[0].x, problem.world.task_sites[0].y)
            )
            from shapely.geometry import LineString

            line = LineString(path)
            p = line.interpolate(min(line.length, rng.uniform(0, 1000)))
            x, y = float(p.x), float(p.y)
        vehicles.append(
            replace(v, x=x, y=y, energy_j=energy, host=v.host if v.type == "uav" else None)
        )
    return problem.with_state(SystemState(tuple(vehicles), 0.0))


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--fleet", default="configs/fleet.yaml")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--budget", type=float, default=10.0, help="compute budget per step, s")
    ap.add_argument("--chains", nargs="+", default=["tdo,retime"])
    args = ap.parse_args()
    fleet = load_fleet(args.fleet)
    base = PlanningProblem.from_fleet(fleet)
    step = fleet.planner.step_s
    rows, deltas = [], {c: [] for c in args.chains}
    for seed in range(args.seeds):
        problem = perturbed(base, seed)
        t0 = time.monotonic()
        direct = iterative_plan(problem, make_solvers(["tdo"]), Budget.seconds(args.budget))
        rows.append(
            {
                "seed": seed,
                "approach": "direct (tdo open loop)",
                "mission_min": direct.plan.mission_time_s / 60,
                "compute_per_step_s": time.monotonic() - t0,
                "max_step_s": time.monotonic() - t0,
                "steps_over": int(direct.compute_s > args.budget + TOLERANCE_S),
                "steps": 1,
                "verified": verify(direct.plan, PlanningModel.from_fleet(fleet, problem.world)).ok,
            }
        )
        for chain in args.chains:
            t0 = time.monotonic()
            res = shrinking_horizon(
                problem, make_solvers(chain.split(",")), step_s=step, budget_s=args.budget
            )
            wall = time.monotonic() - t0
            computes = [r.compute_s for r in res.steps]
            rows.append(
                {
                    "seed": seed,
                    "approach": f"proposed ({chain}, shrinking horizon)",
                    "mission_min": res.executed.mission_time_s / 60,
                    "compute_per_step_s": statistics.mean(computes) if computes else wall,
                    "max_step_s": max(computes) if computes else wall,
                    "steps_over": sum(c > args.budget + TOLERANCE_S for c in computes),
                    "steps": len(computes),
                    "verified": verify(
                        res.executed, PlanningModel.from_fleet(fleet, problem.world)
                    ).ok,
                }
            )
            deltas[chain].append([r.delta_f for r in res.steps])
    out = Path("benchmarks/results")
    out.mkdir(parents=True, exist_ok=True)
    name = f"horizon-{fleet.scenario}"
    (out / f"{name}.json").write_text(json.dumps({"rows": rows, "delta_f": deltas}, indent=1))
    with (out / f"{name}.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    table = Table(
        title=f"{fleet.scenario}: direct vs proposed, {args.seeds} seeds, "
        f"{args.budget:g} s per step"
    )
    for col in (
        "approach",
        "mission (min) mean",
        "min",
        "max",
        "compute/step (s)",
        "max step (s)",
        f"steps > budget + {TOLERANCE_S:g} s",
        "verified",
    ):
        table.add_column(col)
    for approach in dict.fromkeys(r["approach"] for r in rows):
        sel = [r for r in rows if r["approach"] == approach]
        m = [r["mission_min"] for r in sel]
        table.add_row(
            approach,
            f"{statistics.mean(m):.1f}",
            f"{min(m):.1f}",
            f"{max(m):.1f}",
            f"{statistics.mean(r['compute_per_step_s'] for r in sel):.1f}",
            f"{max(r['max_step_s'] for r in sel):.2f}",
            f"{sum(r['steps_over'] for r in sel)}/{sum(r['steps'] for r in sel)}",
            f"{sum(r['verified'] for r in sel)}/{len(sel)}",
        )
    Console().print(table)
    _plot(deltas, out / f"{name}.png")


def _plot(deltas: dict[str, list[list[float | None]]], path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for chain, runs in deltas.items():
        steps = max((len(r) for r in runs), default=0)
        mean, lo, hi = [], [], []
        for k in range(steps):
            vals = sorted(r[k] for r in runs if k < len(r) and r[k] is not None)
            if not vals:
                mean.append(float("nan"))
                lo.append(float("nan"))
                hi.append(float("nan"))
                continue
            mean.append(statistics.mean(vals))
            lo.append(vals[len(vals) // 4])
            hi.append(vals[(3 * len(vals)) // 4])
        xs = list(range(steps))
        ax.plot(xs, mean, marker="o", label=chain)
        ax.fill_between(xs, lo, hi, alpha=0.25)
    ax.set_xlabel("execution step")
    ax.set_ylabel("delta_f = (f_first - f_best) / f_first")
    ax.set_title("plan improvement per step (mean, interquartile range)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
