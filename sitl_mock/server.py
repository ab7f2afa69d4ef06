"""`MockFleet`: one process simulating the world, each vehicle its own MAVLink endpoint.

    async with MockFleet(config, speedup=50, seed=1, base_port=0) as fleet:
        host, port = fleet.address("uav1")
        await fleet.wait_until(lambda w: w.vehicles["uav1"].z > 10, timeout=5)

A clock task paces the world: every tick it advances simulated time by
`speedup` x the wall time elapsed (in sub-steps of at most `sim_step_s`),
running each autopilot before each `World.step`, then lets every endpoint
send what is due.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Callable, Mapping
from types import TracebackType

from sitl_mock.autopilot import Autopilot
from sitl_mock.endpoint import VehicleEndpoint
from sitl_mock.faults import FaultConfig, FaultModel
from sitl_mock.rover import make_autopilot
from sitl_mock.transport import ConnectionSpec, TcpServerLink, UdpLink, open_link, servable
from sitl_mock.world import Kinematics, World
from vehicle_models.fleet import PORT_STRIDE, FleetConfig, Vehicle
from vehicle_models.geo import LocalFrame

__all__ = ["MockFleet"]

log = logging.getLogger(__name__)

Predicate = Callable[[World], bool]


class MockFleet:
    """Every vehicle of a fleet file, served over loopback until the context exits.

    `faults` is one `FaultConfig` for every vehicle or a mapping of vehicle id to
    its own. `base_port` replaces the default tcp:127.0.0.1:5760 + 10 i of vehicles
    without an explicit `connection` (0: ephemeral ports, read them from
    `address()`); `connections` overrides single vehicles' connection strings.
    `rate_hz` sets every telemetry stream's rate (None: SITL's defaults).
    `mission_retry_s` / `mission_retries`: an upload item that does not arrive is
    requested again after that many wall seconds, at most that many times.
    """

    def __init__(
        self,
        config: FleetConfig,
        *,
        speedup: float | None = None,
        seed: int = 0,
        faults: FaultConfig | Mapping[str, FaultConfig] | None = None,
        base_port: int | None = None,
        connections: Mapping[str, str] | None = None,
        rate_hz: float | None = None,
        tick_hz: float = 50.0,
        sim_step_s: float = 0.1,
        mission_retry_s: float = 1.5,
        mission_retries: int = 5,
        kinematics: Kinematics | None = None,
    ) -> None:
        self.config = config
        self.speedup = float(speedup if speedup is not None else config.mock.speedup)
        if not (self.speedup > 0 and math.isfinite(self.speedup)):
            raise ValueError(f"speedup: must be a positive number, got {speedup}")
        self.seed = seed
        self.tick_s = 1.0 / tick_hz
        self.sim_step_s = sim_step_s
        self.world = World(config, kinematics)
        self.frame = LocalFrame(config.origin.lat, config.origin.lon, config.origin.alt)
        self._specs = {v.id: self._spec(v, base_port, connections or {}) for v in config.vehicles}
        self.autopilots: dict[str, Autopilot] = {}
        self.endpoints: dict[str, VehicleEndpoint] = {}
        epoch = time.time()
        for v in config.vehicles:
            ap = make_autopilot(v.id, self.world, self.frame)
            self.autopilots[v.id] = ap
            sysid = config.system_id(v)
            fault_config = self._faults_for(v.id, faults)
            _check_failsafes(v.id, ap, fault_config)
            model = FaultModel(fault_config, seed, sysid)
            self.endpoints[v.id] = VehicleEndpoint(
                sysid,
                ap,
                epoch_s=epoch,
                faults=model,
                rate_hz=rate_hz,
                mission_retry_s=mission_retry_s,
                mission_retries=mission_retries,
            )
        self._links: dict[str, TcpServerLink | UdpLink] = {}
        self._clock_task: asyncio.Task[None] | None = None
        self._waiters: list[tuple[Predicate, asyncio.Future[None]]] = []
        self.ticks = 0

    def _spec(
        self, v: Vehicle, base_port: int | None, overrides: Mapping[str, str]
    ) -> ConnectionSpec:
        if v.id in overrides:
            return servable(overrides[v.id])
        if v.connection is None and base_port is not None:
            port = 0 if base_port == 0 else base_port + PORT_STRIDE * self.config.vehicles.index(v)
            return ConnectionSpec("tcp", "127.0.0.1", port)
        return servable(self.config.connection(v))

    @staticmethod
    def _faults_for(
        vehicle_id: str, faults: FaultConfig | Mapping[str, FaultConfig] | None
    ) -> FaultConfig:
        if faults is None:
            return FaultConfig()
        if isinstance(faults, FaultConfig):
            return faults
        return faults.get(vehicle_id, FaultConfig())

    # Lifecycle ------------------------------------------------------------------

    async def __aenter__(self) -> MockFleet:
        try:
            for vid, spec in self._specs.items():
                endpoint = self.endpoints[vid]
                link = open_link(spec, endpoint.receive)
                await link.start()
                self._links[vid] = link
                endpoint.link = link
        except BaseException:
            await self._close_links()
            raise
        self._clock_task = asyncio.create_task(self._run_clock(), name="sitl-mock-clock")
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._clock_task is not None:
            self._clock_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._clock_task
            self._clock_task = None
        for _, fut in self._waiters:
            if not fut.done():
                fut.cancel()
        await self._close_links()

    async def _close_links(self) -> None:
        for link in self._links.values():
            await link.close()
        self._links.clear()

    # Addresses and inspection ------------------------------------------------------

    def address(self, vehicle_id: str) -> tuple[str, int]:
        """The (host, port) of the vehicle's connection, after entering the context.

        Where the vehicle listens (tcp, udpout: the bound port, also for port 0) or,
        for udpin, the GCS's address it sends to.
        """
        spec = self._links[vehicle_id].bound
        return (spec.host, spec.port)

    def connection(self, vehicle_id: str) -> str:
        """The connection string a GCS uses for this vehicle, e.g. tcp:127.0.0.1:5760."""
        return str(self._links[vehicle_id].bound)

    def system_id(self, vehicle_id: str) -> int:
        return self.endpoints[vehicle_id].system_id

    def set_faults(self, vehicle_id: str, faults: FaultConfig) -> None:
        """Replace a vehicle's fault knobs while running (reseeded from the fleet seed)."""
        _check_failsafes(vehicle_id, self.autopilots[vehicle_id], faults)
        self.endpoints[vehicle_id].set_faults(faults, self.seed)

    async def wait_until(self, predicate: Predicate, timeout: float) -> None:
        """Wait until `predicate(world)` holds after a tick; TimeoutError after `timeout` s."""
        if predicate(self.world):
            return
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        entry = (predicate, fut)
        self._waiters.append(entry)
        try:
            async with asyncio.timeout(timeout):
                await fut
        finally:
            self._waiters.remove(entry)

    # The clock ---------------------------------------------------------------------

    def advance(self, sim_dt: float) -> None:
        """Advance the world by `sim_dt` simulated seconds in sub-steps (no I/O)."""
        n = max(1, math.ceil(sim_dt / self.sim_step_s - 1e-9))
        h = sim_dt / n
        for _ in range(n):
            for ap in self.autopilots.values():
                ap.update(self.world.t)
            self.world.step(h)
            for event in self.world.drain_events():
                self.autopilots[event.vehicle_id].on_world_event(event)
            self._battery_faults()
            self._failsafes()

    def _failsafes(self) -> None:
        for vid, endpoint in self.endpoints.items():
            ap = self.autopilots[vid]
            for failsafe in endpoint.faults.due_failsafes(self.world.t):
                ap.failsafe(ap.modes[failsafe.mode], failsafe.reason)

    def _battery_faults(self) -> None:
        for vid, endpoint in self.endpoints.items():
            for drop in endpoint.faults.due_battery_drops(self.world.t):
                v = self.world.vehicles[vid]
                self.world.drain(vid, drop.fraction * v.battery_j)

    async def _run_clock(self) -> None:
        loop = asyncio.get_running_loop()
        last = loop.time()
        next_tick = last
        while True:
            next_tick += self.tick_s
            now = loop.time()
            if next_tick < now - 1.0:  # after a long stall, do not try to catch up
                next_tick = now + self.tick_s
            await asyncio.sleep(max(0.0, next_tick - now))
            now = loop.time()
            real_dt, last = min(now - last, 1.0), now
            try:
                self.advance(real_dt * self.speedup)
                for endpoint in self.endpoints.values():
                    endpoint.tick(self.world.t)
            except Exception:
                log.exception("sitl-mock clock tick failed")
                raise
            self.ticks += 1
            self._wake_waiters()

    def _wake_waiters(self) -> None:
        for predicate, fut in self._waiters:
            if not fut.done() and predicate(self.world):
                fut.set_result(None)


def _check_failsafes(vehicle_id: str, autopilot: Autopilot, faults: FaultConfig) -> None:
    for failsafe in faults.failsafes:
        if failsafe.mode not in autopilot.modes:
            kinds = ", ".join(autopilot.modes)
            raise ValueError(
                f"faults of {vehicle_id}: failsafe mode {failsafe.mode!r} is not one of its "
                f"modes ({kinds})"
            )
