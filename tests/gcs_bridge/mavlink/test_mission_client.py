"""MissionClient against the mock (round trip, loss, rejection) and scripted quirks."""

from __future__ import annotations

import math
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_bridge.mavlink import (
    LinkLost,
    MavFrame,
    MavlinkLink,
    MissionClient,
    MissionItem,
    MissionRejected,
    MissionResult,
    MissionTimeout,
)
from sitl_mock import FaultConfig, MockFleet
from tests.gcs_bridge.mavlink.helpers import TAKEOFF, WAYPOINT, FakeVehicle, fake_vehicle, square
from vehicle_models.fleet import FleetConfig

pytestmark = pytest.mark.timeout(40)

M = mavlink


# MissionItem --------------------------------------------------------------------------


def test_float_frame_spellings_are_the_int_ones() -> None:
    """MAV_FRAME_GLOBAL_RELATIVE_ALT and its _INT spelling make equal items."""
    a = MissionItem(WAYPOINT, MavFrame.GLOBAL_RELATIVE_ALT, lat=1.0, lon=2.0)
    assert a == MissionItem(WAYPOINT, MavFrame.GLOBAL_RELATIVE_ALT_INT, lat=1.0, lon=2.0)


@given(
    lat=st.floats(-90, 90),
    lon=st.floats(-180, 180),
    alt=st.floats(-500, 10_000),
    p1=st.floats(-1e6, 1e6),
)
def test_quantised_is_idempotent_and_close(lat: float, lon: float, alt: float, p1: float) -> None:
    """Quantising to the wire grid moves a position by at most half a degE7, and only once."""
    item = MissionItem(WAYPOINT, lat=lat, lon=lon, alt=alt, p1=p1)
    q = item.quantised()
    assert q.quantised() == q
    assert abs(q.lat - lat) <= 0.5e-7 + 1e-12 and abs(q.lon - lon) <= 0.5e-7 + 1e-12
    assert q.matches(item)


def test_infinite_values_are_refused() -> None:
    """An infinite coordinate is a ValueError at construction (NaN still means 'unused')."""
    with pytest.raises(ValueError, match="alt"):
        MissionItem(WAYPOINT, alt=math.inf)
    assert math.isnan(MissionItem(WAYPOINT, p4=math.nan).p4)


# Against the mock ------------------------------------------------------------------------


async def test_upload_download_round_trip(mavlink_fleet: FleetConfig) -> None:
    """Uploaded items download unchanged; the vehicle stores home + items (ArduPilot)."""
    async with (
        MockFleet(mavlink_fleet, speedup=20, base_port=0) as fleet,
        MavlinkLink(fleet.connection("uav1"), 1) as link,
    ):
        items = square(mavlink_fleet, (1010.0, 13400.0))
        client = MissionClient(link)
        await client.upload(items)
        assert await client.download() == [i.quantised() for i in items]
        stored = fleet.autopilots["uav1"].mission
        assert len(stored) == len(items) + 1  # item 0 is home
        assert [it.command for it in stored[1:]] == [i.command for i in items]


async def test_upload_completes_over_a_lossy_link(mavlink_fleet: FleetConfig) -> None:
    """With 30 % loss each way, retries on both sides get the mission through, verified."""
    faults = FaultConfig(loss_in=0.3, loss_out=0.3)
    async with (
        MockFleet(
            mavlink_fleet,
            speedup=20,
            base_port=0,
            seed=3,
            faults={"uav1": faults},
            mission_retry_s=0.2,
            mission_retries=30,
        ) as fleet,
        MavlinkLink(fleet.connection("uav1"), 1) as link,
    ):
        items = square(mavlink_fleet, (1010.0, 13400.0))
        # At 30 % loss each way a request/answer round trip fails half the time, so a
        # 5-retry budget fails a step with p = 0.51**6 ~ 2 %; 15 makes a flaky test unlikely.
        await MissionClient(link).upload(items, item_timeout=0.25, retries=15)
        endpoint = fleet.endpoints["uav1"]
        assert endpoint.dropped_in > 0 and endpoint.dropped_out > 0
        stored = fleet.autopilots["uav1"].mission[1:]
        assert [(it.command, it.z) for it in stored] == [(i.command, i.alt) for i in items]


async def test_rejected_upload_raises_mission_rejected(mavlink_fleet: FleetConfig) -> None:
    """A vehicle that refuses the MISSION_COUNT ends the upload with MissionRejected(ERROR)."""
    async with (
        MockFleet(
            mavlink_fleet, speedup=20, base_port=0, faults={"uav1": FaultConfig(reject_upload=1.0)}
        ) as fleet,
        MavlinkLink(fleet.connection("uav1"), 1) as link,
    ):
        with pytest.raises(MissionRejected) as info:
            await MissionClient(link).upload(square(mavlink_fleet, (1010.0, 13400.0)))
        assert info.value.result == MissionResult.ERROR


async def test_unsupported_item_is_rejected_with_its_result(mavlink_fleet: FleetConfig) -> None:
    """An item the autopilot cannot fly ends the upload with that item's MISSION_ACK result."""
    async with (
        MockFleet(mavlink_fleet, speedup=20, base_port=0) as fleet,
        MavlinkLink(fleet.connection("uav1"), 1) as link,
    ):
        with pytest.raises(MissionRejected) as info:
            await MissionClient(link).upload([MissionItem(183, MavFrame.MISSION)])  # DO_SET_SERVO
        assert info.value.result == MissionResult.UNSUPPORTED


# Scripted quirks ------------------------------------------------------------------------


def legacy_repeating_server(items_seen: dict[int, Any]) -> Any:
    """A vehicle that asks with MISSION_REQUEST (not _INT), asks twice, and once goes back."""
    script: list[int] = []
    expected = {"count": 0}

    def handler(fake: FakeVehicle, msg: Any) -> None:
        ts, tc = msg.get_srcSystem(), msg.get_srcComponent()
        kind = msg.get_type()
        if kind == "MISSION_COUNT":
            script[:] = [0, 0, 1, 0, 1, 2] if msg.count >= 3 else list(range(msg.count))
            expected["count"] = msg.count
        elif kind in ("MISSION_ITEM", "MISSION_ITEM_INT"):
            items_seen[msg.seq] = msg
        else:
            return
        if script:
            fake.send(M.MAVLink_mission_request_message(ts, tc, script.pop(0), 0))
        elif len(items_seen) == expected["count"]:
            fake.send(M.MAVLink_mission_ack_message(ts, tc, 0, 0))

    return handler


@pytest.mark.parametrize(
    ("autopilot", "home_first", "answer"),
    [
        (M.MAV_AUTOPILOT_ARDUPILOTMEGA, True, "MISSION_ITEM_INT"),
        (M.MAV_AUTOPILOT_PX4, False, "MISSION_ITEM_INT"),
        (M.MAV_AUTOPILOT_GENERIC, False, "MISSION_ITEM"),
    ],
    ids=["ardupilot", "px4", "unknown"],
)
async def test_legacy_requests_get_item_int_unless_the_autopilot_is_unknown(
    autopilot: int, home_first: bool, answer: str
) -> None:
    """MISSION_REQUEST is answered with MISSION_ITEM_INT by flavours that take it (ArduPilot
    4.5 asks with MISSION_REQUEST yet warns at MISSION_ITEM), with MISSION_ITEM only for an
    unknown autopilot; repeats and backward requests are answered, and only ArduPilot gets a
    home placeholder as item 0."""
    seen: dict[int, Any] = {}
    items = [MissionItem(TAKEOFF, alt=10), MissionItem(WAYPOINT, lat=39.5, lon=-76.7, alt=12)]
    async with (
        fake_vehicle(autopilot=autopilot, handler=legacy_repeating_server(seen)) as fake,
        MavlinkLink(fake.connection, 1) as link,
    ):
        await MissionClient(link).upload(items, item_timeout=0.5, verify=False)
    assert fake.of_type("MISSION_COUNT")[0].count == len(items) + home_first
    assert {m.get_type() for m in seen.values()} == {answer}
    real = [seen[s] for s in sorted(seen)][1 if home_first else 0 :]
    assert [m.command for m in real] == [TAKEOFF, WAYPOINT]
    if answer == "MISSION_ITEM":
        assert real[1].x == pytest.approx(39.5, abs=1e-5) and real[1].frame == 3  # float spelling
    else:
        assert (real[1].x, real[1].frame) == (395_000_000, 6)


async def test_silent_vehicle_times_out_after_the_retries() -> None:
    """A vehicle that never answers gets MISSION_COUNT 1 + retries times, then MissionTimeout."""
    async with fake_vehicle() as fake, MavlinkLink(fake.connection, 1) as link:
        with pytest.raises(MissionTimeout):
            await MissionClient(link).upload([MissionItem(TAKEOFF)], item_timeout=0.1, retries=3)
        assert len(fake.of_type("MISSION_COUNT")) == 4


async def test_link_loss_during_upload_raises_link_lost() -> None:
    """If the vehicle falls silent mid-transfer, the upload ends with LinkLost, not a timeout."""

    def go_quiet(fake: FakeVehicle, msg: Any) -> None:
        if msg.get_type() == "MISSION_COUNT":
            fake.heartbeats_on = False

    async with (
        fake_vehicle(handler=go_quiet) as fake,
        MavlinkLink(fake.connection, 1, heartbeat_timeout=0.5) as link,
    ):
        await link.wait_heartbeat(2)
        with pytest.raises(LinkLost):
            await MissionClient(link).upload([MissionItem(TAKEOFF)], item_timeout=5, retries=0)


async def test_a_vehicle_stuck_on_one_item_ends_in_a_timeout() -> None:
    """A vehicle that asks for item 0 for ever makes no progress: MissionTimeout once a lossy
    but working link would have finished, not a transfer without end."""

    def stuck(fake: FakeVehicle, msg: Any) -> None:
        if msg.get_type() in ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM"):
            ts, tc = msg.get_srcSystem(), msg.get_srcComponent()
            fake.send(M.MAVLink_mission_request_message(ts, tc, 0, 0))

    async with fake_vehicle(handler=stuck) as fake, MavlinkLink(fake.connection, 1) as link:
        with pytest.raises(MissionTimeout, match="not accepted after"):
            await MissionClient(link).upload([MissionItem(TAKEOFF)], item_timeout=0.1, retries=1)
