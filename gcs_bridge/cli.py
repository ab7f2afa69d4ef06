"""The `gcs-bridge` command line.

    gcs-bridge plan --fleet configs/fleet.yaml --solvers tdo --budget 60 --out plan.json
                    [--plot plan.png]
    gcs-bridge simulate --fleet configs/fleet.yaml --out executed.json
    gcs-bridge --fleet configs/fleet.yaml [--speedup N] [--record DIR] [--mqtt URL] [--quiet]
               [--mock-loss P] [--mock-latency-ms MS] [--budget S]

The bare command flies the mission live over MAVLink (`gcs_bridge.runner`),
starting the built-in `sitl-mock` when the fleet file's vehicles are the mock.

Exit codes: 0 done, 2 bad input (fleet file, arguments), 3 infeasible,
4 out of compute time, 5 no plan passed the continuous-model check; the live
bridge: 0 mission complete, 1 unrecoverable error, 130 interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path

from rich.console import Console
from rich.table import Table

from gcs_bridge.sitl import cli as sitl_cli
from planner.anytime.iterative import IterativeResult, iterative_plan
from planner.continuous.verify import VerificationReport, verify
from planner.discrete.system import build_sampled_system
from planner.model.errors import InfeasibleError, PlanningError, SolverTimeout, VerificationFailed
from planner.model.plan import Plan
from planner.model.problem import PlanningProblem
from planner.solvers.api import Budget
from planner.solvers.registry import UnknownSolver, make_solvers
from vehicle_models.fleet import FleetConfig, FleetConfigError, load_fleet

__all__ = ["main"]

EXIT_OK, EXIT_INPUT, EXIT_INFEASIBLE, EXIT_TIMEOUT, EXIT_UNVERIFIED = 0, 2, 3, 4, 5

log = logging.getLogger("gcs_bridge")


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="gcs-bridge",
        description="Plan and command cooperative UAV/UGV teams over MAVLink.",
    )
    ap.add_argument("--fleet", type=Path, help="fleet file (YAML); see configs/fleet.yaml")
    ap.add_argument("--record", type=Path, help="records folder (default: records/<timestamp>)")
    ap.add_argument(
        "--budget", type=float, help="compute budget in seconds (default: the fleet file's)"
    )
    ap.add_argument("--quiet", action="store_true", help="logs only (no live table)")
    ap.add_argument(
        "--speedup",
        type=float,
        help="vehicle time per wall second of the mock the bridge starts "
        "(default: the fleet file's mock.speedup, else 20)",
    )
    ap.add_argument("--mqtt", help="publish to this broker, e.g. mqtt://127.0.0.1:1883")
    ap.add_argument(
        "--mock-loss", type=float, default=0.0, help="packet loss of the started mock (0..1)"
    )
    ap.add_argument(
        "--mock-latency-ms", type=float, default=0.0, help="one-way latency of the started mock"
    )
    sub = ap.add_subparsers(dest="command")
    plan = sub.add_parser("plan", help="compute a verified plan file (uavugv-plan/1)")
    plan.add_argument("--fleet", type=Path, required=True, help="fleet file (YAML)")
    plan.add_argument(
        "--solvers", default=None, help="comma-separated solver chain (default: the fleet file's)"
    )
    plan.add_argument("--budget", type=float, default=None, help="total compute budget, seconds")
    plan.add_argument("--out", type=Path, required=True, help="plan file to write (JSON)")
    plan.add_argument("--plot", type=Path, default=None, help="also draw the plan to this PNG")
    plan.add_argument("--quiet", action="store_true", help="print only errors")
    sim = sub.add_parser(
        "simulate",
        help="shrinking-horizon execution (Algorithm 2) in the continuous model",
    )
    sim.add_argument("--fleet", type=Path, required=True, help="fleet file (YAML)")
    sim.add_argument("--solvers", default=None, help="comma-separated solver chain per step")
    sim.add_argument("--budget", type=float, default=None, help="compute budget per step, seconds")
    sim.add_argument(
        "--step", type=float, default=None, help="execution step, seconds (gamma_step)"
    )
    sim.add_argument("--out", type=Path, required=True, help="executed implementation (JSON)")
    sim.add_argument("--plot", type=Path, default=None, help="also draw it to this PNG")
    sim.add_argument("--quiet", action="store_true", help="print only errors")
    sitl_cli.add_subcommand(sub)
    return ap


def _load(path: Path | None, console: Console) -> FleetConfig | None:
    if path is None:
        console.print("gcs-bridge: --fleet FILE is required", style="red", highlight=False)
        return None
    try:
        return load_fleet(path)
    except FleetConfigError as exc:
        console.print(f"gcs-bridge: {exc}", style="red", highlight=False, soft_wrap=True)
        return None


def _run_plan(
    fleet: FleetConfig,
    solvers: Sequence[str],
    budget_s: float,
    out: Path,
    plot: Path | None,
    console: Console,
    quiet: bool,
) -> int:
    try:
        chain = make_solvers(solvers)
    except UnknownSolver as exc:
        console.print(f"gcs-bridge: --solvers: {exc}", style="red", highlight=False)
        return EXIT_INPUT
    problem = PlanningProblem.from_fleet(fleet)
    if not quiet:
        console.print(
            f"planning [bold]{fleet.scenario}[/]: {len(problem.sites)} task sites, "
            f"{len(problem.uavs)} UAVs, {len(problem.ugvs)} UGVs, solvers {','.join(solvers)}, "
            f"budget {budget_s:g} s"
        )
    t0 = time.monotonic()
    try:
        result = iterative_plan(problem, chain, Budget.seconds(budget_s))
    except InfeasibleError as exc:
        console.print(f"gcs-bridge: infeasible: {exc}", style="red", highlight=False)
        return EXIT_INFEASIBLE
    except SolverTimeout as exc:
        console.print(f"gcs-bridge: out of time: {exc}", style="red", highlight=False)
        return EXIT_TIMEOUT
    except VerificationFailed as exc:
        console.print(f"gcs-bridge: {exc}", style="red", highlight=False)
        return EXIT_UNVERIFIED
    except PlanningError as exc:
        console.print(f"gcs-bridge: no plan: {exc}", style="red", highlight=False)
        return EXIT_TIMEOUT
    out.parent.mkdir(parents=True, exist_ok=True)
    result.plan.save(out)
    if plot is not None:
        from gcs_bridge.records.plot import plot_plan

        grid = build_sampled_system(problem).grid
        plot.parent.mkdir(parents=True, exist_ok=True)
        plot_plan(result.plan, problem.world, plot, report=result.report, grid=grid, fleet=fleet)
    if not quiet:
        _print_summary(result, fleet, console, time.monotonic() - t0)
        console.print(f"plan written to {out}" + (f", plot to {plot}" if plot else ""))
    return EXIT_OK


def _print_summary(
    result: IterativeResult, fleet: FleetConfig, console: Console, wall: float
) -> None:
    plan = result.plan
    coverage = plan.coverage_time_s
    cov = "-" if coverage is None else f"{coverage / 60:.1f} min"
    console.print(
        f"mission time {plan.mission_time_s / 60:.1f} min, coverage time {cov}, "
        f"compute time {result.compute_s:.1f} s"
    )
    solvers = Table(title="solvers", show_edge=False)
    for col in ("solver", "objective (min)", "compute (s)", "accepted"):
        solvers.add_column(col)
    for r in result.records:
        obj = "-" if r.objective_s is None else f"{r.objective_s / 60:.1f}"
        solvers.add_row(r.name, obj, f"{r.compute_s:.1f}", "yes" if r.accepted else "no")
    console.print(solvers)
    energy = Table(title="minimum energy (continuous model)", show_edge=False)
    for col in ("vehicle", "min energy (kJ)", "% of battery"):
        energy.add_column(col)
    for v in fleet.vehicles:
        e = result.report.min_energy_j.get(v.id)
        if e is not None:
            energy.add_row(v.id, f"{e / 1000:.1f}", f"{100 * e / v.battery_j:.1f}")
    console.print(energy)
    del wall


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING if args.quiet else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    if args.command == "sitl":
        return sitl_cli.run(args)
    console = Console(stderr=False)
    err = Console(stderr=True)
    fleet = _load(args.fleet, err)
    if fleet is None:
        return EXIT_INPUT
    if args.command == "plan":
        names = args.solvers.split(",") if args.solvers else list(fleet.planner.solvers)
        budget = args.budget if args.budget is not None else fleet.planner.compute_budget_s
        if budget <= 0:
            err.print("gcs-bridge: --budget: must be > 0", style="red")
            return EXIT_INPUT
        return _run_plan(
            fleet,
            [n.strip() for n in names if n.strip()],
            budget,
            args.out,
            args.plot,
            _pick(console, err),
            args.quiet,
        )
    if args.command == "simulate":
        return _run_simulate(args, fleet, console)
    return _run_live(args, fleet, console, err)


def _run_live(args: argparse.Namespace, fleet: FleetConfig, console: Console, err: Console) -> int:
    """The live bridge; one line at the end says how it ended and where the records are."""
    import asyncio
    import signal

    from gcs_bridge.runner import EXIT_INTERRUPTED, BridgeOptions, run_bridge

    problems = []
    if args.speedup is not None and not args.speedup > 0:
        problems.append("--speedup: must be > 0")
    if not 0.0 <= args.mock_loss <= 1.0:
        problems.append("--mock-loss: must be a probability in [0, 1]")
    if args.mock_latency_ms < 0:
        problems.append("--mock-latency-ms: must be >= 0")
    if args.budget is not None and not args.budget > 0:
        problems.append("--budget: must be > 0")
    if problems:
        err.print(f"gcs-bridge: {problems[0]}", style="red", highlight=False)
        return EXIT_INPUT
    record = args.record or Path("records") / datetime.now().strftime("%Y%m%d-%H%M%S")
    opts = BridgeOptions(
        fleet_path=args.fleet,
        fleet=fleet,
        record=record,
        speedup=args.speedup,
        mqtt_url=args.mqtt,
        quiet=args.quiet,
        mock_loss=args.mock_loss,
        mock_latency_ms=args.mock_latency_ms,
        budget_s=args.budget,
    )
    # --quiet: the events as log lines; otherwise the live table shows them.
    logging.getLogger("gcs_bridge").setLevel(logging.INFO if args.quiet else logging.WARNING)

    async def live() -> int:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        outcome = await run_bridge(opts, stop=stop, console=console)
        where = f"records in {outcome.record}"
        out = err if outcome.code not in (EXIT_OK, EXIT_INTERRUPTED) else console
        out.print(f"gcs-bridge: {outcome.reason}; {where}", highlight=False, soft_wrap=True)
        return outcome.code

    try:
        return asyncio.run(live())
    except KeyboardInterrupt:
        err.print("gcs-bridge: interrupted", highlight=False)
        return EXIT_INTERRUPTED


def _run_simulate(args: argparse.Namespace, fleet: FleetConfig, console: Console) -> int:
    from rich.progress import Progress

    from planner.anytime.horizon import StepRecord, shrinking_horizon

    names = args.solvers.split(",") if args.solvers else list(fleet.planner.solvers)
    try:
        chain = make_solvers([n.strip() for n in names if n.strip()])
    except UnknownSolver as exc:
        console.print(f"gcs-bridge: --solvers: {exc}", style="red", highlight=False)
        return EXIT_INPUT
    budget = args.budget if args.budget is not None else fleet.planner.compute_budget_s
    step = args.step if args.step is not None else fleet.planner.step_s
    if budget <= 0 or step <= 0:
        console.print("gcs-bridge: --budget and --step must be > 0", style="red")
        return EXIT_INPUT
    problem = PlanningProblem.from_fleet(fleet)
    rows: list[StepRecord] = []
    with Progress(console=console, disable=args.quiet, transient=True) as progress:
        task = progress.add_task("shrinking horizon", total=len(problem.sites))

        def on_step(rec: StepRecord) -> None:
            rows.append(rec)
            progress.update(
                task,
                completed=len(problem.sites) - rec.sites_left,
                description=f"step {rec.step}: {rec.sites_left} sites left, "
                f"plan {rec.chosen_s / 60:.1f} min to go",
            )

        try:
            result = shrinking_horizon(
                problem, chain, step_s=step, budget_s=budget, on_step=on_step
            )
        except PlanningError as exc:
            console.print(f"gcs-bridge: simulation stopped: {exc}", style="red", highlight=False)
            return EXIT_TIMEOUT
    report = verify_plan(result.executed, fleet, problem)
    if not report.ok:
        details = "; ".join(v.message for v in report.violations[:3])
        console.print(f"gcs-bridge: executed plan failed the check: {details}", style="red")
        return EXIT_UNVERIFIED
    args.out.parent.mkdir(parents=True, exist_ok=True)
    result.executed.save(args.out)
    if args.plot is not None:
        from gcs_bridge.records.plot import plot_plan

        plot_plan(result.executed, problem.world, args.plot, report=report, fleet=fleet)
    if not args.quiet:
        table = Table(title="shrinking-horizon steps", show_edge=False)
        for col in (
            "step",
            "t (min)",
            "sites left",
            "incumbent (min)",
            "new plan (min)",
            "delta_f",
            "compute per solver (s)",
        ):
            table.add_column(col)
        for r in rows:
            table.add_row(
                str(r.step),
                f"{r.t_s / 60:.0f}",
                str(r.sites_left),
                "-" if r.incumbent_s is None else f"{r.incumbent_s / 60:.1f}",
                "-" if r.planned_s is None else f"{r.planned_s / 60:.1f}",
                "-" if r.delta_f is None else f"{r.delta_f:.3f}",
                " ".join(f"{s.name}={s.compute_s:.1f}" for s in r.solvers),
            )
        console.print(table)
        console.print(
            f"executed mission time {result.executed.mission_time_s / 60:.1f} min; "
            f"written to {args.out}" + (f", plot {args.plot}" if args.plot else "")
        )
    return EXIT_OK


def verify_plan(plan: Plan, fleet: FleetConfig, problem: PlanningProblem) -> VerificationReport:
    return verify(plan, problem.model, problem.start)


def _pick(console: Console, err: Console) -> Console:
    """Results go to stdout; errors inside _run_plan go there too, in red."""
    del err
    return console


if __name__ == "__main__":
    sys.exit(main())
