"""`SitlFleet`: one ArduPilot SITL process per fleet vehicle, ready to arm, stopped on exit.

    async with SitlFleet(fleet, find_ardupilot(), speedup=5) as sitl:
        bridge_fleet = sitl.bridge_fleet()  # vehicles on tcp:127.0.0.1:5760 + 10 i
        ...

Each instance runs in its own folder (`workdir/<vehicle id>`, or a temporary
folder removed on exit) holding its eeprom, its generated parameter file and
`sitl.log` (its stdout and stderr). The processes are children of this one:
SITL polls its parent pid and exits when we die, so even a SIGKILL of the
bridge leaves nothing behind; on an orderly exit each gets SIGTERM, then
SIGKILL after `stop_timeout_s`.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import NoReturn

from gcs_bridge.mockproc import terminate
from gcs_bridge.sitl.battery import set_remaining
from gcs_bridge.sitl.errors import SitlConfigError, SitlExited
from gcs_bridge.sitl.probe import measure_clock_rate, wait_ready
from gcs_bridge.sitl.spec import PAPER_FRAME, PARAMS_FILE, Frame, InstanceSpec, plan_instances
from vehicle_models.fleet import FleetConfig

__all__ = ["LOG_FILE", "SitlFleet", "SitlInstance"]

LOG_FILE = "sitl.log"
_Process = asyncio.subprocess.Process


@dataclass(frozen=True, slots=True)
class SitlInstance:
    """A started instance: what it runs as, its process id and its folder."""

    spec: InstanceSpec
    pid: int
    workdir: Path

    @property
    def connection(self) -> str:
        return self.spec.connection

    @property
    def log_path(self) -> Path:
        return self.workdir / LOG_FILE


class SitlFleet:
    """Start one SITL per vehicle of `fleet` and wait (at most `ready_timeout_s`) until all
    are ready to arm; `SitlConfigError` at construction if the fleet cannot be mapped."""

    def __init__(
        self,
        fleet: FleetConfig,
        ardupilot: Path,
        *,
        speedup: float = 1.0,
        workdir: Path | None = None,
        frame: Frame = "quad",
        ready_timeout_s: float = 120.0,
        stop_timeout_s: float = 10.0,
    ) -> None:
        if not (math.isfinite(speedup) and speedup > 0):
            raise SitlConfigError(f"speedup {speedup!r}: must be a number > 0")
        if frame == "paper" and not (ardupilot / "params" / PAPER_FRAME).is_file():
            raise SitlConfigError(f"frame paper: {ardupilot / 'params' / PAPER_FRAME} is missing")
        self.fleet = fleet
        self.ardupilot = ardupilot
        self.speedup = speedup
        self.frame: Frame = frame
        self.ready_timeout_s = ready_timeout_s
        self.stop_timeout_s = stop_timeout_s
        self.specs = plan_instances(fleet)
        self.instances: list[SitlInstance] = []
        self.base_dir: Path | None = None  # the instances' folders are base_dir/<vehicle id>
        self.keeps_logs = workdir is not None
        self._workdir = workdir
        self._tempdir: Path | None = None
        self._procs: list[_Process] = []

    @property
    def connections(self) -> dict[str, str]:
        """Vehicle id -> the bridge's connection string (SERIAL0)."""
        return {s.vehicle_id: s.connection for s in self.specs}

    def bridge_fleet(self) -> FleetConfig:
        """A copy of the fleet whose vehicles are these instances (and not the built-in mock)."""
        by_id = {s.vehicle_id: s for s in self.specs}
        vehicles = [
            v.model_copy(
                update={"connection": by_id[v.id].connection, "system_id": by_id[v.id].system_id}
            )
            for v in self.fleet.vehicles
        ]
        mock = self.fleet.mock.model_copy(update={"enabled": False})
        return self.fleet.model_copy(update={"vehicles": vehicles, "mock": mock})

    def spec(self, vehicle_id: str) -> InstanceSpec:
        """The instance of `vehicle_id`; KeyError for a vehicle not in the fleet."""
        for spec in self.specs:
            if spec.vehicle_id == vehicle_id:
                return spec
        raise KeyError(vehicle_id)

    async def measure_speedup(
        self, vehicle_id: str, *, window_s: float = 3.0, timeout_s: float = 30.0
    ) -> float:
        """The instance's clock rate (SYSTEM_TIME vs wall) measured over `window_s`."""
        spec = self.spec(vehicle_id)
        return await measure_clock_rate(
            spec.probe_address, spec.system_id, window_s=window_s, timeout_s=timeout_s
        )

    async def watch(self) -> NoReturn:
        """Wait while every instance runs; `SitlExited` names the first whose process ends."""
        waits = {
            asyncio.create_task(proc.wait(), name=f"sitl-exit-{inst.spec.vehicle_id}"): inst
            for inst, proc in zip(self.instances, self._procs, strict=True)
        }
        if not waits:
            raise RuntimeError("SitlFleet.watch() outside `async with`")
        try:
            done, _ = await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for task in waits:
                task.cancel()
            await asyncio.gather(*waits, return_exceptions=True)
        ended = next(iter(done))
        inst = waits[ended]
        raise SitlExited(inst.spec.vehicle_id, ended.result(), _tail(inst.log_path))

    async def __aenter__(self) -> SitlFleet:
        self.instances = []
        try:
            self.base_dir = base = self._base_dir()
            for spec in self.specs:
                self.instances.append(await self._start(spec, base / spec.vehicle_id))
            await self._wait_all_ready()
            await self._set_initial_energy()
        except BaseException:
            await self._shutdown()
            raise
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self._shutdown()

    def _base_dir(self) -> Path:
        if self._workdir is not None:
            self._workdir.mkdir(parents=True, exist_ok=True)
            return self._workdir.resolve()
        self._tempdir = Path(tempfile.mkdtemp(prefix="gcs-bridge-sitl-"))
        return self._tempdir

    async def _start(self, spec: InstanceSpec, folder: Path) -> SitlInstance:
        folder.mkdir(parents=True, exist_ok=True)
        (folder / PARAMS_FILE).write_text(spec.params_text(), encoding="utf-8")
        if spec.vehicle_type == "uav" and self.frame == "paper":
            shutil.copyfile(self.ardupilot / "params" / PAPER_FRAME, folder / PAPER_FRAME)
        argv = spec.argv(self.ardupilot, speedup=self.speedup, frame=self.frame)
        with (folder / LOG_FILE).open("wb") as log:
            proc = await asyncio.create_subprocess_exec(
                *argv,
                cwd=folder,
                stdin=asyncio.subprocess.DEVNULL,
                stdout=log,
                stderr=asyncio.subprocess.STDOUT,
                # Its own process group: a terminal's Ctrl-C reaches us, and we stop each
                # instance in order; it still exits if we die (it polls its parent pid).
                process_group=0,
            )
        self._procs.append(proc)
        return SitlInstance(spec, proc.pid, folder)

    async def _wait_all_ready(self) -> None:
        """All instances ready, or the first failure (in fleet order) once one fails."""
        tasks = [
            asyncio.create_task(
                self._wait_ready(inst, proc), name=f"sitl-ready-{inst.spec.vehicle_id}"
            )
            for inst, proc in zip(self.instances, self._procs, strict=True)
        ]
        try:
            await asyncio.wait(tasks, return_when=asyncio.FIRST_EXCEPTION)
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
        errors = [e for t in tasks if not t.cancelled() and (e := t.exception()) is not None]
        if errors:
            raise errors[0]

    async def _set_initial_energy(self) -> None:
        """The fleet file's initial_energy_j, where it is below full (no parameter sets it)."""
        for spec in self.specs:
            if spec.initial_percent is not None:
                await set_remaining(
                    spec.probe_address, spec.system_id, spec.initial_percent, name=spec.vehicle_id
                )

    async def _wait_ready(self, inst: SitlInstance, proc: _Process) -> None:
        """Ready within the timeout, or `SitlNotReady` / `SitlExited` (with its log's tail)."""
        spec = inst.spec
        probe = asyncio.create_task(
            wait_ready(
                spec.probe_address,
                spec.system_id,
                name=spec.vehicle_id,
                timeout_s=self.ready_timeout_s,
            )
        )
        exited = asyncio.create_task(proc.wait())
        try:
            await asyncio.wait({probe, exited}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for task in (probe, exited):
                task.cancel()
            await asyncio.gather(probe, exited, return_exceptions=True)
        # Exited wins: a "ready" seen on the port then came from another process holding it.
        if exited.done() and not exited.cancelled():
            raise SitlExited(spec.vehicle_id, proc.returncode or 0, _tail(inst.log_path))
        probe.result()  # ready, or SitlNotReady

    async def _shutdown(self) -> None:
        procs, self._procs = self._procs, []
        try:
            await asyncio.gather(*(terminate(p, self.stop_timeout_s) for p in procs))
        finally:
            for proc in procs:  # cancelled while stopping: no instance outlives us
                if proc.returncode is None:
                    with contextlib.suppress(ProcessLookupError):
                        proc.kill()
            if self._tempdir is not None:
                shutil.rmtree(self._tempdir, ignore_errors=True)  # a few small files
                self._tempdir = None


def _tail(log: Path, lines: int = 3) -> str:
    """The last lines of a log, joined on one line."""
    try:
        text = log.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return "no log"
    kept = [line.strip() for line in text.splitlines() if line.strip()][-lines:]
    return " | ".join(kept) or "no output"
