"""The plan being flown, the requests for a new one, and what the planner is doing.

Written by the replanning loop (`adopt`, `status`) and by whoever sees that the
incumbent no longer describes the fleet (`request_replan`: an executor whose
vehicle is off the plan, a link that came back); read by the executors, which
follow the active plan's version.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass

from gcs_bridge.missions.items import VehicleMissions
from gcs_bridge.state.waiting import Waiter
from planner.model.plan import Plan

__all__ = ["ActivePlan", "PlanBoard"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ActivePlan:
    """The plan being flown: plan time 0 is mission time `t0`; missions chosen per vehicle."""

    plan: Plan
    t0: float
    missions: Mapping[str, VehicleMissions]
    version: int
    changed: frozenset[str]  # vehicles whose missions differ from the previous plan's

    def mission_time(self, plan_t: float) -> float:
        return self.t0 + plan_t


class PlanBoard:
    """The active plan and the pending replan request (one event loop; no locks)."""

    def __init__(self, waiter: Waiter) -> None:
        self.waiter = waiter
        self.active: ActivePlan | None = None
        self.replan_requested = False
        self.stale: str | None = None  # why the active plan can no longer be flown
        self.status = "starting"  # what the planner is doing, for the operator's view

    def adopt(self, active: ActivePlan) -> None:
        self.active = active
        self.stale = None
        self.waiter.poke()

    def request_replan(self, why: str, *, stale: bool = False) -> None:
        """Plan again at once, from the state as it is now; `stale`: the active plan cannot
        be flown any more (a rendezvous was given up), so any plan that fits replaces it."""
        log.info("replan requested%s: %s", " (the plan is stale)" if stale else "", why)
        self.replan_requested = True
        if stale:
            self.stale = why
        self.waiter.poke()

    def take_request(self) -> bool:
        """Whether a replan was requested since the last call; clears the request."""
        asked, self.replan_requested = self.replan_requested, False
        return asked
