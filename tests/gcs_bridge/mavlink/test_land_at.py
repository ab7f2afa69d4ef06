"""land_at lands at the point: NAV_LAND alone lands in place on ArduCopter (and the mock)."""

from __future__ import annotations

import math

import pytest

from gcs_bridge.mavlink import CommandNotConfirmed, LandedState, open_vehicle
from sitl_mock import MockFleet
from vehicle_models.fleet import FleetConfig

pytestmark = pytest.mark.timeout(40)


async def test_land_at_a_point_300_m_away_lands_there(mavlink_fleet: FleetConfig) -> None:
    """From a 30 m hover, land_at 300 m away: flown there in GUIDED, landed within 2 m."""
    async with (
        MockFleet(mavlink_fleet, speedup=50, base_port=0) as fleet,
        open_vehicle(mavlink_fleet, "uav1", connection=fleet.connection("uav1")) as uav,
    ):
        await uav.wait_for(lambda t: t.x is not None, timeout=5)
        await uav.set_mode("GUIDED")
        await uav.arm()
        await uav.takeoff(30.0)
        start = await uav.wait_for(lambda t: (t.relative_alt or 0) > 29.5, timeout=10)
        assert start.x is not None and start.y is not None
        target = (start.x + 180.0, start.y + 240.0)  # 300 m
        lat, lon, _ = fleet.frame.to_geodetic(*target)
        await uav.land_at(lat, lon)
        done = await uav.wait_for(
            lambda t: not t.armed and t.landed_state is LandedState.ON_GROUND, timeout=20
        )
        assert done.mode == "LAND"
    v = fleet.world.vehicles["uav1"]
    assert math.dist((v.x, v.y), target) < 2.0


async def test_not_getting_there_in_time_is_not_confirmed(mavlink_fleet: FleetConfig) -> None:
    """A point too far for `arrive_timeout`: CommandNotConfirmed saying how far it still is,
    and no landing."""
    async with (
        MockFleet(mavlink_fleet, speedup=10, base_port=0) as fleet,
        open_vehicle(mavlink_fleet, "uav1", connection=fleet.connection("uav1")) as uav,
    ):
        start = await uav.wait_for(lambda t: t.x is not None, timeout=5)
        assert start.x is not None and start.y is not None
        await uav.set_mode("GUIDED")
        await uav.arm()
        await uav.takeoff(10.0)
        await uav.wait_for(lambda t: (t.relative_alt or 0) > 9.5, timeout=10)
        lat, lon, _ = fleet.frame.to_geodetic(start.x + 5000.0, start.y)
        with pytest.raises(CommandNotConfirmed, match=r"not within 2 m .* after 0.5 s \(last"):
            await uav.land_at(lat, lon, arrive_timeout=0.5)
        assert fleet.autopilots["uav1"].mode_name == "GUIDED"
