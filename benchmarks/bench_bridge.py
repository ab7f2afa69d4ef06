"""Bridge-side cost of live telemetry, and how long a replanning step takes to reach the vehicles.

Issue 5's proof item, in two parts, each against `sitl-mock` running as a child
process (`python -m sitl_mock.cli`, as the bridge starts it), so this process
holds the bridge side alone and its CPU time is the bridge's:

1. Telemetry. For N = 10 and 30 UAVs (`--sizes`), the mock streams every
   telemetry message at 10 Hz (`--rate-hz 10`, real time). This process opens one
   `MavlinkLink` + `Vehicle` per UAV (`open_vehicle`) and consumes
   `Vehicle.telemetry()` the way the runner does, for `--seconds` of wall time.
   The links request no rates of their own (the bridge's defaults would lower
   the streams to 1-4 Hz; `--bridge-rates` asks for them instead).

   Latency is that of GLOBAL_POSITION_INT, measured on one clock
   (`time.perf_counter`) from the moment the event loop hands the TCP chunk that
   completes the message to the link's protocol (`data_received`) to (a) the
   `Telemetry` snapshot returned by `TelemetryState.update` and (b) that snapshot
   reaching the `async for` consumer. Kernel and loopback time before the event
   loop reads the socket is not included. The link offers no receive-time hook,
   so the script wraps three private members per link (see `Probe.install`); a
   reconnected link loses the hook, which the table reports as reconnects.
   One mock process ticks every vehicle in the same pass and their streams start
   together, so all N vehicles' messages arrive as one burst every 100 ms: a
   position waits behind the rest of the burst, which real, unsynchronised
   autopilots would spread out. The figures are the bursty case.

   Throughput is MAVLink messages decoded per vehicle per second; CPU is this
   process's `time.process_time()` over the window as % of one core. The mock's
   own CPU (from /proc) is shown so a saturated load generator is visible.

2. A replanning step. The mock serves `--fleet` (configs/fleet.yaml: two UAVs
   and a UGV) at real time; the bridge's links are opened with their defaults.
   A step runs as the live loop runs it: `plan_step` (Algorithm 1 with
   `--solvers`, within `--budget`, then the continuous-model check) in a warmed
   one-process pool, `plan_to_missions`, then every vehicle's first mission
   (`to_wire`, as the executors upload it) uploaded concurrently with
   `Vehicle.upload_mission` (verified by download, the default). Reported: the
   time from the step's start to every mission uploaded, and planning,
   conversion and upload separately. `--steps` repeats it.

Prints one table per measurement and saves them to benchmarks/results/bench-bridge.json.
Every phase has a deadline; nothing is asserted.

    python benchmarks/bench_bridge.py [--sizes 10 30] [--seconds 15] [--steps 3] [--budget 5]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import multiprocessing
import os
import platform
import resource
import statistics
import sys
import tempfile
import time
from collections.abc import AsyncIterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from rich.console import Console
from rich.table import Table

from gcs_bridge.execution.base import to_wire
from gcs_bridge.mavlink import DEFAULT_RATES_HZ, Telemetry, Vehicle, open_vehicle
from gcs_bridge.missions.legs import plan_to_missions
from gcs_bridge.mockproc import parse_startup_line, terminate
from gcs_bridge.replanning.step import StepRequest, plan_step, warm_up
from planner.model.problem import PlanningProblem
from planner.model.world import World
from vehicle_models.fleet import FleetConfig, load_fleet, parse_fleet
from vehicle_models.geo import LocalFrame

GPI = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "bench-bridge.json"
WARMUP_S = 2.0  # after every link has heard its vehicle: streams settle before the window
MOCK_START_S = 30.0
PHASE_SLACK_S = 60.0  # deadline of a phase beyond its nominal length


def fleet_doc(n: int) -> dict[str, Any]:
    """N UAVs 50 m apart on an empty 20 km map (the fleet of bench_mock.py)."""
    vehicles = [
        {
            "id": f"uav{i}",
            "type": "uav",
            "start": {"x": 1000 + 50 * i, "y": 1000},
            "battery_j": 287700,
            "max_speed_mps": 16,
        }
        for i in range(n)
    ]
    return {
        "scenario": "bench",
        "origin": {"lat": 39.5, "lon": -76.7},
        "map": {"x_max": 20000, "y_max": 20000},
        "roads": [{"id": "R", "points": [[0, 0], [20000, 0]]}],
        "vehicles": vehicles,
    }


# The mock, in its own process ----------------------------------------------------------


class MockChild:
    """`python -m sitl_mock.cli` serving a fleet file on free loopback ports, with its pid.

    `gcs_bridge.mockproc.MockProcess` does the same but keeps its process private;
    the benchmark needs the pid to read the mock's CPU time.
    """

    def __init__(self, fleet_path: Path, *, rate_hz: float | None) -> None:
        self.args = [sys.executable, "-m", "sitl_mock.cli", "--fleet", str(fleet_path)]
        self.args += ["--speedup", "1", "--base-port", "0"]
        if rate_hz is not None:
            self.args += ["--rate-hz", repr(rate_hz)]
        self.connections: dict[str, str] = {}
        self._proc: asyncio.subprocess.Process | None = None
        self._drain: asyncio.Task[None] | None = None

    async def __aenter__(self) -> MockChild:
        self._proc = await asyncio.create_subprocess_exec(
            *self.args,
            cwd=ROOT,
            stdin=asyncio.subprocess.DEVNULL,
            stdout=asyncio.subprocess.PIPE,
        )
        try:
            async with asyncio.timeout(MOCK_START_S):
                await self._startup()
        except BaseException:
            await self._stop()
            raise
        self._drain = asyncio.create_task(self._discard())
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self._stop()

    async def _startup(self) -> None:
        out = self._stdout()
        while raw := await out.readline():
            line = raw.decode(errors="replace").strip()
            found = parse_startup_line(line)
            if found is not None:
                self.connections[found[0]] = found[1]
            elif line.startswith("sitl-mock: serving"):
                return
        raise RuntimeError(f"sitl-mock exited with {await self._wait()} before serving")

    def _stdout(self) -> asyncio.StreamReader:
        if self._proc is None or self._proc.stdout is None:
            raise RuntimeError("sitl-mock is not running")
        return self._proc.stdout

    async def _discard(self) -> None:
        out = self._stdout()
        while await out.readline():
            pass

    async def _wait(self) -> int:
        return await self._proc.wait() if self._proc is not None else 0

    async def _stop(self) -> None:
        if self._drain is not None:
            self._drain.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._drain
        proc, self._proc = self._proc, None
        if proc is not None:
            await terminate(proc)

    def cpu_s(self) -> float | None:
        """User + system CPU seconds of the mock so far (Linux /proc), or None."""
        if self._proc is None:
            return None
        try:
            stat = Path(f"/proc/{self._proc.pid}/stat").read_text()
        except OSError:
            return None
        fields = stat.rpartition(")")[2].split()  # after "pid (comm)": state is fields[0]
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


# Probing the bridge's receive path ------------------------------------------------------


class _Stamped(bytes):
    """A received chunk carrying the perf_counter time the event loop read it."""

    rx_s: float


@dataclass
class Probe:
    """Counters and latencies of all links, recorded only while `active`."""

    active: bool = False
    messages: int = 0
    positions: int = 0
    to_state_s: list[float] = field(default_factory=list)
    to_consumer_s: list[float] = field(default_factory=list)
    _pending: dict[int, float] = field(default_factory=dict)  # id(snapshot) -> rx time

    def install(self, vehicle: Vehicle) -> None:
        """Wrap the link's protocol, codec and telemetry fold (private: there is no hook).

        Chunks that arrived before this call carry no stamp; their messages are not timed.
        """
        link = vehicle.link
        transport = link._transport
        if transport is None:
            raise RuntimeError(f"{vehicle.id}: link not open")
        protocol = transport._transport.get_protocol()  # type: ignore[attr-defined]
        received, feed, update = protocol.data_received, link.codec.feed, vehicle._state.update

        def data_received(data: bytes) -> None:
            chunk = _Stamped(data)
            chunk.rx_s = time.perf_counter()
            received(chunk)

        def decode(data: bytes) -> list[Any]:
            msgs = feed(data)
            rx = getattr(data, "rx_s", None)
            if self.active:
                self.messages += len(msgs)
            for msg in msgs:
                if rx is not None and msg.get_msgId() == GPI:
                    msg.bench_rx_s = rx
            return msgs

        def fold(msg: Any) -> Telemetry | None:
            snapshot = update(msg)
            rx = getattr(msg, "bench_rx_s", None)
            if snapshot is not None and rx is not None and self.active:
                self.positions += 1
                self.to_state_s.append(time.perf_counter() - rx)
                self._pending[id(snapshot)] = rx
            return snapshot

        protocol.data_received = data_received
        link.codec.feed = decode  # type: ignore[method-assign]
        vehicle._state.update = fold  # type: ignore[method-assign]

    def delivered(self, tel: Telemetry) -> None:
        rx = self._pending.pop(id(tel), None)
        if rx is not None:
            self.to_consumer_s.append(time.perf_counter() - rx)


def summary_ms(xs: Sequence[float]) -> dict[str, float | None]:
    if not xs:
        return {"p50_ms": None, "p95_ms": None, "max_ms": None, "samples": 0}
    ms = sorted(1000.0 * x for x in xs)
    p95 = statistics.quantiles(ms, n=20, method="inclusive")[-1] if len(ms) > 1 else ms[0]
    return {"p50_ms": statistics.median(ms), "p95_ms": p95, "max_ms": ms[-1], "samples": len(ms)}


# 1. Telemetry -------------------------------------------------------------------------


@contextlib.asynccontextmanager
async def vehicles_of(
    fleet: FleetConfig, connections: Mapping[str, str], **link_options: Any
) -> AsyncIterator[dict[str, Vehicle]]:
    """Every vehicle's link and `Vehicle`, heard from at least once."""
    async with contextlib.AsyncExitStack() as stack:
        vehicles = {
            v.id: await stack.enter_async_context(
                open_vehicle(fleet, v.id, connection=connections[v.id], **link_options)
            )
            for v in fleet.vehicles
        }
        await asyncio.gather(*(v.link.wait_heartbeat(10.0) for v in vehicles.values()))
        yield vehicles


async def consume(vehicle: Vehicle, probe: Probe) -> None:
    async for tel in vehicle.telemetry():
        probe.delivered(tel)


def clocks(mock: MockChild) -> dict[str, float | None]:
    """Wall time, this process's CPU time (all, user, system) and the mock's, in seconds."""
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return {
        "wall": time.perf_counter(),
        "cpu": time.process_time(),
        "user": ru.ru_utime,
        "sys": ru.ru_stime,
        "mock": mock.cpu_s(),
    }


async def measure_telemetry(
    n: int, seconds: float, rates: Mapping[str | int, float] | None
) -> dict[str, Any]:
    doc = fleet_doc(n)
    fleet = parse_fleet(doc)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"bench-{n}.yaml"
        path.write_text(yaml.safe_dump(doc))
        async with (
            MockChild(path, rate_hz=10.0) as mock,
            vehicles_of(fleet, mock.connections, rates_hz=rates) as vehicles,
        ):
            probe = Probe()
            for v in vehicles.values():
                probe.install(v)
            consumers = [asyncio.create_task(consume(v, probe)) for v in vehicles.values()]
            await asyncio.sleep(WARMUP_S)
            before = clocks(mock)
            probe.active = True
            await asyncio.sleep(seconds)  # the measurement window itself
            probe.active = False
            after = clocks(mock)
            used = {
                k: a - b for k, a in after.items() if a is not None and (b := before[k]) is not None
            }
            for task in consumers:
                task.cancel()
            await asyncio.gather(*consumers, return_exceptions=True)
            reconnects = sum(v.link.connections - 1 for v in vehicles.values())
    wall = used["wall"]
    pct = {k: 100.0 * v / wall for k, v in used.items()}
    return {
        "vehicles": n,
        "window_s": wall,
        "msgs_per_s_per_vehicle": probe.messages / n / wall,
        "positions_per_s_per_vehicle": probe.positions / n / wall,
        "bridge_cpu_pct": pct["cpu"],
        "bridge_user_pct": pct["user"],
        "bridge_sys_pct": pct["sys"],
        "mock_cpu_pct": pct.get("mock"),
        "reconnects": reconnects,
        "to_state": summary_ms(probe.to_state_s),
        "to_consumer": summary_ms(probe.to_consumer_s),
    }


# 2. A replanning step -----------------------------------------------------------------


@dataclass(frozen=True)
class StepContext:
    fleet: FleetConfig
    world: World
    frame: LocalFrame
    problem: PlanningProblem
    solvers: tuple[str, ...]
    budget_s: float


async def one_step(
    ctx: StepContext, pool: ProcessPoolExecutor, vehicles: Mapping[str, Vehicle]
) -> dict[str, Any]:
    loop = asyncio.get_running_loop()
    t0 = time.perf_counter()
    res = await loop.run_in_executor(
        pool, plan_step, StepRequest(ctx.problem, ctx.solvers, ctx.budget_s)
    )
    t_plan = time.perf_counter()
    if res.plan is None:
        return {"error": res.error, "planning_s": t_plan - t0}
    missions = plan_to_missions(res.plan, ctx.fleet, ctx.frame, world=ctx.world)
    t_convert = time.perf_counter()

    async def upload(vid: str) -> tuple[str, int, float]:
        items = to_wire(missions[vid].legs[0].items)
        start = time.perf_counter()
        await vehicles[vid].upload_mission(items)
        return vid, len(items), time.perf_counter() - start

    done = await asyncio.gather(*(upload(vid) for vid in missions if missions[vid].legs))
    t_end = time.perf_counter()
    return {
        "total_s": t_end - t0,
        "planning_s": t_plan - t0,
        "compute_s": res.compute_s,  # as the worker measured it (no pool round trip)
        "convert_s": t_convert - t_plan,
        "upload_s": t_end - t_convert,
        "plan_min": res.plan.mission_time_s / 60.0,
        "uploads": {vid: {"items": k, "seconds": s} for vid, k, s in done},
    }


async def measure_steps(
    fleet_path: Path, steps: int, solvers: tuple[str, ...], budget_s: float
) -> list[dict[str, Any]]:
    fleet = load_fleet(fleet_path)
    world = World.from_fleet(fleet)
    frame = LocalFrame(fleet.origin.lat, fleet.origin.lon, fleet.origin.alt)
    ctx = StepContext(
        fleet, world, frame, PlanningProblem.from_fleet(fleet, world), solvers, budget_s
    )
    pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"))
    try:
        warm = asyncio.get_running_loop().run_in_executor(pool, warm_up)
        async with (
            MockChild(fleet_path, rate_hz=None) as mock,
            vehicles_of(fleet, mock.connections) as vehicles,
        ):
            await warm
            return [await one_step(ctx, pool, vehicles) for _ in range(steps)]
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


# Output ---------------------------------------------------------------------------------


def _f(value: float | None, digits: int = 1) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def table(title: str, cols: Sequence[str], rows: Sequence[Sequence[str]]) -> Table:
    t = Table(title=title)
    for col in cols:
        t.add_column(col, justify="right")
    for row in rows:
        t.add_row(*row)
    return t


def latency_table(rows: Sequence[Mapping[str, Any]]) -> Table:
    stages = (("TelemetryState.update", "to_state"), ("telemetry() consumer", "to_consumer"))
    out = []
    for r in rows:
        for stage, key in stages:
            s = r[key]
            ms = [_f(s[k], 2) for k in ("p50_ms", "p95_ms", "max_ms")]
            out.append([str(r["vehicles"]), stage, *ms, str(s["samples"])])
    cols = ("vehicles", "until", "p50", "p95", "max", "samples")
    return table("GLOBAL_POSITION_INT: chunk read -> Telemetry, ms", cols, out)


def load_table(rows: Sequence[Mapping[str, Any]]) -> Table:
    keys = ("msgs_per_s_per_vehicle", "positions_per_s_per_vehicle", "bridge_cpu_pct",
            "bridge_user_pct", "bridge_sys_pct", "mock_cpu_pct")  # fmt: skip
    out = [[str(r["vehicles"]), *(_f(r[k]) for k in keys), str(r["reconnects"])] for r in rows]
    cols = ("vehicles", "msg/s/veh", "pos/s/veh", "CPU %", "user %", "sys %", "mock %", "reconn")
    return table("Bridge process, % of one core (mock: 10 Hz streams, own process)", cols, out)


def step_table(rows: Sequence[Mapping[str, Any]], title: str) -> Table:
    keys = (("total_s", 2), ("planning_s", 2), ("compute_s", 2), ("convert_s", 3), ("upload_s", 3))
    out = []
    for i, r in enumerate(rows, 1):
        if "error" in r:
            out.append([str(i), "-", _f(r["planning_s"], 2), "-", "-", "-", "-", r["error"] or ""])
            continue
        items = "+".join(str(u["items"]) for u in r["uploads"].values())
        out.append([str(i), *(_f(r[k], d) for k, d in keys), items, _f(r["plan_min"])])
    cols = ("step", "total s", "plan s", "worker s", "convert s", "upload s", "items", "plan min")
    return table(title, cols, out)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[10, 30])
    p.add_argument("--seconds", type=float, default=15.0, help="telemetry window per size")
    p.add_argument(
        "--bridge-rates", action="store_true", help="links ask for the bridge's default rates"
    )
    p.add_argument("--fleet", type=Path, default=ROOT / "configs" / "fleet.yaml")
    p.add_argument("--steps", type=int, default=3, help="replanning steps to time")
    p.add_argument("--solvers", default="greedy")
    p.add_argument("--budget", type=float, default=5.0, help="planning budget per step, s")
    args = p.parse_args()
    solvers = tuple(s.strip() for s in args.solvers.split(",") if s.strip())
    rates = DEFAULT_RATES_HZ if args.bridge_rates else None

    async def run() -> dict[str, Any]:
        telemetry = []
        for n in args.sizes:
            async with asyncio.timeout(args.seconds + WARMUP_S + PHASE_SLACK_S):
                telemetry.append(await measure_telemetry(n, args.seconds, rates))
        async with asyncio.timeout(args.steps * (args.budget + 30.0) + PHASE_SLACK_S):
            steps = await measure_steps(args.fleet, args.steps, solvers, args.budget)
        return {"telemetry": telemetry, "steps": steps}

    results = asyncio.run(run())
    console = Console()
    console.print(latency_table(results["telemetry"]))
    console.print(load_table(results["telemetry"]))
    title = f"Step start -> every first mission uploaded ({args.solvers}, budget {args.budget:g} s)"
    console.print(step_table(results["steps"], title))
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "command": " ".join(["python", *sys.argv]),
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "bridge_rates": args.bridge_rates,
        "fleet": os.path.relpath(args.fleet, ROOT),
    }
    RESULTS.write_text(json.dumps({"meta": meta, **results}, indent=1) + "\n")
    console.print(f"saved {RESULTS.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
