"""Start a SITL pack at the fleet file's initial energy (MAV_CMD_BATTERY_RESET).

No parameter sets a pack's charge: ArduPilot starts every battery monitor
full. MAV_CMD_BATTERY_RESET (param1 battery mask, param2 remaining %) sets it
and scales energy_consumed / current_consumed to match (measured on 4.5.7:
50 % of a 287.7 kJ pack gives energy_consumed 1438 hJ). It is ACKed ACCEPTED
even for a mask that selects no monitor, so the outcome is read back from
BATTERY_STATUS.battery_remaining rather than trusted from the ACK.
"""

from __future__ import annotations

import asyncio

from pymavlink.dialects.v20 import ardupilotmega as M

from gcs_bridge.sitl.errors import SitlInstanceError
from gcs_bridge.sitl.probe import Readiness, connect_probe

__all__ = ["FIRST_BATTERY", "set_remaining"]

FIRST_BATTERY = 1  # battery mask bit 0: the first monitor, the only one SITL simulates
_BATTERY_STATUS_US = 200_000


async def set_remaining(
    address: tuple[str, int],
    system_id: int,
    percent: float,
    *,
    name: str,
    timeout_s: float = 10.0,
) -> None:
    """Set the first pack to `percent` over the probe port, confirmed by BATTERY_STATUS.

    `SitlInstanceError` naming `name` if the autopilot refuses or does not confirm in time.
    """
    state = Readiness(system_id)
    acked = False
    try:
        async with asyncio.timeout(timeout_s), connect_probe(address, state) as probe:
            probe.request(system_id, {M.MAVLINK_MSG_ID_BATTERY_STATUS: _BATTERY_STATUS_US})
            probe.command(system_id, M.MAV_CMD_BATTERY_RESET, FIRST_BATTERY, percent)
            async for msg in probe.messages():
                if msg.get_srcSystem() != system_id:
                    continue
                if _is_reset_ack(msg):
                    _require_accepted(name, msg.result)
                    acked = True
                elif acked and _shows(msg, percent):
                    return
    except TimeoutError as exc:
        raise SitlInstanceError(
            name, f"battery not set to {percent:.1f} % within {timeout_s:g} s"
        ) from exc
    raise SitlInstanceError(name, "probe connection closed while setting the battery")


def _is_reset_ack(msg: M.MAVLink_message) -> bool:
    return isinstance(msg, M.MAVLink_command_ack_message) and (
        msg.command == M.MAV_CMD_BATTERY_RESET
    )


def _shows(msg: M.MAVLink_message, percent: float) -> bool:
    """A BATTERY_STATUS of the first pack at `percent` (battery_remaining is whole %)."""
    return (
        isinstance(msg, M.MAVLink_battery_status_message)
        and msg.id == 0
        and abs(msg.battery_remaining - percent) <= 1.0
    )


def _require_accepted(name: str, result: int) -> None:
    if result != M.MAV_RESULT_ACCEPTED:
        label = M.enums["MAV_RESULT"][result].name if result in M.enums["MAV_RESULT"] else result
        raise SitlInstanceError(name, f"MAV_CMD_BATTERY_RESET refused: {label}")
