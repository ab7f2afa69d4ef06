"""Real ArduPilot autopilots for the bridge: find the SITL binaries, run one per vehicle.

from gcs_bridge.sitl import SitlFleet, find_ardupilot

async with SitlFleet(fleet, find_ardupilot(), speedup=5) as sitl:
    ...  # sitl.bridge_fleet(): the fleet with each vehicle on its instance's SERIAL0
"""

from gcs_bridge.sitl.errors import (
    ArdupilotNotFound,
    SitlConfigError,
    SitlError,
    SitlExited,
    SitlInstanceError,
    SitlNotReady,
)
from gcs_bridge.sitl.harness import SitlFleet, SitlInstance
from gcs_bridge.sitl.locate import ENV_VAR, default_location, find_ardupilot
from gcs_bridge.sitl.probe import Readiness, measure_clock_rate, wait_ready
from gcs_bridge.sitl.spec import Frame, InstanceSpec, plan_instances, vehicle_params
from gcs_bridge.state.clock import ClockRate, ClockSample

__all__ = [
    "ENV_VAR",
    "ArdupilotNotFound",
    "ClockRate",
    "ClockSample",
    "Frame",
    "InstanceSpec",
    "Readiness",
    "SitlConfigError",
    "SitlError",
    "SitlExited",
    "SitlFleet",
    "SitlInstance",
    "SitlInstanceError",
    "SitlNotReady",
    "default_location",
    "find_ardupilot",
    "measure_clock_rate",
    "plan_instances",
    "vehicle_params",
    "wait_ready",
]
