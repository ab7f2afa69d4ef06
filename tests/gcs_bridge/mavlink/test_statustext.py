"""STATUSTEXT decoded at the link: typed, chunks joined; a refusal carries what was said."""

from __future__ import annotations

import asyncio
import time
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_bridge.mavlink import (
    CommandClient,
    CommandRejected,
    MavlinkLink,
    MavResult,
    Severity,
    StatusText,
)
from gcs_bridge.mavlink.statustext import StatusTextDecoder
from tests.gcs_bridge.mavlink.helpers import FakeVehicle, fake_vehicle

pytestmark = pytest.mark.timeout(30)

M = mavlink
ARM = M.MAV_CMD_COMPONENT_ARM_DISARM
LONG = "PreArm: " + "x" * 42 + "and this is the part after fifty"  # 82 characters


def text(body: str, severity: int = M.MAV_SEVERITY_CRITICAL, id: int = 0, seq: int = 0) -> Any:
    """A STATUSTEXT as a ground station decodes it (from system 1, component 1)."""
    msg = M.MAVLink_statustext_message(severity, body.encode(), id, seq)
    data = msg.pack(M.MAVLink(None, srcSystem=1, srcComponent=1))
    return M.MAVLink(None, 255, 190).decode(bytearray(data))


def chunks(body: str, id: int) -> list[Any]:
    parts = [body[i : i + 50] for i in range(0, len(body), 50)]
    if len(body) % 50 == 0:
        parts.append("")  # a text of exactly 50·n characters ends with an empty chunk
    return [text(part, id=id, seq=n) for n, part in enumerate(parts)]


def test_single_text_is_typed() -> None:
    """id 0: one message, one StatusText with its severity as an enum and its arrival time."""
    [got] = StatusTextDecoder().feed(text("Arming motors", M.MAV_SEVERITY_INFO), 12.5)
    assert got == StatusText(Severity.INFO, "Arming motors", 12.5, 1)
    assert not got.is_warning and StatusText(Severity.CRITICAL, "x", 0).is_warning


@pytest.mark.parametrize("body", [LONG, "y" * 100], ids=["82-chars", "exactly-100"])
def test_chunks_are_joined(body: str) -> None:
    """ArduPilot's chunked text (same id, chunk_seq 0, 1, ...) comes out once, whole."""
    decoder = StatusTextDecoder()
    out = [t for msg in chunks(body, id=7) for t in decoder.feed(msg, 1.0)]
    assert [t.text for t in out] == [body]


def test_a_text_whose_last_chunk_is_lost_is_not_held_for_ever() -> None:
    """A text missing its last chunk comes out, as far as it got, when the next text starts
    or once stale."""
    decoder = StatusTextDecoder(stale_s=2.0)
    first = chunks(LONG, id=3)[0]
    assert decoder.feed(first, 0.0) == []
    out = decoder.feed(chunks("z" * 60, id=4)[0], 0.5)
    assert [t.text for t in out] == [LONG[:50]]
    assert decoder.feed(text("later"), 3.0)[0].text == "z" * 50  # stale, then the new one
    assert decoder.feed(text("alone"), 3.1)[0].text == "alone"


async def test_the_link_delivers_joined_texts() -> None:
    """`status_texts()` yields decoded texts of the target system, chunks joined."""
    async with fake_vehicle() as fake, MavlinkLink(fake.connection, 1) as link:
        await link.wait_heartbeat(5)
        got: list[StatusText] = []

        async def read() -> None:
            async for t in link.status_texts():
                got.append(t)
                if len(got) == 2:
                    return

        reader = asyncio.create_task(read())
        await asyncio.sleep(0.05)
        for msg in [*chunks(LONG, id=9), text("Flight plan received", M.MAV_SEVERITY_INFO)]:
            fake.send(msg)
        await asyncio.wait_for(reader, 5)
    assert [(t.severity, t.text) for t in got] == [
        (Severity.CRITICAL, LONG),
        (Severity.INFO, "Flight plan received"),
    ]


def refuse_arming(before: list[str], after: list[str], result: int = MavResult.FAILED) -> Any:
    """A vehicle that answers arming with `result`, saying `before` ahead of the ACK and
    `after` behind it (ArduPilot 4.5.7 sends its "Arm:" texts right after the ACK)."""

    def handler(fake: FakeVehicle, msg: Any) -> None:
        if msg.get_type() != "COMMAND_LONG":
            return
        ts, tc = msg.get_srcSystem(), msg.get_srcComponent()
        for body in before:
            fake.send(text(body))
        fake.send(M.MAVLink_command_ack_message(msg.command, result, 0, 0, ts, tc))
        fake.send(text("Field Elevation Set: 0m", M.MAV_SEVERITY_INFO))  # not a reason
        for body in after:
            fake.send(text(body))

    return handler


async def test_a_refusal_carries_the_texts_around_its_ack() -> None:
    """The reason joins the warnings said just before and after the failed ACK, not INFO
    chatter, and the message reads "<command> rejected: <result> (<reason>)"."""
    handler = refuse_arming(["Arm: Gyros inconsistent"], ["Arm: Need Position Estimate"])
    async with fake_vehicle(handler=handler) as fake, MavlinkLink(fake.connection, 1) as link:
        await link.wait_heartbeat(5)
        fake.send(text("PreArm: said long before"))
        await asyncio.sleep(0.2)
        with pytest.raises(CommandRejected) as info:
            await CommandClient(link).send_long(ARM, (1,))
    err = info.value
    assert err.reason == "Arm: Gyros inconsistent; Arm: Need Position Estimate"
    assert str(err) == (
        "MAV_CMD_COMPONENT_ARM_DISARM rejected: MAV_RESULT_FAILED "
        "(Arm: Gyros inconsistent; Arm: Need Position Estimate)"
    )


async def test_a_silent_refusal_has_no_reason_and_costs_at_most_the_wait() -> None:
    """No text: reason None, raised within `reason_wait_s` of the ACK."""
    async with (
        fake_vehicle(handler=refuse_arming([], [], MavResult.DENIED)) as fake,
        MavlinkLink(fake.connection, 1) as link,
    ):
        await link.wait_heartbeat(5)
        client = CommandClient(link, reason_wait_s=0.3)
        t0 = time.monotonic()
        with pytest.raises(CommandRejected) as info:
            await client.send_long(ARM, (1,))
        elapsed = time.monotonic() - t0
    assert info.value.reason is None and info.value.result == MavResult.DENIED
    assert str(info.value) == "MAV_CMD_COMPONENT_ARM_DISARM rejected: MAV_RESULT_DENIED"
    assert elapsed < 1.0
