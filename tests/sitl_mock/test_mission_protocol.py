"""The mission microservice over real TCP with pymavlink as the GCS."""

from __future__ import annotations

from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock import FaultConfig, MockFleet
from sitl_mock.mission import MissionAck
from tests.sitl_mock.helpers import (
    REQUESTS,
    MavClient,
    fleet_config,
    item_msg,
    items_for,
    mav_client,
    uav,
    upload,
)

pytestmark = pytest.mark.timeout(60)

M = mavlink


async def download(c: MavClient) -> list[Any]:
    c.send(M.MAVLink_mission_request_list_message(1, 1, 0))
    count = (await c.expect("MISSION_COUNT")).count
    out = []
    for seq in range(count):
        c.send(M.MAVLink_mission_request_int_message(1, 1, seq, 0))
        out.append(await c.expect("MISSION_ITEM_INT", lambda m, s=seq: m.seq == s))
    c.send(M.MAVLink_mission_ack_message(1, 1, 0, 0))
    return out


@pytest.fixture
async def fleet() -> Any:
    async with MockFleet(fleet_config(), speedup=10, base_port=0, mission_retry_s=0.3) as f:
        yield f


async def test_upload_then_download_round_trips_with_home_as_item_0(fleet: MockFleet) -> None:
    """An uploaded mission downloads unchanged, except item 0 which is the vehicle's home."""
    specs = items_for(fleet)
    async with mav_client(fleet.address("uav1")) as c:
        ack = await upload(c, specs)
        assert ack.type == MissionAck.ACCEPTED
        items = await download(c)
    assert len(items) == len(specs)
    lat, lon, _ = fleet.frame.to_geodetic(1000.0, 1000.0)
    assert items[0].x == round(lat * 1e7) and items[0].y == round(lon * 1e7)
    for got, (cmd, _frame, la, lo, alt) in zip(items[1:], specs[1:], strict=True):
        assert (got.command, got.x, got.y, got.z) == (cmd, round(la * 1e7), round(lo * 1e7), alt)


async def test_legacy_mission_item_upload_is_accepted_with_ardupilots_warning(
    fleet: MockFleet,
) -> None:
    """MISSION_ITEM (float degrees) is accepted and stored as degE7, and the vehicle warns
    once per upload, as ArduPilot 4.5 does: "got MISSION_ITEM; GCS should send ..._INT"."""
    la, lo, _ = fleet.frame.to_geodetic(1500.0, 1000.0)
    async with mav_client(fleet.address("uav1")) as c:
        c.send(M.MAVLink_mission_count_message(1, 1, 3, 0))
        for seq in range(3):
            await c.expect("MISSION_REQUEST", lambda m, s=seq: m.seq == s)
            c.send(
                M.MAVLink_mission_item_message(1, 1, seq, 3, 16, 0, 1, 0, 0, 0, 0, la, lo, 30.0, 0)
            )
        seen = await c.until("MISSION_ACK")
        assert seen[-1].type == MissionAck.ACCEPTED
        warning = await c.expect("STATUSTEXT", lambda m: "MISSION_ITEM_INT" in m.text)
        assert warning.text == "got MISSION_ITEM; GCS should send MISSION_ITEM_INT"
        assert warning.severity == M.MAV_SEVERITY_WARNING
        later = await c.until("HEARTBEAT")
        assert not any("MISSION_ITEM_INT" in getattr(m, "text", "") for m in later + seen)
    stored = fleet.autopilots["uav1"].mission[1]
    assert stored.frame == 6 and stored.x == pytest.approx(la * 1e7, abs=100)  # float32 degrees


async def test_items_without_a_location_are_stored_as_ardupilot_stores_them(
    fleet: MockFleet,
) -> None:
    """DO_CHANGE_SPEED and NAV_DELAY sent in frame 2 with coordinates come back with frame 0,
    no coordinates and their float32 parameters (15.952 -> 15.95199966), as on 4.5.7 SITL;
    an item with a location keeps its frame and position."""
    la, lo, _ = fleet.frame.to_geodetic(1500.0, 1000.0)
    specs = [(16, 0, 0.0, 0.0, 0.0), (22, 6, 0.0, 0.0, 20.0), (178, 2, la, lo, 7.0)]
    specs += [(93, 2, la, lo, 7.0), (16, 6, la, lo, 20.0)]
    async with mav_client(fleet.address("uav1")) as c:
        last: Any = M.MAVLink_mission_count_message(1, 1, len(specs), 0)
        c.send(last)
        while (msg := await c.expect_any(("MISSION_REQUEST", "MISSION_ACK"))).get_type() != (
            "MISSION_ACK"
        ):
            cmd, frame, lat, lon, alt = specs[msg.seq]
            p2 = 15.952 if cmd == 178 else -1.0
            c.send(M.MAVLink_mission_item_int_message(
                1, 1, msg.seq, frame, cmd, 0, 1, 1.0, p2, -1.0, 0.0,
                round(lat * 1e7), round(lon * 1e7), alt, 0,
            ))  # fmt: skip
        assert msg.type == MissionAck.ACCEPTED
        items = await download(c)
    speed, delay, waypoint = items[2], items[3], items[4]
    for item in (speed, delay):
        assert (item.frame, item.x, item.y, item.z) == (0, 0, 0, 0.0)
    assert speed.param2 == pytest.approx(15.95199966, abs=1e-8) and speed.param2 != 15.952
    assert delay.param1 == 1.0 and delay.param2 == -1.0
    assert (waypoint.frame, waypoint.x) == (6, round(la * 1e7))
    assert items[0].frame == 0  # home, as ArduPilot sends it


async def test_legacy_download_request_is_answered_with_a_warning(fleet: MockFleet) -> None:
    """A legacy MISSION_REQUEST during download gets MISSION_ITEM and, once, ArduPilot's
    "got MISSION_REQUEST; use MISSION_REQUEST_INT!"."""
    async with mav_client(fleet.address("uav1")) as c:
        await upload(c, items_for(fleet))
        c.send(M.MAVLink_mission_request_list_message(1, 1, 0))
        count = (await c.expect("MISSION_COUNT")).count
        for seq in range(count):
            c.send(M.MAVLink_mission_request_message(1, 1, seq, 0))
            await c.expect("MISSION_ITEM", lambda m, s=seq: m.seq == s)
        text = await c.expect("STATUSTEXT", lambda m: "REQUEST_INT" in m.text)
    assert text.text == "got MISSION_REQUEST; use MISSION_REQUEST_INT!"


async def test_clear_all_leaves_only_home(fleet: MockFleet) -> None:
    """MISSION_CLEAR_ALL is acknowledged and a download then lists home alone."""
    async with mav_client(fleet.address("uav1")) as c:
        await upload(c, items_for(fleet))
        c.send(M.MAVLink_mission_clear_all_message(1, 1, 0))
        assert (await c.expect("MISSION_ACK")).type == MissionAck.ACCEPTED
        assert len(await download(c)) == 1


async def test_set_current_is_answered_with_mission_current(fleet: MockFleet) -> None:
    """MISSION_SET_CURRENT and MAV_CMD_DO_SET_MISSION_CURRENT move MISSION_CURRENT.seq."""
    async with mav_client(fleet.address("uav1")) as c:
        await upload(c, items_for(fleet))
        c.send(M.MAVLink_mission_set_current_message(1, 1, 3))
        await c.expect("MISSION_CURRENT", lambda m: m.seq == 3)
        ack = await c.command(1, M.MAV_CMD_DO_SET_MISSION_CURRENT, 2)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        await c.expect("MISSION_CURRENT", lambda m: m.seq == 2 and m.total == 5)
        ack = await c.command(1, M.MAV_CMD_DO_SET_MISSION_CURRENT, 99)
        assert ack.result == M.MAV_RESULT_DENIED


@pytest.mark.parametrize(
    ("count_msg", "expected"),
    [
        (M.MAVLink_mission_count_message(1, 1, 3, 1), MissionAck.UNSUPPORTED),  # fence: unsupported
        (M.MAVLink_mission_count_message(1, 1, 701, 0), MissionAck.NO_SPACE),
    ],
)
async def test_upload_refusals(fleet: MockFleet, count_msg: Any, expected: int) -> None:
    """Another mission type is unsupported; more items than fit is no space."""
    async with mav_client(fleet.address("uav1")) as c:
        c.send(count_msg)
        assert (await c.expect("MISSION_ACK")).type == expected


async def test_unsupported_item_command_and_invalid_sequence(fleet: MockFleet) -> None:
    """An item out of order gets INVALID_SEQUENCE; an unknown command gets UNSUPPORTED."""
    async with mav_client(fleet.address("uav1")) as c:
        c.send(M.MAVLink_mission_count_message(1, 1, 3, 0))
        await c.expect("MISSION_REQUEST", lambda m: m.seq == 0)
        c.send(item_msg(2, (16, 6, 0, 0, 10)))
        assert (await c.expect("MISSION_ACK")).type == MissionAck.INVALID_SEQUENCE
        c.send(item_msg(0, (16, 0, 0, 0, 0)))
        await c.expect("MISSION_REQUEST", lambda m: m.seq == 1)
        c.send(item_msg(1, (183, 2, 0, 0, 0)))  # MAV_CMD_DO_SET_SERVO
        assert (await c.expect("MISSION_ACK")).type == MissionAck.UNSUPPORTED
        c.send(M.MAVLink_mission_request_list_message(1, 1, 0))
        assert (await c.expect("MISSION_COUNT")).count == 1  # nothing was stored
        c.send(M.MAVLink_mission_request_int_message(1, 1, 5, 0))
        assert (await c.expect("MISSION_ACK")).type == MissionAck.INVALID_SEQUENCE


async def test_items_that_do_not_come_are_requested_again(fleet: MockFleet) -> None:
    """A silent GCS gets the same MISSION_REQUEST again, then a cancelled upload."""
    async with mav_client(fleet.address("uav1")) as c:
        c.send(M.MAVLink_mission_count_message(1, 1, 2, 0))
        seqs = [(await c.expect("MISSION_REQUEST")).seq for _ in range(3)]
        assert seqs == [0, 0, 0]
        ack = await c.expect("MISSION_ACK", timeout=10)
        assert ack.type == MissionAck.OPERATION_CANCELLED


async def test_lossy_upload_completes_through_rerequests() -> None:
    """With 30 % loss each way the upload still completes, and the mission is intact."""
    faults = FaultConfig(loss_in=0.3, loss_out=0.3)
    # Telemetry shares the outbound loss stream, so which packets drop depends on timing:
    # allow enough re-requests that a run of losses cannot cancel the upload.
    cfg = fleet_config()
    async with MockFleet(
        cfg, speedup=5, seed=7, base_port=0, faults=faults, mission_retry_s=0.2, mission_retries=50
    ) as fleet:
        specs = items_for(fleet)
        async with mav_client(fleet.address("uav1")) as c:
            ack = await upload(c, specs, resend_s=0.5)
            assert ack.type == MissionAck.ACCEPTED
            assert fleet.endpoints["uav1"].mission.rerequests > 0
            assert fleet.endpoints["uav1"].dropped_in > 0
            fleet.set_faults("uav1", FaultConfig())
            items = await download(c)
    assert [i.command for i in items] == [s[0] for s in specs]


async def test_rejected_uploads_fault() -> None:
    """With reject_upload = 1 every MISSION_COUNT is refused with MAV_MISSION_ERROR."""
    async with (
        MockFleet(fleet_config(), base_port=0, faults=FaultConfig(reject_upload=1.0)) as fleet,
        mav_client(fleet.address("uav1")) as c,
    ):
        c.send(M.MAVLink_mission_count_message(1, 1, 2, 0))
        assert (await c.expect("MISSION_ACK")).type == MissionAck.ERROR


async def test_messages_for_other_systems_are_ignored() -> None:
    """A command whose target_system is another vehicle's gets no answer from this one."""
    cfg = fleet_config(vehicles=[uav("a"), uav("b")])
    async with MockFleet(cfg, speedup=5, base_port=0) as fleet, mav_client(fleet.address("a")) as c:
        c.send(
            M.MAVLink_command_long_message(
                2, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
            )
        )
        c.send(M.MAVLink_mission_count_message(2, 1, 3, 0))
        c.send(
            M.MAVLink_command_long_message(
                1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0
            )
        )
        seen = await c.until("COMMAND_ACK")
        # The first answer is to the command for system 1: the others were never served.
        assert seen[-1].command == M.MAV_CMD_REQUEST_MESSAGE
        assert not any(m.get_type() in (*REQUESTS, "MISSION_ACK") for m in seen)
        assert not fleet.autopilots["a"].armed and not fleet.autopilots["b"].armed


async def test_garbage_on_the_wire_is_survived(fleet: MockFleet) -> None:
    """Random bytes and a corrupted packet are skipped; the next command is answered."""
    async with mav_client(fleet.address("uav1")) as c:
        bad = bytearray(
            M.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(c.mav)
        )
        bad[-1] ^= 0xFF  # broken CRC
        c.send_raw(b"\xfd\x00garbage\xfe\x09" + bytes(bad))
        ack = await c.command(1, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert not fleet.autopilots["uav1"].armed
