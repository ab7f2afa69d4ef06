"""Plans as MAVLink missions: a UAV's legs between dockings, a UGV's route with its holds, WPL."""

from gcs_bridge.missions.items import (
    Hold,
    Leg,
    MissionItem,
    Rendezvous,
    VehicleMissions,
    missions_changed,
)
from gcs_bridge.missions.legs import plan_to_missions
from gcs_bridge.missions.wpl import from_wpl, to_wpl

__all__ = [
    "Hold",
    "Leg",
    "MissionItem",
    "Rendezvous",
    "VehicleMissions",
    "from_wpl",
    "missions_changed",
    "plan_to_missions",
    "to_wpl",
]
