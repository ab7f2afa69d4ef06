"""Upload verification compares what the autopilot stores: ArduPilot's frame 0 and float32
params for commands without a location pass, a real difference is named."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_bridge.mavlink import (
    MavFrame,
    MavlinkLink,
    MissionClient,
    MissionItem,
    MissionMismatch,
    has_location,
    open_vehicle,
)
from sitl_mock import MockFleet
from tests.gcs_bridge.mavlink.helpers import (
    CHANGE_SPEED,
    DELAY,
    LAND,
    TAKEOFF,
    WAYPOINT,
    fake_vehicle,
    regression_mission,
    storing_server,
    upload_and_listen,
)
from vehicle_models.fleet import FleetConfig

pytestmark = pytest.mark.timeout(40)

M = mavlink


def ardupilot_stored(item: MissionItem) -> MissionItem:
    """`item` as ArduPilot 4.5.7 SITL hands it back: no frame or position for a command
    without a location, float32 params; hold time in whole seconds, NAV_LAND's p4 set."""
    q = item.quantised()
    if not has_location(item.command):
        return replace(q, frame=MavFrame.GLOBAL, lat=0.0, lon=0.0, alt=0.0)
    return replace(q, p1=float(int(q.p1)), p4=1.0 if item.command == LAND else 0.0)


@pytest.mark.parametrize("item", regression_mission(39.62, -76.69), ids=lambda i: str(i.command))
def test_what_ardupilot_stores_matches_what_was_uploaded(item: MissionItem) -> None:
    """Every item of the regression mission matches its ArduPilot-stored form."""
    assert item.mismatch(ardupilot_stored(item)) is None


def test_float32_params_match_and_nan_equals_nan() -> None:
    """15.952 matches its float32 15.95199966 but not 15.96; NaN matches NaN only."""
    sent = MissionItem(CHANGE_SPEED, MavFrame.MISSION, p1=1.0, p2=15.952, p3=math.nan)
    assert sent.matches(replace(sent, p2=15.95199966430664, frame=MavFrame.GLOBAL))
    assert "p2: uploaded 15.952, vehicle holds 15.96" in (
        sent.mismatch(replace(sent, p2=15.96)) or ""
    )
    assert "p3" in (sent.mismatch(replace(sent, p3=-1.0)) or "")


def test_location_commands_are_compared_by_frame_and_position_only() -> None:
    """A waypoint's params may differ (hold time as whole seconds); its frame and place may not."""
    wp = MissionItem(WAYPOINT, lat=39.5, lon=-76.7, alt=30.0, p1=1.5)
    assert wp.matches(replace(wp, p1=1.0))
    moved = wp.mismatch(replace(wp, lat=39.5001))
    assert moved is not None and moved.startswith("position: uploaded (39.5000000")
    frame = wp.mismatch(replace(wp, frame=MavFrame.GLOBAL_INT))
    assert frame == (
        "frame: uploaded MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, vehicle holds MAV_FRAME_GLOBAL_INT"
    )
    assert wp.mismatch(replace(wp, command=LAND)) == (
        "command: uploaded MAV_CMD_NAV_WAYPOINT, vehicle holds MAV_CMD_NAV_LAND"
    )


async def test_ardupilot_storage_passes_verification() -> None:
    """A vehicle that stores like ArduPilot (frame 0, float32, whole-second holds) verifies."""

    def store(msg: Any) -> Any:
        if msg.seq > 0 and not has_location(msg.command):
            msg.frame, msg.x, msg.y, msg.z = 0, 0, 0, 0.0
        msg.param1 = float(int(msg.param1)) if has_location(msg.command) else msg.param1
        return msg

    async with (
        fake_vehicle(handler=storing_server(store)) as fake,
        MavlinkLink(fake.connection, 1) as link,
    ):
        await MissionClient(link).upload(regression_mission(39.62, -76.69), item_timeout=0.5)
    assert {m.get_type() for m in fake.received if m.get_type().startswith("MISSION_ITEM")} == {
        "MISSION_ITEM_INT"
    }


async def test_a_changed_parameter_is_a_mismatch_naming_item_command_and_difference() -> None:
    """A vehicle that keeps DO_CHANGE_SPEED at 15 m/s fails verification with a message that
    names the item, the command and the parameter."""

    def store(msg: Any) -> Any:
        if msg.command == CHANGE_SPEED:
            msg.param2 = 15.0
        return msg

    async with (
        fake_vehicle(handler=storing_server(store)) as fake,
        MavlinkLink(fake.connection, 1) as link,
    ):
        with pytest.raises(MissionMismatch) as info:
            await MissionClient(link).upload(regression_mission(39.62, -76.69), item_timeout=0.5)
    assert str(info.value) == (
        "item 1 (MAV_CMD_DO_CHANGE_SPEED): p2: uploaded 15.952, vehicle holds 15.0"
    )
    assert (info.value.seq, info.value.command) == (1, CHANGE_SPEED)


async def test_regression_mission_on_the_mock(mavlink_fleet: FleetConfig) -> None:
    """Against the mock (which stores as ArduPilot): the six-item mission verifies, the
    commands without a location come back in frame 0, and the vehicle warns of nothing."""
    async with (
        MockFleet(mavlink_fleet, speedup=20, base_port=0) as fleet,
        open_vehicle(mavlink_fleet, "uav1", connection=fleet.connection("uav1")) as uav,
    ):
        start = await uav.wait_for(lambda t: t.lat is not None, timeout=5)
        assert start.lat is not None and start.lon is not None
        stored, wire, texts = await upload_and_listen(uav, regression_mission(start.lat, start.lon))
    assert [i.command for i in stored] == [TAKEOFF, CHANGE_SPEED, WAYPOINT, DELAY, 17, LAND]
    assert [wire[seq].frame for seq in (2, 4)] == [0, 0]  # seq 0 is home
    assert stored[1].p2 == pytest.approx(15.952, abs=1e-6) and stored[1].p2 != 15.952
    assert not [t for t in texts if t.is_warning], texts
    assert any(t.text.startswith("Flight plan received") for t in texts)
