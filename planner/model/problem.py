"""The planning model (world, vehicles, rules) and the planning problem (a model, x0, sites).

Kept apart from the builders (`from_fleet`, `with_state`) and the results
(`planner.model.plan.Plan`), after PyVRP's ProblemData / Model / Result
split. The fleet file is read once, here: solvers and the continuous model
see only the planner's own frozen types.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

from planner.model.plan import TaskSitePoint
from planner.model.transition import SystemState, VehicleState
from planner.model.world import World
from vehicle_models.fleet import FleetConfig, PlannerSettings, Vehicle
from vehicle_models.specs import GroundRules, UavSpec, UgvSpec

__all__ = [
    "Agent",
    "Discretisation",
    "PlanningModel",
    "PlanningProblem",
    "UavAgent",
    "UgvAgent",
]


@dataclass(frozen=True, slots=True)
class UavAgent:
    """A UAV as the planner sees it: id, physics and the energy it must keep."""

    id: str
    spec: UavSpec
    reserve_j: float
    type: Literal["uav"] = "uav"

    @property
    def capacity_j(self) -> float:
        return self.spec.capacity_j

    @property
    def max_speed_mps(self) -> float:
        return self.spec.max_speed_mps


@dataclass(frozen=True, slots=True)
class UgvAgent:
    """A UGV as the planner sees it: id, physics (pads included) and its reserve."""

    id: str
    spec: UgvSpec
    reserve_j: float
    type: Literal["ugv"] = "ugv"

    @property
    def capacity_j(self) -> float:
        return self.spec.capacity_j

    @property
    def max_speed_mps(self) -> float:
        return self.spec.max_speed_mps


Agent = UavAgent | UgvAgent


@dataclass(frozen=True, slots=True)
class Discretisation:
    """The parameters of the sampled system S_d (paper, Section VI-B)."""

    time_step_s: float = 300.0  # gamma_d
    road_spacing_m: float = 1200.0
    grid_spacing_m: float = 1500.0
    uav_energy_levels: int = 100
    ugv_energy_levels: int = 1000
    max_horizon_steps: int = 60

    @staticmethod
    def of(settings: PlannerSettings) -> Discretisation:
        return Discretisation(
            time_step_s=settings.time_step_s,
            road_spacing_m=settings.road_spacing_m,
            grid_spacing_m=settings.grid_spacing_m,
            uav_energy_levels=settings.uav_energy_levels,
            ugv_energy_levels=settings.ugv_energy_levels,
            max_horizon_steps=settings.max_horizon_steps,
        )


@dataclass(frozen=True)
class PlanningModel:
    """What the continuous model and every solver plan with: world, vehicles, ground rules.

    Built once from the fleet file; immutable, so it can be sent to worker processes.
    """

    world: World
    agents: tuple[Agent, ...]
    rules: GroundRules

    @property
    def uavs(self) -> tuple[UavAgent, ...]:
        return tuple(a for a in self.agents if isinstance(a, UavAgent))

    @property
    def ugvs(self) -> tuple[UgvAgent, ...]:
        return tuple(a for a in self.agents if isinstance(a, UgvAgent))

    def agent(self, agent_id: str) -> Agent:
        for a in self.agents:
            if a.id == agent_id:
                return a
        raise KeyError(agent_id)

    def uav(self, agent_id: str) -> UavAgent:
        a = self.agent(agent_id)
        if not isinstance(a, UavAgent):
            raise KeyError(f"{agent_id} is not a UAV")
        return a

    def ugv(self, agent_id: str) -> UgvAgent:
        a = self.agent(agent_id)
        if not isinstance(a, UgvAgent):
            raise KeyError(f"{agent_id} is not a UGV")
        return a

    @staticmethod
    def from_fleet(
        fleet: FleetConfig, world: World | None = None, *, reserve_fraction: float | None = None
    ) -> PlanningModel:
        """The fleet file's model; `reserve_fraction` replaces the file's reserve if given."""
        fraction = fleet.planner.reserve_fraction if reserve_fraction is None else reserve_fraction
        return PlanningModel(
            world=World.from_fleet(fleet) if world is None else world,
            agents=tuple(_agent(fleet, v, fraction * v.battery_j) for v in fleet.vehicles),
            rules=fleet.ground_rules(),
        )


def _agent(fleet: FleetConfig, v: Vehicle, reserve_j: float) -> Agent:
    if v.type == "uav":
        return UavAgent(v.id, fleet.uav_spec(v), reserve_j)
    return UgvAgent(v.id, fleet.ugv_spec(v), reserve_j)


@dataclass(frozen=True)
class PlanningProblem:
    """Everything a solver needs: the model, S_d's parameters, x0 and the sites still to visit."""

    model: PlanningModel
    settings: Discretisation
    start: SystemState
    sites: tuple[TaskSitePoint, ...]

    @property
    def world(self) -> World:
        return self.model.world

    @property
    def agents(self) -> tuple[Agent, ...]:
        return self.model.agents

    @property
    def rules(self) -> GroundRules:
        return self.model.rules

    @property
    def uavs(self) -> tuple[UavAgent, ...]:
        return self.model.uavs

    @property
    def ugvs(self) -> tuple[UgvAgent, ...]:
        return self.model.ugvs

    def agent(self, agent_id: str) -> Agent:
        return self.model.agent(agent_id)

    def uav(self, agent_id: str) -> UavAgent:
        return self.model.uav(agent_id)

    def ugv(self, agent_id: str) -> UgvAgent:
        return self.model.ugv(agent_id)

    @staticmethod
    def from_fleet(
        fleet: FleetConfig, world: World | None = None, *, reserve_fraction: float | None = None
    ) -> PlanningProblem:
        """The problem at mission start: every vehicle at its start, landed, initial energy."""
        model = PlanningModel.from_fleet(fleet, world, reserve_fraction=reserve_fraction)
        return PlanningProblem(
            model=model,
            settings=Discretisation.of(fleet.planner),
            start=start_state(fleet),
            sites=model.world.task_sites,
        )

    def with_state(
        self, start: SystemState, sites: tuple[TaskSitePoint, ...] | None = None
    ) -> PlanningProblem:
        """The same problem from another initial state (replanning), optionally fewer sites."""
        return replace(self, start=start, sites=self.sites if sites is None else sites)


def start_state(fleet: FleetConfig) -> SystemState:
    """x0 of the fleet file: every vehicle at its start, landed, with its initial energy."""
    states = []
    for v in fleet.vehicles:
        x, y = fleet.start_xy(v)
        host = v.start if v.type == "uav" and isinstance(v.start, str) else None
        states.append(VehicleState(v.id, v.type, x, y, v.energy0_j, host=host))
    return SystemState(tuple(states), 0.0)
