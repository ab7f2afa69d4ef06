"""`gcs-bridge sitl`: run one ArduPilot SITL per fleet vehicle until Ctrl-C.

    gcs-bridge sitl --fleet configs/fleet-ardupilot-sitl.yaml [--ardupilot DIR]
                    [--speedup N] [--frame quad|paper] [--workdir DIR]

Prints one line per vehicle once every instance is ready to arm
(`sitl: uav1 sysid 1 ArduCopter on tcp:127.0.0.1:5760 (home 39.6206916,-76.6882373)`),
then keeps them running until SIGINT or SIGTERM. Exit codes: 0 stopped on
request, 1 an instance did not come up (or died while running: the others are
stopped too), 2 bad input (one line), 130 interrupted before the instances
were ready.
"""

from __future__ import annotations

import argparse
import asyncio
import signal
import sys
from pathlib import Path
from typing import Any

from gcs_bridge.sitl.errors import ArdupilotNotFound, SitlConfigError, SitlInstanceError
from gcs_bridge.sitl.harness import SitlFleet, SitlInstance
from gcs_bridge.sitl.locate import HOW_TO_POINT, find_ardupilot
from vehicle_models.fleet import FleetConfigError, load_fleet

__all__ = ["add_subcommand", "run"]

EXIT_OK, EXIT_FAILED, EXIT_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130
PREFIX = "gcs-bridge sitl"


def add_subcommand(subparsers: argparse._SubParsersAction[Any]) -> None:
    """Register `sitl` on the `gcs-bridge` command's subparsers."""
    p = subparsers.add_parser("sitl", help="run one ArduPilot SITL per fleet vehicle until Ctrl-C")
    p.add_argument("--fleet", type=Path, required=True, help="fleet file (YAML)")
    p.add_argument(
        "--ardupilot",
        type=Path,
        default=None,
        help="SITL folder (bin/, params/); default $GCS_BRIDGE_ARDUPILOT, "
        "else ../shared/ardupilot-sitl beside the checkout",
    )
    p.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per wall second")
    p.add_argument("--frame", choices=("quad", "paper"), default="quad", help="UAV frame model")
    p.add_argument("--workdir", type=Path, default=None, help="keep each instance's folder here")
    p.add_argument(
        "--ready-timeout",
        type=float,
        default=120.0,
        help="seconds to wait for every instance to be ready to arm",
    )


def run(args: argparse.Namespace) -> int:
    """The `sitl` command; returns its exit code."""
    try:
        sitl = _build(args)
    except ArdupilotNotFound as exc:
        return _fail(f"{exc}; {HOW_TO_POINT}", EXIT_INPUT)
    except (FleetConfigError, SitlConfigError) as exc:
        return _fail(str(exc), EXIT_INPUT)
    try:
        return asyncio.run(_serve(sitl))
    except KeyboardInterrupt:  # Ctrl-C before _serve installed its handlers
        return EXIT_INTERRUPTED


def _build(args: argparse.Namespace) -> SitlFleet:
    fleet = load_fleet(args.fleet)
    ardupilot = find_ardupilot(args.ardupilot)
    if ardupilot is None:
        raise ArdupilotNotFound("ArduPilot SITL not found")
    if not args.speedup > 0:
        raise SitlConfigError("--speedup: must be > 0")
    if not args.ready_timeout > 0:
        raise SitlConfigError("--ready-timeout: must be > 0")
    return SitlFleet(
        fleet,
        ardupilot,
        speedup=args.speedup,
        workdir=args.workdir,
        frame=args.frame,
        ready_timeout_s=args.ready_timeout,
    )


async def _serve(sitl: SitlFleet) -> int:
    """Start, announce, and hold the instances until a signal cancels this task."""
    task = asyncio.current_task()
    if task is None:
        raise RuntimeError("_serve must run as a task")
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, task.cancel)
    ready = False
    try:
        async with sitl:
            ready = True
            for inst in sitl.instances:
                print(ready_line(inst), flush=True)
            where = f"logs in {sitl.base_dir}" + ("" if sitl.keeps_logs else " (removed on exit)")
            print(f"sitl: ready at speedup {sitl.speedup:g}; {where}; Ctrl-C stops", flush=True)
            await sitl.watch()  # returns only by SitlExited; a signal cancels it
    except asyncio.CancelledError:
        task.uncancel()  # our own signal handler asked to stop: an outcome, not an error
    except SitlInstanceError as exc:  # did not come up, or died while running
        return _fail(str(exc), EXIT_FAILED)
    except OSError as exc:
        return _fail(f"cannot start SITL: {exc}", EXIT_FAILED)
    return EXIT_OK if ready else EXIT_INTERRUPTED


def ready_line(inst: SitlInstance) -> str:
    spec = inst.spec
    lat, lon, _ = spec.home
    return (
        f"sitl: {spec.vehicle_id} sysid {spec.system_id} {spec.autopilot} on "
        f"{spec.connection} (home {lat:.7f},{lon:.7f})"
    )


def _fail(message: str, code: int) -> int:
    print(f"{PREFIX}: {message}", file=sys.stderr, flush=True)
    return code
