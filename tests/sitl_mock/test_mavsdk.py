"""MAVSDK-Python 4 (native binding) as an independent client of the mock over TCP."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from typing import Any, TypeVar

import pytest

from sitl_mock import MockFleet
from tests.sitl_mock.helpers import fleet_config, ugv
from vehicle_models.power import UavPowerCurve

mavsdk_asyncio = pytest.importorskip("mavsdk.asyncio", reason="mavsdk>=4 is not installed")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, Vehicle  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import LandedState, TelemetryAsync  # noqa: E402

pytestmark = pytest.mark.timeout(90)

T = TypeVar("T")


async def first(stream: AsyncIterator[T], where: Any = lambda x: True, timeout: float = 20.0) -> T:
    """The first item of a MAVSDK subscription that satisfies `where`."""
    async with asyncio.timeout(timeout):
        async for item in stream:
            if where(item):
                return item
    raise AssertionError("subscription ended")


async def connect(fleet: MockFleet, vehicle_id: str, sdk: Mavsdk) -> Any:
    host, port = fleet.address(vehicle_id)
    await sdk.add_any_connection(f"tcpout://{host}:{port}")
    system = await sdk.first_autopilot(timeout_s=10.0)
    assert system is not None, "MAVSDK found no autopilot"
    return system


def gcs() -> Mavsdk:
    return Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))


async def test_mavsdk_flies_a_mission_and_reads_telemetry() -> None:
    """MAVSDK uploads with mission_raw, arms, starts, and follows the flight to its landing."""
    async with MockFleet(fleet_config(), speedup=20, base_port=0) as fleet, gcs() as sdk:
        system = await connect(fleet, "uav1", sdk)
        assert await system.get_system_id() == 1
        mission, tel, action = MissionRawAsync(system), TelemetryAsync(system), ActionAsync(system)
        lat, lon, _ = fleet.frame.to_geodetic(1300.0, 1000.0)
        la, lo = round(lat * 1e7), round(lon * 1e7)
        items = [
            MissionItem(0, 0, 16, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0),  # home placeholder (ArduPilot)
            MissionItem(1, 6, 22, 0, 1, 0, 0, 0, 0, 0, 0, 20, 0),
            MissionItem(2, 6, 16, 0, 1, 0, 0, 0, 0, la, lo, 20, 0),
            MissionItem(3, 6, 21, 0, 1, 0, 0, 0, 0, la, lo, 0, 0),
        ]
        await mission.upload_mission(items)
        downloaded = await mission.download_mission()
        assert [i.command for i in downloaded] == [16, 22, 16, 21]

        position = await first(tel.subscribe_position())
        assert position.latitude_deg == pytest.approx(fleet.autopilots["uav1"].home[0], abs=1e-6)
        battery = await first(tel.subscribe_battery())
        assert battery.remaining_percent == pytest.approx(100.0)
        assert battery.voltage_v == pytest.approx(25.2, abs=0.01)

        await action.arm()
        await mission.start_mission()
        await first(tel.subscribe_landed_state(), lambda s: s == LandedState.IN_AIR)
        progress = await first(mission.subscribe_mission_progress(), lambda p: p.current == 3)
        assert progress.total == 4
        await first(tel.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 30)
        await first(tel.subscribe_armed(), lambda armed: not armed)
        landed = await first(tel.subscribe_position(), lambda p: p.relative_altitude_m < 0.1)
        assert landed.longitude_deg == pytest.approx(lon, abs=1e-6)
        used = await first(tel.subscribe_battery(), lambda b: b.remaining_percent < 100.0)
        # Energy spent: at least the 300 m leg at 16 m/s, at Pe_a(16).
        spent_j = (100.0 - used.remaining_percent) / 100.0 * 287700
        assert spent_j >= UavPowerCurve().power_w(16.0) * 300 / 16 * 0.9


async def test_mavsdk_sees_the_rover_as_a_ground_rover() -> None:
    """A UGV identifies itself as a ground rover, with its own system id."""
    cfg = fleet_config(vehicles=[ugv("ugv1", {"x": 0, "y": 0}, system_id=7)])
    async with MockFleet(cfg, speedup=5, base_port=0) as fleet, gcs() as sdk:
        system = await connect(fleet, "ugv1", sdk)
        assert await system.get_system_id() == 7
        assert await system.vehicle_type() == Vehicle.ROVER
        battery = await first(TelemetryAsync(system).subscribe_battery())
        assert battery.voltage_v == pytest.approx(54.6, abs=0.05)  # a full 13S Li-ion pack
