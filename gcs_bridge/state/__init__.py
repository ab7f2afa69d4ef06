"""The live run's state, as narrow collaborators with one writer each (see `gcs_bridge.session`)."""

from gcs_bridge.state.clock import MissionClock
from gcs_bridge.state.events import Activity, Counters, EventLog
from gcs_bridge.state.pads import PadSchedule
from gcs_bridge.state.placement import Placement, is_airborne, mode_hint, place_of
from gcs_bridge.state.plans import ActivePlan, PlanBoard
from gcs_bridge.state.rendezvous import RendezvousBoard
from gcs_bridge.state.sites import SiteTracker
from gcs_bridge.state.telemetry import FleetTelemetry
from gcs_bridge.state.waiting import Waiter

__all__ = [
    "ActivePlan",
    "Activity",
    "Counters",
    "EventLog",
    "FleetTelemetry",
    "MissionClock",
    "PadSchedule",
    "Placement",
    "PlanBoard",
    "RendezvousBoard",
    "SiteTracker",
    "Waiter",
    "is_airborne",
    "mode_hint",
    "place_of",
]
