"""The live bridge: connect, plan, fly the plan with replanning, record, and end cleanly.

    outcome = await run_bridge(BridgeOptions(fleet_path, fleet, record=Path("records/run")))

Vehicles: when the fleet file's vehicles are the built-in mock (`mock.enabled`)
and no `connections` are given, the bridge starts `sitl-mock` itself
(`gcs_bridge.mockproc`); otherwise it connects to each vehicle's `connection`
(ArduPilot SITL instances, real autopilots) or to `connections`.

A run ends when every task site has been seen within the visit radius and
every UAV is on the ground (exit 0), when `stop` is set (Ctrl-C: UAVs in the
air are told to land where they are, UGVs to hold; exit 130), or on an
unrecoverable error (no telemetry, no first plan, a vehicle that keeps
refusing commands, a link lost for `LINK_LOST_LIMIT_S` of mission time: the
vehicles are made safe the same way; exit 1). The records are written in
every case.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import multiprocessing
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from rich.console import Console

from gcs_bridge.execution import ExecutionContext, ExecutionError, UavExecutor, UgvExecutor
from gcs_bridge.mavlink import (
    LinkEventKind,
    MavlinkError,
    MissionFacts,
    PreflightReport,
    Vehicle,
    open_vehicle,
)
from gcs_bridge.missions.items import MissionItem
from gcs_bridge.mockproc import MockProcess, MockStartError
from gcs_bridge.publishing.mqtt import MqttPublisher, NullPublisher, Publisher
from gcs_bridge.publishing.view import LiveView, ViewSources
from gcs_bridge.records.files import RecordsDir, RunSummary
from gcs_bridge.replanning import LiveLoop, planning_reserve, warm_up
from gcs_bridge.session import LiveState
from gcs_bridge.state.clock import ClockRate
from planner.continuous.implementation import simulate
from planner.continuous.verify import verify
from planner.model.errors import PlanningError
from planner.model.plan import Plan
from planner.model.problem import PlanningModel, PlanningProblem
from planner.model.world import World
from vehicle_models.fleet import FleetConfig
from vehicle_models.geo import LocalFrame

__all__ = [
    "EXIT_ERROR",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "BridgeOptions",
    "RunOutcome",
    "resolve_speedup",
    "run_bridge",
]

log = logging.getLogger(__name__)

EXIT_OK, EXIT_ERROR, EXIT_INTERRUPTED = 0, 1, 130
# The vehicles' clock rate (the speedup of a SITL) is learnt over this many wall seconds.
SPEEDUP_WINDOW_S = 4.0
SPEEDUP_SPAN_S = 2.0
SPEEDUP_WAIT_S = 15.0
PREFLIGHT_WAIT_S = 60.0  # wall seconds a failing pre-flight check may take to clear
PREFLIGHT_RETRY_S = 2.0
DEFAULT_MOCK_SPEEDUP = 20.0  # the built-in mock, when the fleet file does not set mock.speedup
LINK_LOST_LIMIT_S = 900.0  # mission seconds a link may stay lost before the run gives up
FIRST_TELEMETRY_S = 30.0  # wall seconds to hear every vehicle's position, clock and battery
STEP_BUDGET_SHARE = 0.3  # of a step's wall time, at most, for a replan's compute budget
CLOSING_SAMPLE_S = 5.0  # vehicle seconds to wait for the closing record sample of each vehicle


@dataclass(frozen=True)
class BridgeOptions:
    """One live run. `speedup` None: the fleet file's (or DEFAULT_MOCK_SPEEDUP for its mock)."""

    fleet_path: Path
    fleet: FleetConfig
    record: Path
    speedup: float | None = None
    mqtt_url: str | None = None
    quiet: bool = True
    mock_loss: float = 0.0
    mock_latency_ms: float = 0.0
    budget_s: float | None = None
    connections: Mapping[str, str] | None = None  # vehicles already served elsewhere
    margin_fraction: float = 0.12  # planning reserve on top of the file's (see planning_reserve)


@dataclass(frozen=True)
class RunOutcome:
    code: int
    reason: str
    mission_time_s: float | None
    record: Path
    summary: dict[str, Any] | None = None


def resolve_speedup(opts: BridgeOptions) -> float | None:
    """--speedup, else the fleet file's mock.speedup if it sets one, else 20 for the built-in
    mock; None for other vehicles: the run learns it from their own clocks."""
    if opts.speedup is not None:
        return opts.speedup
    mock = opts.fleet.mock
    if "speedup" in mock.model_fields_set:
        return mock.speedup
    return DEFAULT_MOCK_SPEEDUP if mock.enabled else None


def _heartbeat_timeout(speedup: float) -> float:
    """Wall seconds of silence before a link is LOST: 5 s of vehicle time, 0.4 s to 5 s."""
    return min(5.0, max(0.4, 5.0 / speedup))


async def run_bridge(
    opts: BridgeOptions, *, stop: asyncio.Event | None = None, console: Console | None = None
) -> RunOutcome:
    """Fly the fleet file's mission (see the module docstring); never raises for the run's end."""
    stop = stop or asyncio.Event()
    records = RecordsDir(opts.record)
    run = _Run(opts, records, resolve_speedup(opts), stop, console or Console())
    try:
        return await run.execute()
    except (MockStartError, MavlinkError, OSError, ValueError) as exc:
        return RunOutcome(EXIT_ERROR, f"error: {exc}", None, records.path)


class _Run:
    def __init__(
        self,
        opts: BridgeOptions,
        records: RecordsDir,
        speedup: float | None,
        stop: asyncio.Event,
        console: Console,
    ) -> None:
        self.opts, self.records, self.stop = opts, records, stop
        self.learn_speedup = speedup is None  # from the vehicles' clocks, once they report
        self.speedup = 1.0 if speedup is None else speedup
        self.console = console
        self.fleet = opts.fleet
        self.frame = LocalFrame(self.fleet.origin.lat, self.fleet.origin.lon, self.fleet.origin.alt)
        self.world = World.from_fleet(self.fleet)
        self.model = PlanningModel.from_fleet(self.fleet, self.world)
        self.state: LiveState | None = None
        self.loop: LiveLoop | None = None

    async def execute(self) -> RunOutcome:
        url = self.opts.mqtt_url or self.fleet.mqtt.url
        publisher: Publisher = (
            MqttPublisher(url, prefix=self.fleet.mqtt.prefix) if url else NullPublisher()
        )
        async with contextlib.AsyncExitStack() as stack:
            connections = await self._vehicles_up(stack)
            await stack.enter_async_context(publisher)
            pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"))
            stack.callback(pool.shutdown, wait=False, cancel_futures=True)
            warm = asyncio.get_running_loop().run_in_executor(pool, warm_up)
            vehicles = {
                v.id: await stack.enter_async_context(self._open(v.id, connections[v.id]))
                for v in self.fleet.vehicles
            }
            state = LiveState(
                self.fleet, self.world, self.frame, self.speedup, publisher,
                journal=self.records.append_event,
            )  # fmt: skip
            self.state = state
            publisher.status("connecting")
            code, reason = await self._fly(state, vehicles, pool, warm)
            publisher.status({EXIT_OK: "done", EXIT_INTERRUPTED: "interrupted"}.get(code, "error"))
        summary = self._write_records(state, reason, code)
        t = state.telemetry.now() if state.telemetry.clock.started else None
        return RunOutcome(code, reason, t, self.records.path, summary)

    async def _vehicles_up(self, stack: contextlib.AsyncExitStack) -> Mapping[str, str]:
        if self.opts.connections is not None:
            return self.opts.connections
        if self.fleet.mock.enabled:
            mock = MockProcess(
                self.opts.fleet_path,
                speedup=self.speedup,
                loss=self.opts.mock_loss,
                latency_ms=self.opts.mock_latency_ms,
                log_path=self.records.path / "sitl-mock.log",
            )
            await stack.enter_async_context(mock)
            return mock.connections
        return {v.id: self.fleet.connection(v) for v in self.fleet.vehicles}

    def _open(self, vid: str, connection: str) -> contextlib.AbstractAsyncContextManager[Vehicle]:
        return open_vehicle(
            self.fleet,
            vid,
            connection=connection,
            tlog=self.records.tlog_path(vid),
            heartbeat_timeout=_heartbeat_timeout(self.speedup),
        )

    # The run -------------------------------------------------------------------------

    async def _fly(
        self,
        state: LiveState,
        vehicles: Mapping[str, Vehicle],
        pool: ProcessPoolExecutor,
        warm: asyncio.Future[bool],
    ) -> tuple[int, str]:
        background = [asyncio.create_task(c) for c in self._feeds(state, vehicles)]
        if not self.opts.quiet:
            background.append(
                asyncio.create_task(LiveView(_view_sources(state), self.console).run())
            )
        try:
            await self._first_telemetry(state)
            if self.learn_speedup:
                await self._learn_speedup(state)
            await self._preflight(state, vehicles)
            await warm
            loop = self._live_loop(state, pool)
            self.loop = loop
            state.publisher.status("planning")
            await loop.first_plan()
            state.publisher.status("flying")
            return await self._supervise(state, vehicles, loop)
        except (
            PlanningError,
            ExecutionError,
            TimeoutError,
            MavlinkError,
            BrokenProcessPool,
        ) as exc:
            await self._make_safe(state, vehicles)
            return EXIT_ERROR, f"error: {exc}"
        finally:
            for task in background:
                task.cancel()
            await asyncio.gather(*background, return_exceptions=True)

    def _live_loop(self, state: LiveState, pool: ProcessPoolExecutor) -> LiveLoop:
        settings = self.fleet.planner
        budget = self.opts.budget_s if self.opts.budget_s is not None else settings.compute_budget_s
        step_wall = settings.step_s / self.speedup
        problem = PlanningProblem.from_fleet(
            self.fleet,
            self.world,
            reserve_fraction=planning_reserve(self.fleet, self.opts.margin_fraction),
        )
        return LiveLoop(
            state,
            problem,
            pool,
            solvers=settings.solvers,
            first_budget_s=budget,
            step_budget_s=max(0.5, min(budget, STEP_BUDGET_SHARE * step_wall)),
            step_s=settings.step_s,
            on_adopt=self._record_plan,
        )

    def _feeds(self, state: LiveState, vehicles: Mapping[str, Vehicle]) -> list[Any]:
        async def telemetry(vid: str, vehicle: Vehicle) -> None:
            async for tel in vehicle.telemetry():
                state.update(vid, tel)

        async def links(vid: str, vehicle: Vehicle) -> None:
            async for ev in vehicle.link.events():
                if ev.kind is LinkEventKind.LOST:
                    state.link_lost(vid, ev.reason)
                elif ev.kind is LinkEventKind.RESTORED:
                    state.link_restored(vid)

        async def texts(vid: str, vehicle: Vehicle) -> None:
            async for s in vehicle.status_texts():
                state.status_text(vid, s.severity.name, s.text)

        async def modes(vid: str, vehicle: Vehicle) -> None:
            async for change in vehicle.mode_changes():
                state.mode_changed(vid, change.old, change.new, change.requested)

        out = []
        for vid, vehicle in vehicles.items():
            feeds = (telemetry, links, texts, modes)
            out += [feed(vid, vehicle) for feed in feeds]
        return out

    async def _first_telemetry(self, state: LiveState) -> None:
        def ready() -> bool:
            return len(state.telemetry.latest) == len(self.fleet.vehicles) and all(
                t.x is not None and t.time_boot_s is not None and t.battery.energy_j is not None
                for t in state.telemetry.latest.values()
            )

        try:
            async with asyncio.timeout(FIRST_TELEMETRY_S):
                await state.waiter.until(ready)
        except TimeoutError as exc:
            silent = [v.id for v in self.fleet.vehicles if v.id not in state.telemetry.latest] or [
                "a vehicle"
            ]
            raise ExecutionError(
                f"no telemetry from {', '.join(silent)} within {FIRST_TELEMETRY_S:g} s"
            ) from exc

    async def _learn_speedup(self, state: LiveState) -> None:
        """The vehicles' clock rate against ours (SYSTEM_TIME's time_boot_ms over wall time):
        SITL's --speedup, 1 for a real vehicle. Timeouts and step budgets follow it."""
        rates = {v.id: ClockRate(window_s=SPEEDUP_WINDOW_S, min_span_s=SPEEDUP_SPAN_S)
                 for v in self.fleet.vehicles}  # fmt: skip
        loop = asyncio.get_running_loop()

        def sample() -> bool:
            for vid, rate in rates.items():
                boot = state.telemetry.latest[vid].time_boot_s
                if boot is not None:
                    rate.add(loop.time(), round(boot * 1000.0))
            return all(r.rate is not None for r in rates.values())

        try:
            async with asyncio.timeout(SPEEDUP_WAIT_S):
                await state.waiter.until(sample)
        except TimeoutError:
            log.warning("could not learn the vehicles' clock rate in %g s; assuming real time",
                        SPEEDUP_WAIT_S)  # fmt: skip
            return
        measured = sorted(r.rate for r in rates.values() if r.rate is not None)
        self.speedup = max(0.1, measured[len(measured) // 2])
        state.waiter.speedup = self.speedup
        each = {vid: round(r.rate or 0.0, 2) for vid, r in rates.items()}
        state.events.event("speedup", measured=round(self.speedup, 2), vehicles=each)

    async def _preflight(self, state: LiveState, vehicles: Mapping[str, Vehicle]) -> None:
        """Every vehicle's pre-flight report, logged and published; a FAIL that does not clear
        within PREFLIGHT_WAIT_S (a GPS or EKF still settling) ends the run before it arms."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + PREFLIGHT_WAIT_S
        pending = dict(vehicles)
        while pending:
            reports = await asyncio.gather(
                *(
                    v.preflight(MissionFacts.from_fleet(self.fleet, vid))
                    for vid, v in pending.items()
                )
            )
            failed = [r for r in reports if not r.ok]
            for report in reports:
                if report.ok or loop.time() >= deadline:
                    self._report_preflight(state, report)
            if not failed:
                return
            if loop.time() >= deadline:
                lines = "; ".join(f"{r.vehicle_id}: {f}" for r in failed for f in r.failures())
                raise ExecutionError(f"pre-flight check failed: {lines}")
            pending = {r.vehicle_id: vehicles[r.vehicle_id] for r in failed}
            await asyncio.sleep(PREFLIGHT_RETRY_S)  # a GPS fix or EKF settling: look again

    def _report_preflight(self, state: LiveState, report: PreflightReport) -> None:
        for line in report.lines():
            (log.warning if line.startswith(("WARN", "FAIL")) else log.info)(
                "%s pre-flight: %s", report.vehicle_id, line
            )
        state.events.event(
            "preflight", vehicle=report.vehicle_id, level=report.level.name,
            findings=report.lines(),
        )  # fmt: skip

    async def _supervise(
        self, state: LiveState, vehicles: Mapping[str, Vehicle], loop: LiveLoop
    ) -> tuple[int, str]:
        workers = [asyncio.create_task(loop.run(), name="live-loop")]
        for v in self.fleet.vehicles:
            cls = UavExecutor if v.type == "uav" else UgvExecutor
            ex = cls(ExecutionContext.of(state), vehicles[v.id], self._record_mission)
            workers.append(asyncio.create_task(ex.run(), name=f"execute {v.id}"))
        done = asyncio.create_task(state.waiter.until(state.mission_done), name="mission-done")
        stopped = asyncio.create_task(self.stop.wait(), name="stop")
        lost = asyncio.create_task(self._link_watchdog(state), name="link-watchdog")
        waiting = {done, stopped, lost, *workers}
        try:
            finished, _ = await asyncio.wait(waiting, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for task in waiting:
                task.cancel()
            await asyncio.gather(*waiting, return_exceptions=True)
        if done in finished and not done.cancelled():
            t = state.telemetry.now()
            await state.sampler.final_samples(CLOSING_SAMPLE_S)
            state.events.event("done", mission_time_s=round(t, 1))
            return EXIT_OK, f"mission complete in {t / 60:.1f} min of mission time"
        await self._make_safe(state, vehicles)
        if stopped in finished:
            return EXIT_INTERRUPTED, "interrupted: UAVs in the air told to land, UGVs to hold"
        for task in finished:
            exc = task.exception() if not task.cancelled() else None
            if exc is not None:
                return EXIT_ERROR, f"error: {exc}"
        return EXIT_ERROR, "error: a vehicle executor stopped"

    async def _link_watchdog(self, state: LiveState) -> None:
        def too_long() -> bool:
            now = state.telemetry.now()
            return any(
                now - since > LINK_LOST_LIMIT_S for since in state.telemetry.lost_since.values()
            )

        await state.waiter.until(too_long)
        vid = next(iter(state.telemetry.lost_since))
        raise ExecutionError(f"{vid}: link lost for more than {LINK_LOST_LIMIT_S:g} s")

    async def _make_safe(self, state: LiveState, vehicles: Mapping[str, Vehicle]) -> None:
        """UAVs in the air land where they are; UGVs hold. Best effort, bounded."""

        async def safe(vid: str, vehicle: Vehicle) -> None:
            tel = state.telemetry.latest.get(vid)
            try:
                async with asyncio.timeout(10.0):
                    if self.fleet.vehicle(vid).type == "ugv":
                        await vehicle.hold()
                    elif tel is not None and state.telemetry.airborne(vid) and tel.lat is not None:
                        await vehicle.land()  # land_at now flies there first
                    else:
                        return
                state.events.event("made_safe", vehicle=vid)
            except (MavlinkError, TimeoutError) as exc:
                log.warning("%s: could not make it safe: %s", vid, exc)

        await asyncio.gather(*(safe(vid, v) for vid, v in vehicles.items()))

    # Records ----------------------------------------------------------------------------

    def _record_mission(self, vid: str, items: Sequence[MissionItem]) -> None:
        tel = self.state.telemetry.latest.get(vid) if self.state else None
        lat = tel.lat if tel is not None and tel.lat is not None else self.fleet.origin.lat
        lon = tel.lon if tel is not None and tel.lon is not None else self.fleet.origin.lon
        self.records.write_mission(vid, items, (lat, lon, self.fleet.origin.alt))

    def _record_plan(self, version: int, t0_s: float, plan: Plan) -> None:
        try:
            self.records.write_plan(version, t0_s, plan)
        except OSError as exc:  # a full disk must not stop the flight
            log.warning("could not save plan v%d: %s", version, exc)

    def _write_records(self, state: LiveState, reason: str, code: int) -> dict[str, Any] | None:
        if not any(state.recorder.samples(v.id) for v in self.fleet.vehicles):
            self.records.write_summary({"exit_reason": reason, "exit_code": code})
            return None
        executed = state.recorder.to_plan(self.fleet.scenario, self.world.task_sites)
        # Rule 5 of the plan format: the coverage time of the record's own implementation (the
        # first sample inside a visit radius comes up to a sample interval after the crossing).
        # The record is judged with each vehicle's model as measured in flight (EnergyWatch).
        model = state.energy.corrected(self.model)
        coverage = simulate(executed, model).coverage_time_s
        executed = replace(executed, coverage_time_s=coverage)
        report = verify(executed, model)
        c = state.counters
        summary = RunSummary.of(
            state.recorder,
            executed,
            replans=c.replans,
            uploads=c.uploads,
            retries=c.retries,
            link_losses=c.link_losses,
            exit_reason=reason,
        )
        summary = replace(
            summary,
            extra={
                "exit_code": code,
                "adopted_plans": c.adopted,
                "speedup": self.speedup,
                "executed_verified": report.ok,
                "model_corrections": {
                    vid: c.to_json() for vid, c in state.energy.corrections().items()
                },
                "violations": [str(v) for v in report.violations[:20]],
            },
        )
        self.records.finish(executed, summary, self.world, self.fleet)
        return summary.to_json()


def _view_sources(state: LiveState) -> ViewSources:
    return ViewSources(
        fleet=state.fleet,
        telemetry=state.telemetry,
        sites=state.sites,
        activity=state.activity,
        plans=state.plans,
        counters=state.counters,
        events=state.events,
    )
