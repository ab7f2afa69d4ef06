"""The planning problem: world, agents, initial state x0 and the task sites still to visit.

Kept apart from the builders (`from_fleet`, `with_state`) and the results
(`planner.model.plan.Plan`), after PyVRP's ProblemData / Model / Result split.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

from planner.model.plan import TaskSitePoint
from planner.model.transition import SystemState, VehicleState
from planner.model.world import World
from vehicle_models.fleet import FleetConfig, PlannerSettings
from vehicle_models.specs import GroundRules, UavSpec, UgvSpec

__all__ = ["Agent", "PlanningProblem"]


@dataclass(frozen=True, slots=True)
class Agent:
    """One vehicle as the planner sees it: id, kind, physics and reserve."""

    id: str
    type: Literal["uav", "ugv"]
    uav: UavSpec | None
    ugv: UgvSpec | None
    reserve_j: float

    @property
    def capacity_j(self) -> float:
        spec = self.uav if self.uav is not None else self.ugv
        if spec is None:
            raise ValueError(f"agent {self.id} has no spec")
        return spec.capacity_j

    @property
    def max_speed_mps(self) -> float:
        spec = self.uav if self.uav is not None else self.ugv
        if spec is None:
            raise ValueError(f"agent {self.id} has no spec")
        return spec.max_speed_mps


@dataclass(frozen=True)
class PlanningProblem:
    """Everything a solver needs; immutable, so it can be sent to worker processes."""

    fleet: FleetConfig
    world: World
    agents: tuple[Agent, ...]
    start: SystemState
    sites: tuple[TaskSitePoint, ...]
    rules: GroundRules

    @property
    def settings(self) -> PlannerSettings:
        return self.fleet.planner

    @property
    def uavs(self) -> tuple[Agent, ...]:
        return tuple(a for a in self.agents if a.type == "uav")

    @property
    def ugvs(self) -> tuple[Agent, ...]:
        return tuple(a for a in self.agents if a.type == "ugv")

    def agent(self, agent_id: str) -> Agent:
        for a in self.agents:
            if a.id == agent_id:
                return a
        raise KeyError(agent_id)

    @staticmethod
    def from_fleet(fleet: FleetConfig, world: World | None = None) -> PlanningProblem:
        """The problem at mission start: every vehicle at its start, landed, initial energy."""
        w = World.from_fleet(fleet) if world is None else world
        agents = []
        states = []
        for v in fleet.vehicles:
            x, y = fleet.start_xy(v)
            if v.type == "uav":
                agents.append(Agent(v.id, "uav", fleet.uav_spec(v), None, fleet.reserve_j(v)))
                host = v.start if isinstance(v.start, str) else None
                states.append(VehicleState(v.id, "uav", x, y, v.energy0_j, host=host))
            else:
                agents.append(Agent(v.id, "ugv", None, fleet.ugv_spec(v), fleet.reserve_j(v)))
                states.append(VehicleState(v.id, "ugv", x, y, v.energy0_j))
        return PlanningProblem(
            fleet=fleet,
            world=w,
            agents=tuple(agents),
            start=SystemState(tuple(states), 0.0),
            sites=w.task_sites,
            rules=fleet.ground_rules(),
        )

    def with_state(
        self, start: SystemState, sites: tuple[TaskSitePoint, ...] | None = None
    ) -> PlanningProblem:
        """The same problem from another initial state (replanning), optionally fewer sites."""
        return replace(self, start=start, sites=self.sites if sites is None else sites)
