"""The bridge's MAVLink layer: links, mission, command and parameter clients, telemetry,
what the autopilot says (STATUSTEXT, mode changes), pre-flight facts, tlogs.

from gcs_bridge.mavlink import MavlinkLink, Vehicle, MissionItem

async with MavlinkLink("tcp:127.0.0.1:5760", target_system=1) as link:
    async with Vehicle(link, vehicle_id="uav1") as uav:
        await uav.set_mode("GUIDED")
        await uav.arm()  # asked again after a refusal; CommandRejected carries the reason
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
from gcs_bridge.mavlink.commands import (
    REFUSAL_BACKOFF,
    CommandAck,
    CommandClient,
    MavFrame,
    MavResult,
    retry_refusals,
)
from gcs_bridge.mavlink.errors import (
    CommandError,
    CommandNotConfirmed,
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
from gcs_bridge.mavlink.mission import MissionClient, MissionItem, MissionResult, has_location
from gcs_bridge.mavlink.modes import ModeChange
from gcs_bridge.mavlink.params import ParamClient, Params
from gcs_bridge.mavlink.preflight import (
    Finding,
    Level,
    MissionFacts,
    PreflightReport,
    build_report,
    preflight_params,
)
from gcs_bridge.mavlink.statustext import Severity, StatusText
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
    "REFUSAL_BACKOFF",
    "UNKNOWN",
    "Autopilot",
    "Backoff",
    "BatteryState",
    "ChargeState",
    "CommandAck",
    "CommandClient",
    "CommandError",
    "CommandNotConfirmed",
    "CommandRejected",
    "CommandTimeout",
    "ConnectionSpec",
    "ConnectionStringError",
    "Finding",
    "Heartbeat",
    "HeartbeatTimeout",
    "LandedState",
    "Level",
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
    "MissionFacts",
    "MissionItem",
    "MissionMismatch",
    "MissionRejected",
    "MissionResult",
    "MissionTimeout",
    "ModeChange",
    "ModeNotSupported",
    "ParamClient",
    "Params",
    "PreflightReport",
    "Severity",
    "StatusText",
    "Telemetry",
    "TelemetryState",
    "TlogWriter",
    "TransportUnavailable",
    "Vehicle",
    "autopilot_for",
    "build_report",
    "has_location",
    "open_vehicle",
    "parse_connection",
    "preflight_params",
    "retry_refusals",
]
