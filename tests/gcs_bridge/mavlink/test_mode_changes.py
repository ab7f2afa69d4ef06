"""Mode changes are labelled: asked for by the bridge, or made by the autopilot (a failsafe)."""

from __future__ import annotations

import asyncio

import pytest

from gcs_bridge.mavlink import ModeChange, StatusText, Vehicle, open_vehicle
from gcs_bridge.mavlink.modes import ModeWatch
from sitl_mock import Failsafe, FaultConfig, MockFleet
from tests.gcs_bridge.mavlink.helpers import square
from vehicle_models.fleet import FleetConfig

pytestmark = pytest.mark.timeout(40)


def test_the_first_mode_heard_is_no_change() -> None:
    """UNKNOWN -> X (the first HEARTBEAT) and X -> X are not changes; X -> Y is, labelled."""
    watch = ModeWatch()
    assert watch.change("UNKNOWN", "STABILIZE", 0.0) is None
    assert watch.change("STABILIZE", "STABILIZE", 1.0) is None
    watch.expect("GUIDED")
    assert watch.change("STABILIZE", "GUIDED", 2.0) == ModeChange("STABILIZE", "GUIDED", True, 2.0)
    assert watch.change("GUIDED", "RTL", 3.0) == ModeChange("GUIDED", "RTL", False, 3.0)


async def until_unrequested(uav: Vehicle, timeout: float) -> list[ModeChange]:
    """The mode changes up to and including the first the bridge did not ask for."""
    out: list[ModeChange] = []
    async with asyncio.timeout(timeout):
        async for change in uav.mode_changes():
            out.append(change)
            if not change.requested:
                return out
    return out


async def test_a_failsafe_rtl_is_reported_as_not_requested(mavlink_fleet: FleetConfig) -> None:
    """GUIDED and AUTO (MISSION_START) are the bridge's; the failsafe's RTL is not, and the
    vehicle says why in a STATUSTEXT ("GCS Failsafe", as ArduCopter 4.5.7)."""
    async with (
        MockFleet(mavlink_fleet, speedup=20, base_port=0) as fleet,
        open_vehicle(mavlink_fleet, "uav1", connection=fleet.connection("uav1")) as uav,
    ):
        start = await uav.wait_for(lambda t: t.x is not None, timeout=5)
        assert start.x is not None and start.y is not None
        await uav.upload_mission(square(mavlink_fleet, (start.x, start.y)))
        watcher = asyncio.create_task(until_unrequested(uav, timeout=20))
        texts: list[StatusText] = []

        async def listen() -> None:
            async for text in uav.status_texts():
                texts.append(text)

        listener = asyncio.create_task(listen())
        await uav.set_mode("GUIDED")
        await uav.arm()
        await uav.start_mission()
        at = fleet.world.t + 5.0  # in the climb
        fleet.set_faults("uav1", FaultConfig(failsafes=(Failsafe(at_s=at, mode="RTL"),)))
        changes = await watcher
        listener.cancel()
        assert fleet.world.t >= at
    # HEARTBEAT comes at 1 Hz: GUIDED may be over before one shows it; AUTO is seen.
    assert [c.new for c in changes if c.requested][-1:] == ["AUTO"]
    assert (changes[-1].old, changes[-1].new, changes[-1].requested) == ("AUTO", "RTL", False)
    assert uav.requested_mode == "AUTO"
    failsafe = next(t for t in texts if "Failsafe" in t.text)
    assert failsafe.text == "GCS Failsafe" and failsafe.is_warning
    assert abs(failsafe.t - changes[-1].t) < 1.0


async def test_a_failsafe_land_of_a_rover_is_refused_at_start(mavlink_fleet: FleetConfig) -> None:
    """A failsafe into a mode the vehicle lacks (a rover's LAND) is a configuration error."""
    faults = {"ugv1": FaultConfig(failsafes=(Failsafe(at_s=1.0, mode="LAND"),))}
    with pytest.raises(ValueError, match="ugv1: failsafe mode 'LAND'"):
        MockFleet(mavlink_fleet, base_port=0, faults=faults)
