"""CommandClient and the Vehicle façade: ACKs, retries, typed errors, a flight end to end."""

from __future__ import annotations

import asyncio
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_bridge.mavlink import (
    CommandClient,
    CommandRejected,
    CommandTimeout,
    LandedState,
    LinkLost,
    MavlinkLink,
    MavResult,
    ModeNotSupported,
    Vehicle,
    open_vehicle,
)
from sitl_mock import MockFleet
from tests.gcs_bridge.mavlink.helpers import FakeVehicle, fake_vehicle, square
from vehicle_models.fleet import FleetConfig

pytestmark = pytest.mark.timeout(40)

M = mavlink
MAV_CMD_DO_SET_SERVO = 183


def ack_after(n_ignored: int, result: int = 0, in_progress: bool = False) -> Any:
    """A vehicle that ignores the first `n_ignored` of each command, then ACKs it (optionally
    first saying IN_PROGRESS)."""
    seen: dict[int, int] = {}

    def handler(fake: FakeVehicle, msg: Any) -> None:
        if msg.get_type() not in ("COMMAND_LONG", "COMMAND_INT"):
            return
        seen[msg.command] = seen.get(msg.command, 0) + 1
        if seen[msg.command] <= n_ignored:
            return
        ts, tc = msg.get_srcSystem(), msg.get_srcComponent()
        if in_progress:
            fake.send(M.MAVLink_command_ack_message(msg.command, 5, 50, 0, ts, tc))
        fake.send(M.MAVLink_command_ack_message(msg.command, result, 0, 0, ts, tc))

    return handler


async def test_unsupported_command_is_rejected_unsupported(mavlink_fleet: FleetConfig) -> None:
    """A command the autopilot does not know raises CommandRejected(command, UNSUPPORTED)."""
    async with (
        MockFleet(mavlink_fleet, speedup=20, base_port=0) as fleet,
        MavlinkLink(fleet.connection("uav1"), 1) as link,
    ):
        await link.wait_heartbeat(5)
        with pytest.raises(CommandRejected) as info:
            await CommandClient(link).send_long(MAV_CMD_DO_SET_SERVO, (9, 1500))
        assert info.value.command == MAV_CMD_DO_SET_SERVO
        assert info.value.result == MavResult.UNSUPPORTED


async def test_retries_increment_confirmation() -> None:
    """Unanswered attempts are resent with confirmation 0, 1, 2...; the third ACK succeeds."""
    async with (
        fake_vehicle(handler=ack_after(2)) as fake,
        MavlinkLink(fake.connection, 1) as link,
    ):
        ack = await CommandClient(link).send_long(400, (1,), timeout=0.2, retries=3)
        assert ack.result == MavResult.ACCEPTED
        assert [m.confirmation for m in fake.of_type("COMMAND_LONG") if m.command == 400] == [
            0,
            1,
            2,
        ]


async def test_no_ack_is_a_timeout_after_every_attempt() -> None:
    """A vehicle that never ACKs gets 1 + retries attempts, then CommandTimeout."""
    async with fake_vehicle() as fake, MavlinkLink(fake.connection, 1) as link:
        with pytest.raises(CommandTimeout) as info:
            await CommandClient(link).send_long(400, (1,), timeout=0.1, retries=2)
        assert info.value.attempts == 3
        assert len([m for m in fake.of_type("COMMAND_LONG") if m.command == 400]) == 3


async def test_in_progress_waits_without_resending() -> None:
    """IN_PROGRESS then ACCEPTED is one attempt that succeeds."""
    async with (
        fake_vehicle(handler=ack_after(0, in_progress=True)) as fake,
        MavlinkLink(fake.connection, 1) as link,
    ):
        await CommandClient(link).send_int(192, (), lat=39.5, lon=-76.7, alt=20, timeout=0.5)
        sent = fake.of_type("COMMAND_INT")
        assert len(sent) == 1 and sent[0].x == 395000000 and sent[0].y == -767000000


async def test_denied_is_rejected_not_retried() -> None:
    """A DENIED ack raises CommandRejected at once; the command is not sent again."""
    async with (
        fake_vehicle(handler=ack_after(0, result=MavResult.DENIED)) as fake,
        MavlinkLink(fake.connection, 1) as link,
    ):
        with pytest.raises(CommandRejected) as info:
            await CommandClient(link).send_long(400, (1,), retries=3)
        assert info.value.result == MavResult.DENIED
        assert len([m for m in fake.of_type("COMMAND_LONG") if m.command == 400]) == 1


async def test_link_loss_while_waiting_raises_link_lost() -> None:
    """A vehicle that goes silent after the command makes it LinkLost, not CommandTimeout."""

    def go_quiet(fake: FakeVehicle, msg: Any) -> None:
        if msg.get_type() == "COMMAND_LONG":
            fake.heartbeats_on = False

    async with (
        fake_vehicle(handler=go_quiet) as fake,
        MavlinkLink(fake.connection, 1, heartbeat_timeout=0.5, rates_hz=None) as link,
    ):
        await link.wait_heartbeat(2)
        with pytest.raises(LinkLost):
            await CommandClient(link).send_long(400, (1,), timeout=5.0, retries=0)


async def test_rover_has_no_land_mode_but_holds(mavlink_fleet: FleetConfig) -> None:
    """set_mode maps names through the flavour: a rover has no LAND, and hold() is HOLD."""
    async with (
        MockFleet(mavlink_fleet, speedup=20, base_port=0) as fleet,
        open_vehicle(mavlink_fleet, "ugv1", connection=fleet.connection("ugv1")) as ugv,
    ):
        with pytest.raises(ModeNotSupported):
            await ugv.set_mode("LAND")
        await ugv.set_mode("GUIDED")
        assert fleet.autopilots["ugv1"].custom_mode == 15
        await ugv.hold()
        assert fleet.autopilots["ugv1"].custom_mode == 4
        await ugv.wait_for(lambda t: t.mode == "HOLD", timeout=5)


async def test_copter_flies_a_mission_through_the_facade(mavlink_fleet: FleetConfig) -> None:
    """GUIDED, arm, AUTO, start: the copter takes off, flies every item, lands and disarms."""
    async with (
        MockFleet(mavlink_fleet, speedup=50, base_port=0) as fleet,
        open_vehicle(mavlink_fleet, "uav1", connection=fleet.connection("uav1")) as uav,
    ):
        start = await uav.wait_for(lambda t: t.x is not None, timeout=5)
        assert start.x is not None and start.y is not None
        items = square(mavlink_fleet, (start.x, start.y))
        await uav.upload_mission(items)
        await uav.set_mode("GUIDED")
        await uav.arm()
        await uav.set_mode("AUTO")
        await uav.change_speed(12.0)
        await uav.start_mission()
        flying = await uav.wait_for(lambda t: (t.relative_alt or 0) > 10, timeout=10)
        assert flying.armed and flying.mode == "AUTO"
        done = await uav.wait_for(
            lambda t: not t.armed and t.landed_state is LandedState.ON_GROUND, timeout=20
        )
        assert done.mission_item_reached == len(items) - 1
        world = fleet.world.vehicles["uav1"]
        assert abs(world.x - (start.x + 150)) < 1 and abs(world.y - (start.y + 150)) < 1


async def test_guided_takeoff_and_land_at(mavlink_fleet: FleetConfig) -> None:
    """takeoff() climbs in GUIDED; land_at() flies to the point and lands there."""
    async with (
        MockFleet(mavlink_fleet, speedup=50, base_port=0) as fleet,
        open_vehicle(mavlink_fleet, "uav2", connection=fleet.connection("uav2")) as uav,
    ):
        start = await uav.wait_for(lambda t: t.lat is not None, timeout=5)
        assert start.lat is not None and start.lon is not None
        await uav.set_mode("GUIDED")
        await uav.arm()
        await uav.takeoff(15.0)
        await uav.wait_for(lambda t: (t.relative_alt or 0) > 14, timeout=10)
        await uav.land_at(start.lat + 0.001, start.lon)
        done = await uav.wait_for(lambda t: not t.armed, timeout=20)
        assert done.lat == pytest.approx(start.lat + 0.001, abs=1e-5)
        assert done.mode == "LAND"


async def test_vehicle_without_a_context_has_no_telemetry_task() -> None:
    """A Vehicle outside its context still sends commands (and has an empty snapshot)."""
    async with (
        fake_vehicle(handler=ack_after(0)) as fake,
        MavlinkLink(fake.connection, 1) as link,
    ):
        v = Vehicle(link, vehicle_id="x")
        await v.arm(timeout=0.5)
        assert v.latest.vehicle_id == "x" and v.latest.lat is None


async def test_in_progress_for_ever_is_a_timeout() -> None:
    """A vehicle that says IN_PROGRESS and never finishes: CommandTimeout after
    `progress_timeout`, not a wait without end."""

    def forever(fake: FakeVehicle, msg: Any) -> None:
        if msg.get_type() == "COMMAND_LONG":
            ts, tc = msg.get_srcSystem(), msg.get_srcComponent()
            fake.send(M.MAVLink_command_ack_message(msg.command, 5, 10, 0, ts, tc))

    async def nag(fake: FakeVehicle) -> None:
        while True:
            await asyncio.sleep(0.05)
            fake.send(M.MAVLink_command_ack_message(400, 5, 10, 0, 255, 190))

    async with fake_vehicle(handler=forever) as fake, MavlinkLink(fake.connection, 1) as link:
        nagging = asyncio.create_task(nag(fake))
        with pytest.raises(CommandTimeout, match=r"still IN_PROGRESS after 0\.5 s"):
            await CommandClient(link).send_long(400, (1,), timeout=0.2, progress_timeout=0.5)
        nagging.cancel()
