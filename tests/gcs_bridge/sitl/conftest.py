"""Fixtures of the SITL harness tests: the SITL folder (or a skip), small fleets, a pymavlink peer.

The fleets are configs/fleet-ardupilot-sitl.yaml trimmed to uav1 and ugv1 and
moved to SITL instances no one else uses by default (10 and 11), so a SITL a
developer runs on 5760 does not collide with the tests.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as M

from gcs_bridge.sitl import find_ardupilot
from tests.paths import ROOT
from vehicle_models.fleet import FleetConfig, load_fleet

SITL_FLEET = ROOT / "configs" / "fleet-ardupilot-sitl.yaml"
SPEEDUP = 8.0
READY_TIMEOUT_S = 90.0
DEPOT_B = (1010.0, 13400.0)


@pytest.fixture(scope="session")
def ardupilot() -> Path:
    """The SITL folder find_ardupilot() finds, else the SITL tests are skipped."""
    found = find_ardupilot()
    if found is None:
        pytest.skip(
            "ArduPilot SITL not found: set GCS_BRIDGE_ARDUPILOT "
            "or put it in ../shared/ardupilot-sitl"
        )
    return found


def trimmed_fleet(ports: dict[str, int], **changes: dict[str, Any]) -> FleetConfig:
    """configs/fleet-ardupilot-sitl.yaml with only the vehicles in `ports`, on those ports."""
    fleet = load_fleet(SITL_FLEET)
    vehicles = []
    for v in fleet.vehicles:
        if v.id in ports:
            update = {"connection": f"tcp:127.0.0.1:{ports[v.id]}", **changes.get(v.id, {})}
            vehicles.append(v.model_copy(update=update))
    return fleet.model_copy(update={"vehicles": vehicles})


def mav_client(connection: str) -> Any:
    """An independent pymavlink peer (blocking: call it through asyncio.to_thread)."""
    return mavutil.mavlink_connection(connection, source_system=250, source_component=190)


def recv(conn: Any, msg_type: str, system_id: int, timeout_s: float = 20.0) -> Any:
    """The next `msg_type` from system `system_id`; TimeoutError if none within `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        msg = conn.recv_match(type=msg_type, blocking=True, timeout=min(left, 1.0))
        if msg is not None and msg.get_srcSystem() == system_id:
            return msg
    raise TimeoutError(f"no {msg_type} from system {system_id} within {timeout_s:g} s")


def request_message(conn: Any, system_id: int, msg_id: int) -> None:
    """MAV_CMD_REQUEST_MESSAGE (param1 message id): the autopilot sends it once."""
    conn.mav.command_long_send(
        system_id, M.MAV_COMP_ID_AUTOPILOT1, M.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, 0, 0, 0, 0, 0, 0
    )


def read_param(conn: Any, system_id: int, name: str, timeout_s: float = 20.0) -> float:
    """PARAM_REQUEST_READ by name (index -1) and its PARAM_VALUE."""
    conn.mav.param_request_read_send(system_id, M.MAV_COMP_ID_AUTOPILOT1, name.encode(), -1)
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        msg = recv(conn, "PARAM_VALUE", system_id, left)
        if msg.param_id == name:
            return float(msg.param_value)
    raise TimeoutError(f"no PARAM_VALUE {name}")


def alive(pid: int) -> bool:
    """A process `pid` exists and is not a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"
