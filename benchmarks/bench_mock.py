"""How many vehicles one sitl_mock process serves at 10 Hz telemetry, and at what CPU cost.

For N = 10, 25, 50 UAVs: start `MockFleet` in this process with every stream at
10 Hz (real time, speedup 1), connect one reader per vehicle from a separate
process (which parses the stream with its own pymavlink codec and counts the
messages), and measure this process's CPU time over a fixed wall-clock window.
Prints a table; asserts nothing.

    python benchmarks/bench_mock.py [--seconds 10] [--sizes 10 25 50]
"""

from __future__ import annotations

import argparse
import asyncio
import multiprocessing as mp
import selectors
import socket
import time
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock import MockFleet
from vehicle_models.fleet import FleetConfig, parse_fleet


def fleet_of(n: int) -> FleetConfig:
    vehicles: list[dict[str, Any]] = [
        {
            "id": f"uav{i}",
            "type": "uav",
            "start": {"x": 1000 + 50 * i, "y": 1000},
            "battery_j": 287700,
            "max_speed_mps": 16,
        }
        for i in range(n)
    ]
    return parse_fleet(
        {
            "scenario": "bench",
            "origin": {"lat": 39.5, "lon": -76.7},
            "map": {"x_max": 20000, "y_max": 20000},
            "roads": [{"id": "R", "points": [[0, 0], [20000, 0]]}],
            "vehicles": vehicles,
        }
    )


def reader(ports: list[int], seconds: float, out: Any) -> None:
    """Connect to every vehicle, parse all it sends for `seconds`, report messages per vehicle."""
    sel = selectors.DefaultSelector()
    codecs = {}
    counts = {}
    for port in ports:
        s = socket.create_connection(("127.0.0.1", port))
        s.setblocking(False)
        sel.register(s, selectors.EVENT_READ, port)
        codecs[port] = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        codecs[port].robust_parsing = True
        counts[port] = 0
    out.send("connected")
    end = time.monotonic() + seconds
    while (now := time.monotonic()) < end:
        for key, _ in sel.select(timeout=end - now):
            data = key.fileobj.recv(65536)  # type: ignore[union-attr]
            msgs = codecs[key.data].parse_buffer(data) or []
            counts[key.data] += len(msgs)
    out.send(counts)


async def measure(n: int, seconds: float) -> dict[str, float]:
    cfg = fleet_of(n)
    async with MockFleet(cfg, base_port=0, rate_hz=10.0, tick_hz=20.0) as fleet:
        ports = [fleet.address(v.id)[1] for v in cfg.vehicles]
        parent, child = mp.Pipe()
        proc = mp.Process(target=reader, args=(ports, seconds + 1.0, child))
        proc.start()
        loop = asyncio.get_running_loop()
        await loop.run_in_executor(None, parent.recv)  # "connected"
        await asyncio.sleep(0.5)  # let the streams settle before the window
        cpu0, wall0, t0 = time.process_time(), time.monotonic(), fleet.world.t
        await asyncio.sleep(seconds)  # the measurement window itself
        cpu, wall, sim = time.process_time() - cpu0, time.monotonic() - wall0, fleet.world.t - t0
        counts = await loop.run_in_executor(None, parent.recv)
        proc.join()
    per_vehicle = sum(counts.values()) / len(counts) / (seconds + 1.0)
    return {"n": n, "cpu": 100.0 * cpu / wall, "msgs": per_vehicle, "clock": sim / wall}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--sizes", type=int, nargs="+", default=[10, 25, 50])
    args = p.parse_args()
    rows = [asyncio.run(measure(n, args.seconds)) for n in args.sizes]
    print(f"{'vehicles':>8} | {'CPU % of one core':>17} | {'msgs/s per vehicle':>18} | sim/wall")
    print(f"{'-' * 8}-+-{'-' * 17}-+-{'-' * 18}-+---------")
    for r in rows:
        print(f"{r['n']:>8} | {r['cpu']:>17.1f} | {r['msgs']:>18.1f} | {r['clock']:>8.3f}")


if __name__ == "__main__":
    main()
