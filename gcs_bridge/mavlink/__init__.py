"""The bridge's MAVLink layer: links, mission and command clients, telemetry, tlogs.

from gcs_bridge.mavlink import MavlinkLink, Vehicle, MissionItem

async with MavlinkLink("tcp:127.0.0.1:5760", target_system=1) as link:
    async with Vehicle(link, vehicle_id="uav1") as uav:
        await uav.set_mode("GUIDED")
        await uav.arm()
"""

from gcs_bridge.mavlink.autopilot import (
    ARDUCOPTER,
    ARDUPILOT,
    ARDUPLANE,
    ARDUROVER,
    PX4,
    UNKNOWN,
    Autopilot,
    autopilot_for,
)
from gcs_bridge.mavlink.codec import MavlinkCodec
from gcs_bridge.mavlink.commands import CommandAck, CommandClient, MavFrame, MavResult
from gcs_bridge.mavlink.errors import (
    CommandError,
    CommandRejected,
    CommandTimeout,
    ConnectionStringError,
    HeartbeatTimeout,
    LinkLost,
    MavlinkError,
    MissionError,
    MissionMismatch,
    MissionRejected,
    MissionTimeout,
    ModeNotSupported,
    TransportUnavailable,
)
from gcs_bridge.mavlink.link import (
    DEFAULT_RATES_HZ,
    Heartbeat,
    LinkEvent,
    LinkEventKind,
    LinkState,
    MavlinkLink,
)
from gcs_bridge.mavlink.mission import MissionClient, MissionItem, MissionResult
from gcs_bridge.mavlink.telemetry import (
    BatteryState,
    ChargeState,
    LandedState,
    Telemetry,
    TelemetryState,
)
from gcs_bridge.mavlink.tlog import TlogWriter
from gcs_bridge.mavlink.transport import Backoff, ConnectionSpec, parse_connection
from gcs_bridge.mavlink.vehicle import Vehicle, open_vehicle

__all__ = [
    "ARDUCOPTER",
    "ARDUPILOT",
    "ARDUPLANE",
    "ARDUROVER",
    "DEFAULT_RATES_HZ",
    "PX4",
    "UNKNOWN",
    "Autopilot",
    "Backoff",
    "BatteryState",
    "ChargeState",
    "CommandAck",
    "CommandClient",
    "CommandError",
    "CommandRejected",
    "CommandTimeout",
    "ConnectionSpec",
    "ConnectionStringError",
    "Heartbeat",
    "HeartbeatTimeout",
    "LandedState",
    "LinkEvent",
    "LinkEventKind",
    "LinkLost",
    "LinkState",
    "MavFrame",
    "MavResult",
    "MavlinkCodec",
    "MavlinkError",
    "MavlinkLink",
    "MissionClient",
    "MissionError",
    "MissionItem",
    "MissionMismatch",
    "MissionRejected",
    "MissionResult",
    "MissionTimeout",
    "ModeNotSupported",
    "Telemetry",
    "TelemetryState",
    "TlogWriter",
    "TransportUnavailable",
    "Vehicle",
    "autopilot_for",
    "open_vehicle",
    "parse_connection",
]
