"""`Vehicle`: one vehicle's verbs (arm, set_mode, upload_mission...) and what it reports.

    async with open_vehicle(config, "uav1") as uav:
        await uav.upload_mission(items)
        await uav.set_mode("GUIDED")
        await uav.arm()
        await uav.start_mission()
        async for t in uav.telemetry():
            ...

The façade owns nothing but a task that folds the link's messages into
`Telemetry`, keeps the vehicle's recent STATUSTEXT and notices mode changes; the
link (and its reconnects) belongs to whoever opened it. Mode names are mapped
through the vehicle's autopilot flavour, so "HOLD" is LOITER on ArduCopter, HOLD
on ArduRover and AUTO.LOITER on PX4. Every verb takes `timeout` (per attempt) and
`retries` (resends when an ACK is lost), and raises CommandRejected (with the
autopilot's reason), CommandTimeout or LinkLost. `arm`, `set_mode` and
`start_mission` also take `attempts` and `backoff`: a vehicle that is not ready
yet says "no" (ArduCopter refuses to arm for several seconds after boot, "Arm:
Need Position Estimate"), and is asked again before the refusal is raised.

One module, over 500 lines: one client class, one short method per MAVLink
operation an executor needs.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import random
from collections import deque
from collections.abc import AsyncIterator, Callable, Iterable, Sequence
from types import TracebackType
from typing import Any, TypeVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_bridge.mavlink.autopilot import Autopilot
from gcs_bridge.mavlink.commands import (
    REFUSAL_BACKOFF,
    CommandAck,
    CommandClient,
    MavFrame,
    retry_refusals,
)
from gcs_bridge.mavlink.errors import CommandNotConfirmed, ModeNotSupported
from gcs_bridge.mavlink.link import LinkState, MavlinkLink
from gcs_bridge.mavlink.mission import MissionClient, MissionItem
from gcs_bridge.mavlink.modes import ModeChange, ModeWatch
from gcs_bridge.mavlink.params import ParamClient, Params
from gcs_bridge.mavlink.preflight import MissionFacts, PreflightReport, build_report
from gcs_bridge.mavlink.preflight import preflight_params as _preflight_params
from gcs_bridge.mavlink.statustext import StatusText
from gcs_bridge.mavlink.streams import Feed
from gcs_bridge.mavlink.telemetry import Telemetry, TelemetryState
from gcs_bridge.mavlink.transport import Backoff
from vehicle_models.fleet import FleetConfig
from vehicle_models.geo import LocalFrame

__all__ = ["Vehicle", "open_vehicle"]

log = logging.getLogger(__name__)

M = mavlink
T = TypeVar("T")
FORCE_ARM_MAGIC = 21196  # COMPONENT_ARM_DISARM param2: skip the pre-arm / in-air checks
NO_CHANGE = -1.0
FIRST_BATTERY = 1.0  # MAV_CMD_BATTERY_RESET param1 mask bit 0: battery instance 0
EARTH_RADIUS_M = 6_371_008.8
TEXT_HISTORY = 100


class Vehicle:
    """Commands, missions, telemetry and texts of the vehicle at the other end of `link`.

    `seed` makes the jitter of refusal backoffs reproducible.
    """

    def __init__(
        self,
        link: MavlinkLink,
        *,
        vehicle_id: str | None = None,
        frame: LocalFrame | None = None,
        battery_j: float | None = None,
        seed: int | None = None,
    ) -> None:
        self.link = link
        self.id = vehicle_id or f"system{link.target_system}"
        self.commands = CommandClient(link)
        self.missions = MissionClient(link)
        self.params = ParamClient(link)
        self._state = TelemetryState(self.id, frame=frame, battery_j=battery_j)
        self._modes = ModeWatch()
        self._feeds: set[Feed[Telemetry]] = set()
        self._text_feeds: set[Feed[StatusText]] = set()
        self._mode_feeds: set[Feed[ModeChange]] = set()
        self._texts: deque[StatusText] = deque(maxlen=TEXT_HISTORY)
        self._changed = asyncio.Event()
        self._rng = random.Random(seed)
        self._task: asyncio.Task[None] | None = None

    @property
    def flavour(self) -> Autopilot:
        return self.link.flavour

    @property
    def latest(self) -> Telemetry:
        """The telemetry as last reported (fields are None until first reported)."""
        return self._state.current

    @property
    def recent_status_texts(self) -> tuple[StatusText, ...]:
        """The last 100 texts the vehicle sent while this façade was open, oldest first."""
        return tuple(self._texts)

    @property
    def requested_mode(self) -> str | None:
        """The mode the bridge last asked for or implied (flavour's name), None before any."""
        return self._modes.requested

    @property
    def connected(self) -> bool:
        return self.link.state is LinkState.ACTIVE

    # Lifecycle ------------------------------------------------------------------------

    async def __aenter__(self) -> Vehicle:
        self._task = asyncio.create_task(self._run(), name=f"vehicle {self.id}")
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            await asyncio.wait({task})
        feeds: list[Feed[Any]] = [*self._feeds, *self._text_feeds, *self._mode_feeds]
        for feed in feeds:
            feed.end()

    async def _run(self) -> None:
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self._fold(), name=f"vehicle-telemetry {self.id}")
            tg.create_task(self._keep_texts(), name=f"vehicle-texts {self.id}")

    async def _fold(self) -> None:
        loop = asyncio.get_running_loop()
        async for msg in self.link.messages():
            mode_before = self._state.current.mode
            snapshot = self._state.update(msg)
            if snapshot is None:
                continue
            for feed in self._feeds:
                feed.put(snapshot)
            change = self._modes.change(mode_before, snapshot.mode, loop.time())
            if change is not None:
                log.log(
                    logging.INFO if change.requested else logging.WARNING,
                    "%s: mode %s -> %s%s",
                    self.id,
                    change.old,
                    change.new,
                    "" if change.requested else " (not requested)",
                )
                for mode_feed in self._mode_feeds:
                    mode_feed.put(change)
            self._changed.set()

    async def _keep_texts(self) -> None:
        async for text in self.link.status_texts():
            self._texts.append(text)
            for feed in self._text_feeds:
                feed.put(text)

    # What the vehicle reports -----------------------------------------------------------

    def telemetry(self) -> AsyncIterator[Telemetry]:
        """Every new snapshot from when iteration starts; ends when the vehicle closes."""
        return _iterate(self._feeds)

    def status_texts(self) -> AsyncIterator[StatusText]:
        """Every STATUSTEXT (chunks joined) from when iteration starts."""
        return _iterate(self._text_feeds)

    def mode_changes(self) -> AsyncIterator[ModeChange]:
        """Every mode change HEARTBEAT shows from when iteration starts, each labelled with
        whether the bridge asked for it (a failsafe RTL or LAND is `requested=False`)."""
        return _iterate(self._mode_feeds)

    async def wait_for(self, predicate: Callable[[Telemetry], bool], timeout: float) -> Telemetry:
        """The first snapshot (the current one included) satisfying `predicate`.

        TimeoutError after `timeout` s; waiting continues through a lost link.
        """
        async with asyncio.timeout(timeout):
            while not predicate(self.latest):
                self._changed.clear()
                await self._changed.wait()
        return self.latest

    # Arming and modes ---------------------------------------------------------------------

    async def arm(
        self,
        *,
        force: bool = False,
        timeout: float = 2.0,
        retries: int = 3,
        attempts: int = 3,
        backoff: Backoff = REFUSAL_BACKOFF,
    ) -> None:
        """MAV_CMD_COMPONENT_ARM_DISARM; `force` skips the autopilot's pre-arm checks.

        A refusal (TEMPORARILY_REJECTED, FAILED, DENIED) is asked again, `attempts` times in
        all, after `backoff`'s jittered delays (by default about 1 then 2 s).
        """
        params = (1.0, FORCE_ARM_MAGIC if force else 0.0)
        arm = M.MAV_CMD_COMPONENT_ARM_DISARM
        await self._persist(arm, params, timeout, retries, attempts, backoff)

    async def disarm(self, *, force: bool = False, timeout: float = 2.0, retries: int = 3) -> None:
        """Disarm; `force` disarms even in the air (the vehicle falls)."""
        params = (0.0, FORCE_ARM_MAGIC if force else 0.0)
        await self._long(M.MAV_CMD_COMPONENT_ARM_DISARM, params, timeout, retries)

    async def set_mode(
        self,
        mode: str,
        *,
        timeout: float = 2.0,
        retries: int = 3,
        attempts: int = 3,
        backoff: Backoff = REFUSAL_BACKOFF,
    ) -> None:
        """MAV_CMD_DO_SET_MODE with the flavour's number for `mode` (e.g. "GUIDED", "HOLD").

        ModeNotSupported if the autopilot has no such mode; refusals as `arm`.
        """
        await self.link.wait_heartbeat(timeout * (retries + 1))
        params = self.flavour.set_mode_params(mode)
        if params is None:
            raise ModeNotSupported(mode, self.flavour.name)
        self._modes.expect(self.flavour.canonical(mode))
        await self._persist(M.MAV_CMD_DO_SET_MODE, params, timeout, retries, attempts, backoff)

    async def hold(self, *, timeout: float = 2.0, retries: int = 3, attempts: int = 3) -> None:
        """Stop and hold position in the flavour's hold mode (LOITER, HOLD, AUTO.LOITER)."""
        await self.link.wait_heartbeat(timeout * (retries + 1))
        mode = self.flavour.hold_mode
        if mode is None:
            raise ModeNotSupported("HOLD", self.flavour.name)
        await self.set_mode(mode, timeout=timeout, retries=retries, attempts=attempts)

    async def start_mission(
        self,
        first: int | None = None,
        *,
        timeout: float = 2.0,
        retries: int = 3,
        attempts: int = 3,
        backoff: Backoff = REFUSAL_BACKOFF,
    ) -> None:
        """MAV_CMD_MISSION_START from item `first` (an index into the uploaded items), which
        puts the vehicle in AUTO; refusals as `arm`."""
        await self.link.wait_heartbeat(timeout * (retries + 1))
        params: tuple[float, ...] = ()
        if first is not None:
            seq = first + 1 if self.flavour.home_is_item_0 else first
            params = (float(seq), 0.0)
        self._modes.expect(self.flavour.known_mode("AUTO"))
        await self._persist(M.MAV_CMD_MISSION_START, params, timeout, retries, attempts, backoff)

    # Flying ---------------------------------------------------------------------------------

    async def takeoff(self, alt: float, *, timeout: float = 2.0, retries: int = 3) -> None:
        """MAV_CMD_NAV_TAKEOFF to `alt` metres above home (ArduCopter: armed, in GUIDED)."""
        params = (0.0, 0.0, 0.0, float("nan"), 0.0, 0.0, float(alt))
        await self._long(M.MAV_CMD_NAV_TAKEOFF, params, timeout, retries)

    async def land(self, *, timeout: float = 2.0, retries: int = 3) -> None:
        """MAV_CMD_NAV_LAND where the vehicle is (the flavour's LAND mode)."""
        await self.link.wait_heartbeat(timeout * (retries + 1))
        self._modes.expect(self.flavour.land_mode)
        params = (0.0, 0.0, 0.0, float("nan"), 0.0, 0.0, 0.0)
        await self._long(M.MAV_CMD_NAV_LAND, params, timeout, retries)

    async def land_at(
        self,
        lat: float,
        lon: float,
        *,
        tolerance_m: float = 2.0,
        settle_mps: float = 0.5,
        arrive_timeout: float = 180.0,
        timeout: float = 2.0,
        retries: int = 3,
    ) -> None:
        """Land at (lat, lon) degrees: fly there, then land.

        ArduCopter's NAV_LAND lands where the copter is, whatever position it carries (so
        does PX4's), so unless the flavour's NAV_LAND goes there itself
        (`Autopilot.land_flies_to_position`) the vehicle first flies there (`fly_to`, at its
        altitude) and lands once its telemetry has it within `tolerance_m` and slower than
        `settle_mps`. CommandNotConfirmed if it is not there within `arrive_timeout` s (it
        is left flying there in GUIDED). Needs the façade open (`async with`).
        """
        await self.link.wait_heartbeat(timeout * (retries + 1))
        if not self.flavour.land_flies_to_position:
            await self.fly_to(
                lat,
                lon,
                tolerance_m=tolerance_m,
                settle_mps=settle_mps,
                arrive_timeout=arrive_timeout,
                timeout=timeout,
                retries=retries,
            )
        self._modes.expect(self.flavour.land_mode)
        params = (0.0, 0.0, 0.0, float("nan"), lat, lon, 0.0)
        await self._long(M.MAV_CMD_NAV_LAND, params, timeout, retries)

    async def fly_to(
        self,
        lat: float,
        lon: float,
        alt: float | None = None,
        *,
        tolerance_m: float = 2.0,
        settle_mps: float = 0.5,
        arrive_timeout: float = 180.0,
        timeout: float = 2.0,
        retries: int = 3,
    ) -> Telemetry:
        """`goto` (lat, lon) at `alt` m above home (None: the altitude it flies at now) and
        wait until telemetry has it within `tolerance_m` of the point and slower than
        `settle_mps`; the snapshot that showed it. CommandNotConfirmed after `arrive_timeout`
        s. Needs the façade open (`async with`)."""
        if alt is None:
            try:
                here = await self.wait_for(lambda t: t.relative_alt is not None, arrive_timeout)
            except TimeoutError as exc:
                raise CommandNotConfirmed(f"{self.id}: no position reported") from exc
            alt = here.relative_alt or 0.0
        await self.goto(lat, lon, alt, timeout=timeout, retries=retries)

        def arrived(t: Telemetry) -> bool:
            d = _distance_m(t.lat, t.lon, lat, lon)
            return d <= tolerance_m and (t.ground_speed_mps or 0.0) <= settle_mps

        try:
            return await self.wait_for(arrived, arrive_timeout)
        except TimeoutError as exc:
            t = self.latest
            raise CommandNotConfirmed(
                f"{self.id}: not within {tolerance_m:g} m of ({lat:.7f}, {lon:.7f}) below "
                f"{settle_mps:g} m/s after {arrive_timeout:g} s (last "
                f"{_distance_m(t.lat, t.lon, lat, lon):.1f} m away at "
                f"{t.ground_speed_mps or 0.0:.1f} m/s)"
            ) from exc

    async def goto(
        self,
        lat: float,
        lon: float,
        alt: float,
        *,
        speed_mps: float = NO_CHANGE,
        timeout: float = 2.0,
        retries: int = 3,
    ) -> None:
        """MAV_CMD_DO_REPOSITION (COMMAND_INT, degE7) to `alt` m above home; it switches to
        GUIDED (MAV_DO_REPOSITION_FLAGS_CHANGE_MODE)."""
        self._modes.expect(self.flavour.known_mode("GUIDED"))
        params = (speed_mps, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0.0, float("nan"))
        await self.commands.send_int(
            M.MAV_CMD_DO_REPOSITION,
            params,
            frame=MavFrame.GLOBAL_RELATIVE_ALT_INT,
            lat=lat,
            lon=lon,
            alt=alt,
            timeout=timeout,
            retries=retries,
        )

    async def return_to_launch(self, *, timeout: float = 2.0, retries: int = 3) -> None:
        self._modes.expect(self.flavour.rtl_mode)
        await self._long(M.MAV_CMD_NAV_RETURN_TO_LAUNCH, (), timeout, retries)

    async def change_speed(
        self, speed_mps: float, *, ground: bool = True, timeout: float = 2.0, retries: int = 3
    ) -> None:
        """MAV_CMD_DO_CHANGE_SPEED (ground speed by default; throttle unchanged)."""
        kind = M.SPEED_TYPE_GROUNDSPEED if ground else M.SPEED_TYPE_AIRSPEED
        params = (float(kind), float(speed_mps), NO_CHANGE)
        await self._long(M.MAV_CMD_DO_CHANGE_SPEED, params, timeout, retries)

    # Battery, parameters, pre-flight ------------------------------------------------------------

    async def set_battery_remaining(
        self,
        percent: float,
        *,
        confirm_timeout: float = 10.0,
        timeout: float = 2.0,
        retries: int = 3,
    ) -> Telemetry:
        """Set battery 0's state of charge to `percent` (MAV_CMD_BATTERY_RESET, mask 1), as
        confirmed by BATTERY_STATUS: battery_remaining within 1 % and, with the fleet's
        capacity, energy_consumed at (100 - `percent`) % of it; the snapshot that showed it.

        The ACK confirms nothing (SITL acknowledges a mask that selects no battery), so
        CommandNotConfirmed if telemetry does not show it within `confirm_timeout` s.
        """
        if not 0.0 <= percent <= 100.0:
            raise ValueError(f"percent: must be in [0, 100], got {percent}")
        await self._long(M.MAV_CMD_BATTERY_RESET, (FIRST_BATTERY, float(percent)), timeout, retries)
        capacity = self._state.battery_j

        def shows(t: Telemetry) -> bool:
            b = t.battery
            if b.remaining_pct is None or abs(b.remaining_pct - percent) > 1.0:
                return False
            if capacity is None or b.energy_j is None:
                return True
            # energy_consumed is whole hJ and battery_remaining whole %: 1 % and 1 hJ of slack.
            return abs(b.energy_j - capacity * percent / 100.0) <= 0.01 * capacity + 100.0

        try:
            return await self.wait_for(shows, confirm_timeout)
        except TimeoutError as exc:
            b = self.latest.battery
            raise CommandNotConfirmed(
                f"{self.id}: battery not at {percent:g} % after {confirm_timeout:g} s "
                f"(BATTERY_STATUS: {b.remaining_pct} %, {b.energy_j} J)"
            ) from exc

    async def read_params(
        self, names: Iterable[str], *, timeout: float = 1.0, retries: int = 2
    ) -> Params:
        """Parameters by name (PARAM_REQUEST_READ); names the vehicle lacks are `missing`."""
        return await self.params.read(names, timeout=timeout, retries=retries)

    async def preflight(
        self, facts: MissionFacts, *, timeout: float = 5.0, param_timeout: float = 1.0
    ) -> PreflightReport:
        """The pre-flight report from the latest telemetry (waiting up to `timeout` s for GPS,
        EKF and battery to be reported) and the parameters `preflight` judges."""
        params = await self.read_params(_preflight_params(facts.kind), timeout=param_timeout)
        with contextlib.suppress(TimeoutError):
            await self.wait_for(
                lambda t: None not in (t.gps_fix_type, t.ekf_flags, t.battery.voltage_v),
                timeout,
            )
        return build_report(self.id, self.latest, params, facts, self.recent_status_texts)

    # Missions -------------------------------------------------------------------------------

    async def upload_mission(
        self,
        items: Sequence[MissionItem],
        *,
        item_timeout: float = 1.0,
        retries: int = 5,
        verify: bool = True,
    ) -> None:
        """Replace the mission (without a home item; see `MissionClient.upload`)."""
        await self.missions.upload(items, item_timeout=item_timeout, retries=retries, verify=verify)

    async def download_mission(
        self, *, item_timeout: float = 1.0, retries: int = 5
    ) -> list[MissionItem]:
        return await self.missions.download(item_timeout=item_timeout, retries=retries)

    # Helpers --------------------------------------------------------------------------------

    async def _long(
        self, command: int, params: Sequence[float], timeout: float, retries: int
    ) -> CommandAck:
        return await self.commands.send_long(command, params, timeout=timeout, retries=retries)

    async def _persist(
        self,
        command: int,
        params: Sequence[float],
        timeout: float,
        retries: int,
        attempts: int,
        backoff: Backoff,
    ) -> CommandAck:
        return await retry_refusals(
            lambda: self._long(command, params, timeout, retries),
            attempts=attempts,
            backoff=backoff,
            rng=self._rng,
        )


async def _iterate(feeds: set[Feed[T]]) -> AsyncIterator[T]:
    feed: Feed[T] = Feed(1000)
    feeds.add(feed)
    try:
        async for item in feed:
            yield item
    finally:
        feeds.discard(feed)


def _distance_m(lat: float | None, lon: float | None, lat2: float, lon2: float) -> float:
    """Great-circle distance (haversine); infinite while the position is unknown."""
    if lat is None or lon is None:
        return math.inf
    p1, p2 = math.radians(lat), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon)
    h = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * EARTH_RADIUS_M * math.asin(math.sqrt(h))


@contextlib.asynccontextmanager
async def open_vehicle(
    config: FleetConfig,
    vehicle_id: str,
    *,
    connection: str | None = None,
    **link_options: Any,
) -> AsyncIterator[Vehicle]:
    """A link to the fleet file's vehicle and its `Vehicle`, closed together on exit.

    `connection` overrides the fleet file's; `link_options` go to `MavlinkLink`.
    """
    v = config.vehicle(vehicle_id)
    frame = LocalFrame(config.origin.lat, config.origin.lon, config.origin.alt)
    link = MavlinkLink(connection or config.connection(v), config.system_id(v), **link_options)
    async with (
        link,
        Vehicle(link, vehicle_id=v.id, frame=frame, battery_j=v.battery_j) as vehicle,
    ):
        yield vehicle
