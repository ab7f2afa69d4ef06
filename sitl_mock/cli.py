"""`sitl-mock`: serve every vehicle of a fleet file as a MAVLink endpoint until interrupted."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
import sys
from collections.abc import Sequence

from sitl_mock.faults import BatteryDrop, Failsafe, FaultConfig
from sitl_mock.server import MockFleet
from sitl_mock.transport import TransportError
from vehicle_models.fleet import FleetConfigError, load_fleet

__all__ = ["build_parser", "main"]

EXIT_CONFIG = 2

DESCRIPTION = """\
Built-in MAVLink vehicles that fly, drive, drain and charge by the paper's power curves.
Each vehicle of the fleet file is served on its `connection` (default: a TCP server on
tcp:127.0.0.1:5760 + 10 i, like ArduPilot SITL's SERIAL0), with system id 1, 2, 3, ...
in fleet order (or its `system_id`). UAVs behave as ArduCopter, UGVs as ArduRover.
A connection string is written from the ground station's side, as gcs-bridge reads it
(mavutil/MAVProxy prefixes, but udp: is udpout); the mock takes the other end, so one
fleet file serves both:
  tcp:HOST:PORT     the GCS connects there      -> the vehicle serves TCP there
  udpin:HOST:PORT   the GCS listens there       -> the vehicle sends there (SITL's --out)
  udpout:HOST:PORT  the GCS sends there         -> the vehicle listens there and replies
  udp:HOST:PORT     same as udpout                 to the last sender
Port 0 picks a free port where the vehicle listens. Only loopback hosts are served.
The lines printed at start give each vehicle's connection string for the GCS.
Stop with Ctrl-C (SIGINT) or SIGTERM. A bad fleet file prints one line and exits 2.
"""


def _probability(text: str) -> float:
    value = float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"{text}: must be a probability in [0, 1]")
    return value


def _battery_drop(text: str) -> tuple[str, BatteryDrop]:
    try:
        vehicle, at, fraction = text.split(":")
        return vehicle, BatteryDrop(float(at), float(fraction))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text}: expected VEHICLE:T_S:FRACTION ({exc})") from exc


def _failsafe(text: str) -> tuple[str, Failsafe]:
    try:
        vehicle, at, mode, *reason = text.split(":")
        if len(reason) > 1:
            raise ValueError("too many fields")
        return vehicle, Failsafe(float(at), mode.upper(), *reason)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(
            f"{text}: expected VEHICLE:T_S:MODE[:REASON] ({exc})"
        ) from exc


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sitl-mock",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--fleet", required=True, help="fleet YAML file (e.g. configs/fleet.yaml)")
    p.add_argument(
        "--speedup",
        type=float,
        default=None,
        help="run the world N times faster than real time; every timestamp on the wire "
        "(time_boot_ms, SYSTEM_TIME) is simulated time (default: the fleet's mock.speedup)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of every fault decision (default 0)")
    p.add_argument(
        "--base-port",
        type=int,
        default=None,
        help="TCP port of vehicle 0 for vehicles without an explicit connection "
        "(vehicle i gets BASE + 10 i; 0 picks free ports; default 5760)",
    )
    p.add_argument(
        "--rate-hz",
        type=float,
        default=None,
        help="rate of every telemetry stream in Hz (default: SITL's, 1-4 Hz per stream)",
    )
    p.add_argument("--tick-hz", type=float, default=50.0, help="clock ticks per wall second")
    faults = p.add_argument_group("fault knobs (seeded, reproducible)")
    faults.add_argument(
        "--loss", type=_probability, default=0.0, help="packet loss in both directions"
    )
    faults.add_argument("--loss-in", type=_probability, default=None, help="loss of received")
    faults.add_argument("--loss-out", type=_probability, default=None, help="loss of sent")
    faults.add_argument(
        "--latency-ms", type=float, default=0.0, help="added one-way latency (wall clock)"
    )
    faults.add_argument(
        "--link-cut",
        nargs=2,
        type=float,
        metavar=("T0", "T1"),
        default=None,
        help="drop all traffic for simulated T0 <= t < T1 seconds",
    )
    faults.add_argument(
        "--reject-uploads",
        type=_probability,
        default=0.0,
        metavar="P",
        help="refuse a mission upload (MISSION_COUNT) with probability P",
    )
    faults.add_argument(
        "--battery-drop",
        type=_battery_drop,
        action="append",
        default=[],
        metavar="VEHICLE:T_S:FRACTION",
        help="at simulated T_S the vehicle's battery loses FRACTION of its capacity (repeatable)",
    )
    faults.add_argument(
        "--ekf-ready",
        type=float,
        default=0.0,
        metavar="T_S",
        help="no position estimate (and arming refused, 'Arm: Need Position Estimate') before "
        "simulated T_S, as ArduPilot just after boot (default 0)",
    )
    faults.add_argument(
        "--failsafe",
        type=_failsafe,
        action="append",
        default=[],
        metavar="VEHICLE:T_S:MODE[:REASON]",
        help="at simulated T_S a failsafe switches the vehicle to MODE (RTL, LAND...) and says "
        "'REASON Failsafe' (default REASON: GCS) (repeatable)",
    )
    p.add_argument("--log-level", default="WARNING", help="logging level (default WARNING)")
    return p


def _faults(args: argparse.Namespace, vehicle_ids: list[str]) -> dict[str, FaultConfig]:
    out = {}
    for vid in vehicle_ids:
        drops = tuple(d for name, d in args.battery_drop if name == vid)
        failsafes = tuple(f for name, f in args.failsafe if name == vid)
        out[vid] = FaultConfig(
            loss_in=args.loss if args.loss_in is None else args.loss_in,
            loss_out=args.loss if args.loss_out is None else args.loss_out,
            latency_s=args.latency_ms / 1000.0,
            link_cut=tuple(args.link_cut) if args.link_cut else None,
            reject_upload=args.reject_uploads,
            battery_drops=drops,
            ekf_ready_s=args.ekf_ready,
            failsafes=failsafes,
        )
    return out


async def _serve(fleet: MockFleet) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    async with fleet:
        for v in fleet.config.vehicles:
            kind = "ArduCopter" if v.type == "uav" else "ArduRover"
            where = fleet.connection(v.id)
            print(
                f"sitl-mock: {v.id} sysid {fleet.system_id(v.id)} ({kind}) on {where}", flush=True
            )
        print(
            f"sitl-mock: serving {len(fleet.endpoints)} vehicles, speedup {fleet.speedup:g}",
            flush=True,
        )
        await stop.wait()
    print("sitl-mock: stopped", flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s %(name)s: %(message)s")
    try:
        config = load_fleet(args.fleet)
        ids = {v.id for v in config.vehicles}
        for flag, given in (("--battery-drop", args.battery_drop), ("--failsafe", args.failsafe)):
            unknown = {name for name, _ in given} - ids
            if unknown:
                raise FleetConfigError(f"{flag}: unknown vehicle {sorted(unknown)[0]!r}")
        fleet = MockFleet(
            config,
            speedup=args.speedup,
            seed=args.seed,
            faults=_faults(args, [v.id for v in config.vehicles]),
            base_port=args.base_port,
            rate_hz=args.rate_hz,
            tick_hz=args.tick_hz,
        )
        asyncio.run(_serve(fleet))
    except (FleetConfigError, TransportError, ValueError) as exc:
        print(f"sitl-mock: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except KeyboardInterrupt:
        with contextlib.suppress(Exception):
            print("sitl-mock: stopped", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
