"""From telemetry to the executed record's samples."""

from __future__ import annotations

from dataclasses import replace

from gcs_bridge.mavlink import BatteryState, Telemetry
from tests.gcs_bridge.helpers import tel
from vehicle_models.fleet import FleetConfig


def test_the_record_closes_with_a_sample_after_the_mission_ends(mavlink_fleet: FleetConfig):
    """Samples are taken at most every 0.5 s; at the end each vehicle gives one more, from a
    battery report sent after the end, however soon it comes (the last site can be reached
    between two samples)."""
    import asyncio

    from gcs_bridge.publishing.mqtt import NullPublisher
    from gcs_bridge.session import LiveState
    from planner.model.world import World
    from vehicle_models.geo import LocalFrame

    frame = LocalFrame(mavlink_fleet.origin.lat, mavlink_fleet.origin.lon, 0.0)
    vids = [v.id for v in mavlink_fleet.vehicles]

    def report(t: float, energy: float) -> dict[str, Telemetry]:
        battery = BatteryState(energy_j=energy)
        return {v: replace(tel(v, 1000.0 + t, 13400.0, t=t), battery=battery) for v in vids}

    async def run() -> LiveState:
        hub = LiveState(mavlink_fleet, World.from_fleet(mavlink_fleet), frame, 1.0, NullPublisher())
        hub.telemetry.latest = report(0.0, 1000.0)
        hub.telemetry.clock.start(hub.telemetry.latest)
        for t, e in ((10.0, 900.0), (10.2, 899.0)):
            for v, snap in report(t, e).items():
                hub.update(v, snap)
        closing = asyncio.create_task(hub.sampler.final_samples(5.0))
        await asyncio.sleep(0)
        for v, snap in report(10.3, 898.0).items():
            hub.update(v, snap)
        await asyncio.wait_for(closing, 2.0)
        return hub

    hub = asyncio.run(run())
    for v in vids:
        assert [s.t for s in hub.recorder.samples(v)][-2:] == [10.0, 10.3]


def test_a_record_sample_is_timed_by_its_position_not_by_the_latest_clock(
    mavlink_fleet: FleetConfig,
):
    """With GLOBAL_POSITION_INT lost and SYSTEM_TIME still arriving, the position in hand is
    older than the clock: pairing it with the clock would make the record fly faster."""
    from gcs_bridge.publishing.mqtt import NullPublisher
    from gcs_bridge.session import LiveState
    from planner.model.world import World
    from vehicle_models.geo import LocalFrame

    frame = LocalFrame(mavlink_fleet.origin.lat, mavlink_fleet.origin.lon, 0.0)
    hub = LiveState(mavlink_fleet, World.from_fleet(mavlink_fleet), frame, 1.0, NullPublisher())
    hub.telemetry.latest = {v.id: tel(v.id, 1010.0, 13400.0, t=0.0) for v in mavlink_fleet.vehicles}
    hub.telemetry.clock.start(hub.telemetry.latest)
    stale = replace(
        tel("uav1", 1100.0, 13400.0, air=True, t=12.0),
        position_time_s=10.0,
        battery=BatteryState(energy_j=900.0),
    )
    hub.update("uav1", stale)
    assert [s.t for s in hub.recorder.samples("uav1")][-1] == 10.0
