"""Refusals are asked again with a jittered exponential backoff; lost ACKs stay `retries`."""

from __future__ import annotations

import itertools
import random
import time
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_bridge.mavlink import (
    Backoff,
    CommandRejected,
    CommandTimeout,
    MavlinkLink,
    MavResult,
    Vehicle,
    open_vehicle,
    retry_refusals,
)
from sitl_mock import FaultConfig, MockFleet
from tests.gcs_bridge.mavlink.helpers import FakeVehicle, fake_vehicle
from vehicle_models.fleet import FleetConfig

pytestmark = pytest.mark.timeout(40)

M = mavlink
ARM = M.MAV_CMD_COMPONENT_ARM_DISARM
FAST = Backoff(initial_s=0.05, max_s=0.2, factor=2.0, jitter=0.5)


def refuse_first(n: int, result: int = MavResult.TEMPORARILY_REJECTED) -> Any:
    """A vehicle that refuses each command `n` times (saying why), then accepts it."""
    seen: dict[int, int] = {}

    def handler(fake: FakeVehicle, msg: Any) -> None:
        if msg.get_type() != "COMMAND_LONG":
            return
        seen[msg.command] = seen.get(msg.command, 0) + 1
        ts, tc = msg.get_srcSystem(), msg.get_srcComponent()
        answer = result if seen[msg.command] <= n else MavResult.ACCEPTED
        fake.send(M.MAVLink_command_ack_message(msg.command, answer, 0, 0, ts, tc))
        if answer != MavResult.ACCEPTED:
            why = f"PreArm: not yet ({seen[msg.command]})".encode()
            fake.send(M.MAVLink_statustext_message(M.MAV_SEVERITY_CRITICAL, why))

    return handler


def sent(fake: FakeVehicle, command: int) -> list[Any]:
    return [m for m in fake.of_type("COMMAND_LONG") if m.command == command]


async def test_backoff_grows_and_jitters_within_its_bounds() -> None:
    """retry_refusals sleeps Backoff.delay(n): base * factor**n, minus up to `jitter` of it."""
    calls: list[float] = []

    async def refuse() -> None:
        calls.append(time.monotonic())
        raise CommandRejected(ARM, MavResult.FAILED, "Arm: no")

    backoff = Backoff(initial_s=0.1, max_s=0.4, factor=2.0, jitter=0.5)
    with pytest.raises(CommandRejected, match=r"\(Arm: no\)"):
        await retry_refusals(refuse, attempts=4, backoff=backoff, rng=random.Random(1))
    gaps = [b - a for a, b in itertools.pairwise(calls)]
    for gap, base in zip(gaps, (0.1, 0.2, 0.4), strict=True):
        assert 0.5 * base - 0.01 <= gap <= base + 0.1


@pytest.mark.parametrize("result", [MavResult.TEMPORARILY_REJECTED, MavResult.FAILED])
async def test_arm_is_asked_again_until_the_vehicle_accepts(result: int) -> None:
    """Two refusals, then ACCEPTED: arm() succeeds on its third attempt."""
    async with (
        fake_vehicle(handler=refuse_first(2, result)) as fake,
        MavlinkLink(fake.connection, 1) as link,
    ):
        await Vehicle(link, seed=1).arm(attempts=3, backoff=FAST, timeout=0.5)
        assert len(sent(fake, ARM)) == 3


async def test_the_last_refusal_is_raised_after_the_last_attempt() -> None:
    """A vehicle that keeps refusing: `attempts` commands, then CommandRejected with the last
    reason it gave."""
    async with (
        fake_vehicle(handler=refuse_first(10, MavResult.DENIED)) as fake,
        MavlinkLink(fake.connection, 1) as link,
    ):
        with pytest.raises(CommandRejected) as info:
            await Vehicle(link).set_mode("GUIDED", attempts=3, backoff=FAST, timeout=0.5)
        assert len(sent(fake, M.MAV_CMD_DO_SET_MODE)) == 3
    assert info.value.result == MavResult.DENIED and info.value.reason == "PreArm: not yet (3)"


async def test_unsupported_is_not_asked_again() -> None:
    """UNSUPPORTED will not change: raised at once, one command sent."""
    async with (
        fake_vehicle(handler=refuse_first(10, MavResult.UNSUPPORTED)) as fake,
        MavlinkLink(fake.connection, 1) as link,
    ):
        with pytest.raises(CommandRejected):
            await Vehicle(link).start_mission(attempts=5, backoff=FAST, timeout=0.5)
        assert len(sent(fake, M.MAV_CMD_MISSION_START)) == 1


async def test_lost_acks_are_retries_not_attempts() -> None:
    """A vehicle that never answers: 1 + `retries` sends, then CommandTimeout; `attempts`
    (for refusals) does not multiply them."""
    async with fake_vehicle() as fake, MavlinkLink(fake.connection, 1) as link:
        with pytest.raises(CommandTimeout):
            await Vehicle(link).arm(timeout=0.1, retries=2, attempts=5, backoff=FAST)
        assert len(sent(fake, ARM)) == 3


async def test_mock_refuses_arming_before_its_position_estimate(mavlink_fleet: FleetConfig) -> None:
    """Just after boot the mock, like ArduCopter, refuses to arm ("Arm: Need Position
    Estimate"): one attempt fails with that reason, several with a backoff succeed."""
    faults = {"uav1": FaultConfig(ekf_ready_s=20.0)}
    async with (
        MockFleet(mavlink_fleet, speedup=20, base_port=0, faults=faults) as fleet,
        open_vehicle(mavlink_fleet, "uav1", connection=fleet.connection("uav1")) as uav,
    ):
        await uav.set_mode("GUIDED")
        with pytest.raises(CommandRejected) as info:
            await uav.arm(attempts=1)
        assert str(info.value) == (
            "MAV_CMD_COMPONENT_ARM_DISARM rejected: MAV_RESULT_FAILED (Arm: Need Position Estimate)"
        )
        await uav.arm(attempts=8, backoff=Backoff(initial_s=0.2, max_s=0.5))
        assert fleet.autopilots["uav1"].armed and fleet.world.t >= 20.0
        said = [t.text for t in uav.recent_status_texts]
        assert said.index("Arm: Need Position Estimate") < said.index("EKF3 IMU0 is using GPS")
