"""Built-in MAVLink vehicles (ArduCopter/ArduRover-like) powered by the paper's energy models.

`MockFleet` runs a fleet file's world and serves each vehicle as its own
MAVLink endpoint over loopback; `World` is the pure simulation underneath.
"""

from sitl_mock.faults import BatteryDrop, Failsafe, FaultConfig, FaultModel
from sitl_mock.items import LandedState
from sitl_mock.server import MockFleet
from sitl_mock.transport import (
    ConnectionSpec,
    ConnectionStringError,
    TransportError,
    parse_connection,
    servable,
    vehicle_listens,
)
from sitl_mock.world import Kinematics, World

__all__ = [
    "BatteryDrop",
    "ConnectionSpec",
    "ConnectionStringError",
    "Failsafe",
    "FaultConfig",
    "FaultModel",
    "Kinematics",
    "LandedState",
    "MockFleet",
    "TransportError",
    "World",
    "parse_connection",
    "servable",
    "vehicle_listens",
]
