"""Which task sites have been seen: from telemetry only, never from the plan.

A task site counts as visited when some vehicle's reported position comes
within the visit radius (plan-format rule 4).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from planner.model.plan import TaskSitePoint

__all__ = ["SiteTracker"]


class SiteTracker:
    """Which task sites some vehicle has been reported within the visit radius of."""

    def __init__(self, sites: Iterable[TaskSitePoint], radius_m: float) -> None:
        self.sites = tuple(sites)
        self.radius_m = radius_m
        self.visited: dict[str, tuple[float, str]] = {}  # site -> (mission time, vehicle)

    def update(self, vehicle_id: str, t: float, x: float, y: float) -> list[str]:
        """Record a position; the ids of the sites it visits for the first time."""
        new = []
        for s in self.sites:
            if s.id not in self.visited and math.dist((x, y), (s.x, s.y)) <= self.radius_m:
                self.visited[s.id] = (t, vehicle_id)
                new.append(s.id)
        return new

    def left(self) -> tuple[TaskSitePoint, ...]:
        return tuple(s for s in self.sites if s.id not in self.visited)

    @property
    def done(self) -> bool:
        return len(self.visited) == len(self.sites)
