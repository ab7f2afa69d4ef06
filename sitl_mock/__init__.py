"""Built-in MAVLink vehicles (ArduCopter/ArduRover-like) powered by the paper's energy models.

`MockFleet` runs a fleet file's world and serves each vehicle as its own
MAVLink endpoint over loopback; `World` is the pure simulation underneath.
"""

from sitl_mock.faults import BatteryDrop, FaultConfig, FaultModel
from sitl_mock.server import MockFleet
from sitl_mock.transport import ConnectionSpec, TransportError, parse_connection
from sitl_mock.world import Kinematics, LandedState, World

__all__ = [
    "BatteryDrop",
    "ConnectionSpec",
    "FaultConfig",
    "FaultModel",
    "Kinematics",
    "LandedState",
    "MockFleet",
    "TransportError",
    "World",
    "parse_connection",
]
