"""set_battery_remaining is confirmed by BATTERY_STATUS, never by the ACK alone."""

from __future__ import annotations

from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_bridge.mavlink import CommandNotConfirmed, MavlinkLink, Vehicle, open_vehicle
from sitl_mock import MockFleet
from tests.gcs_bridge.mavlink.helpers import FakeVehicle, fake_vehicle
from tests.sitl_mock.helpers import fleet_config, uav

pytestmark = pytest.mark.timeout(30)

M = mavlink
CAPACITY = 287_700.0


@pytest.mark.parametrize("percent", [50.0, 12.5, 100.0])
async def test_the_mock_reports_the_new_state_of_charge(percent: float) -> None:
    """A UAV off any pad set to `percent`: BATTERY_STATUS shows it within 1 %, and the
    telemetry energy (from energy_consumed) is that share of the fleet's battery_j."""
    cfg = fleet_config(vehicles=[uav("uav1", start={"x": 5000, "y": 5000})])
    async with (
        MockFleet(cfg, speedup=10, base_port=0) as fleet,
        open_vehicle(cfg, "uav1", connection=fleet.connection("uav1")) as v,
    ):
        await v.wait_for(lambda t: t.battery.remaining_pct == 100.0, timeout=5)
        shown = await v.set_battery_remaining(percent)
        assert fleet.world.vehicles["uav1"].energy_j == pytest.approx(percent / 100 * CAPACITY)
    assert shown.battery.remaining_pct == pytest.approx(percent, abs=1.0)
    assert shown.battery.energy_j == pytest.approx(percent / 100 * CAPACITY, abs=100.0)


def acks_but_changes_nothing(fake: FakeVehicle, msg: Any) -> None:
    """As SITL for a mask that selects no battery: ACCEPTED, and the pack stays full."""
    if msg.get_type() != "COMMAND_LONG":
        return
    ts, tc = msg.get_srcSystem(), msg.get_srcComponent()
    fake.send(M.MAVLink_command_ack_message(msg.command, 0, 0, 0, ts, tc))
    cells = [12_600] + [65535] * 9
    fake.send(
        M.MAVLink_battery_status_message(
            0, 0, 0, 32767, cells, 0, 0, 0, 100, 0, 1, (0, 0, 0, 0), 0, 0
        )
    )


async def test_an_accepted_reset_that_changes_nothing_is_not_confirmed() -> None:
    """ACCEPTED but BATTERY_STATUS still 100 %: CommandNotConfirmed, after the confirm wait."""
    async with (
        fake_vehicle(handler=acks_but_changes_nothing) as fake,
        MavlinkLink(fake.connection, 1) as link,
        Vehicle(link, battery_j=CAPACITY) as v,
    ):
        with pytest.raises(CommandNotConfirmed, match=r"battery not at 40 % after 0.5 s"):
            await v.set_battery_remaining(40.0, confirm_timeout=0.5)
        [reset] = [m for m in fake.of_type("COMMAND_LONG") if m.command == M.MAV_CMD_BATTERY_RESET]
    assert (reset.param1, reset.param2) == (1.0, 40.0)  # mask 1: battery instance 0


async def test_out_of_range_percent_is_refused() -> None:
    async with fake_vehicle() as fake, MavlinkLink(fake.connection, 1) as link:
        with pytest.raises(ValueError, match="percent"):
            await Vehicle(link).set_battery_remaining(101.0)
