"""TDO on a scenario over repeated runs: compute time, mission time, horizon.

    python benchmarks/bench_tdo.py [--fleet configs/fleet.yaml] [--budget 10] [--runs 3]

Prints a table and saves it as JSON under benchmarks/results/. The machine is
noisy: compare rows of one run with each other, not with another day's.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

from planner.discrete.construction import construct_candidates
from planner.discrete.system import build_sampled_system
from planner.model.problem import PlanningProblem
from planner.solvers.api import Budget
from planner.solvers.tdo import TdoSolver
from vehicle_models.fleet import load_fleet


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--fleet", default="configs/fleet.yaml")
    ap.add_argument("--budget", type=float, nargs="+", default=[10.0])
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    fleet = load_fleet(args.fleet)
    problem = PlanningProblem.from_fleet(fleet)
    t0 = time.monotonic()
    system = build_sampled_system(problem)
    t_sys = time.monotonic() - t0
    t0 = time.monotonic()
    warm = construct_candidates(system)[0]
    t_warm = time.monotonic() - t0
    rows = []
    for budget in args.budget:
        for run in range(args.runs):
            t0 = time.monotonic()
            result = TdoSolver(seed=run).solve(problem, Budget.seconds(budget))
            rows.append(
                {
                    "budget_s": budget,
                    "run": run,
                    "compute_s": round(time.monotonic() - t0, 2),
                    "mission_min": round(result.plan.mission_time_s / 60, 1),
                    "horizon": result.info.get("horizon"),
                    "proven_optimal": result.info.get("proven_optimal"),
                    "verified": result.report.ok,
                }
            )
    table = Table(
        title=f"TDO on {fleet.scenario}: |P_a|={len(system.uav_nodes)} "
        f"|P_g|={len(system.ugv_nodes)}, "
        f"S_d built in {t_sys:.2f} s, warm start K={warm.horizon} in {t_warm:.2f} s"
    )
    for col in ("budget (s)", "run", "compute (s)", "mission (min)", "K", "proven", "verified"):
        table.add_column(col)
    for r in rows:
        table.add_row(
            *(
                str(r[k])
                for k in (
                    "budget_s",
                    "run",
                    "compute_s",
                    "mission_min",
                    "horizon",
                    "proven_optimal",
                    "verified",
                )
            )
        )
    Console().print(table)
    out = Path("benchmarks/results")
    out.mkdir(parents=True, exist_ok=True)
    (out / f"tdo-{fleet.scenario}.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
