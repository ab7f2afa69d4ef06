"""The fleet file: the world (map, roads, depots, sites), the vehicles, the planner settings.

It lives beside the physics because everything that simulates or plans needs
the same description of the vehicles and the world they move in: the planner
and the bridge read it, and so does the mock autopilot, which may only depend
on `vehicle_models`. Loading validates everything once; a broken file raises
`FleetConfigError` with one line naming the field and the problem.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Annotated, Literal

import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from vehicle_models.connection import parse_connection
from vehicle_models.power import ChargeCurve
from vehicle_models.specs import GroundRules, UavSpec, UgvSpec

__all__ = [
    "Depot",
    "FleetConfig",
    "FleetConfigError",
    "MockSettings",
    "PlannerSettings",
    "Road",
    "Rules",
    "TaskSite",
    "Vehicle",
    "load_fleet",
    "parse_fleet",
]

PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Coordinate = Annotated[float, Field(allow_inf_nan=False)]
Ident = Annotated[str, Field(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_.-]+$")]


def _connection_string(text: str) -> str:
    parse_connection(text)  # a ValueError naming the problem; the string is kept as written
    return text


# A MAVLink connection string (vehicle_models.connection), checked at load.
ConnectionString = Annotated[str, AfterValidator(_connection_string)]

BASE_TCP_PORT = 5760
PORT_STRIDE = 10


class FleetConfigError(ValueError):
    """The fleet file cannot be used; the message is one line naming the field."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Origin(_Model):
    """Geodetic origin of the local ENU frame (x east, y north, metres)."""

    lat: Annotated[float, Field(ge=-90, le=90)]
    lon: Annotated[float, Field(ge=-180, le=180)]
    alt: Coordinate = 0.0


class Bounds(_Model):
    x_min: Coordinate = 0.0
    x_max: Coordinate
    y_min: Coordinate = 0.0
    y_max: Coordinate

    @model_validator(mode="after")
    def _ordered(self) -> Bounds:
        if self.x_max <= self.x_min or self.y_max <= self.y_min:
            raise ValueError("x_max/y_max must exceed x_min/y_min")
        return self


class Road(_Model):
    """A road polyline in local metres; the UGV moves on roads only."""

    id: Ident
    points: Annotated[list[tuple[Coordinate, Coordinate]], Field(min_length=2)]


class Depot(_Model):
    id: Ident
    x: Coordinate
    y: Coordinate
    charges_uavs: bool = True
    uav_pads: Annotated[int, Field(ge=0)] | None = None  # None: as many as needed
    ugv_swap: bool = True


class TaskSite(_Model):
    id: Ident
    x: Coordinate
    y: Coordinate


class Position(_Model):
    x: Coordinate
    y: Coordinate


class Vehicle(_Model):
    """One vehicle of the fleet; `start` is a depot id or a position."""

    id: Ident
    type: Literal["uav", "ugv"]
    start: Ident | Position
    battery_j: PositiveFloat
    initial_energy_j: NonNegFloat | None = None
    max_speed_mps: PositiveFloat
    pads: Annotated[int, Field(ge=0, le=16)] = 0
    connection: ConnectionString | None = None
    system_id: Annotated[int, Field(ge=1, le=254)] | None = None
    cruise_alt_m: PositiveFloat = 30.0

    @model_validator(mode="after")
    def _consistent(self) -> Vehicle:
        if self.initial_energy_j is not None and self.initial_energy_j > self.battery_j:
            raise ValueError("initial_energy_j must not exceed battery_j")
        if self.type == "uav" and self.pads:
            raise ValueError("pads: only a UGV carries charging pads")
        return self

    @property
    def energy0_j(self) -> float:
        return self.battery_j if self.initial_energy_j is None else self.initial_energy_j


class Rules(_Model):
    """Scenario rules beyond the paper's model (the defaults are the paper's)."""

    off_pad_landing: bool = True
    landing_time_s: NonNegFloat = 0.0
    landing_energy_j: NonNegFloat = 0.0
    takeoff_time_s: NonNegFloat = 0.0
    takeoff_energy_j: NonNegFloat = 0.0
    ugv_charge_efficiency: Annotated[float, Field(ge=1.0, le=10.0)] = 1.0
    ugv_max_speed_docking_mps: PositiveFloat | None = None
    ugv_max_speed_charging_mps: PositiveFloat | None = None
    single_pad_operations: bool = False
    dock_radius_m: PositiveFloat = 30.0
    visit_radius_m: PositiveFloat = 50.0
    road_tolerance_m: PositiveFloat = 10.0


class PlannerSettings(_Model):
    time_step_s: PositiveFloat = 300.0  # gamma_d
    road_spacing_m: PositiveFloat = 1200.0
    grid_spacing_m: PositiveFloat = 1500.0
    uav_energy_levels: Annotated[int, Field(ge=10, le=100_000)] = 100
    ugv_energy_levels: Annotated[int, Field(ge=10, le=100_000)] = 1000
    compute_budget_s: PositiveFloat = 60.0
    step_s: PositiveFloat = 300.0  # gamma_step of the shrinking-horizon execution
    reserve_fraction: Annotated[float, Field(ge=0.0, lt=1.0)] = 0.0
    max_horizon_steps: Annotated[int, Field(ge=1, le=500)] = 60
    solvers: Annotated[list[str], Field(min_length=1)] = ["tdo"]


class MockSettings(_Model):
    """`enabled`: the vehicles are the built-in `sitl-mock`, started by the bridge."""

    enabled: bool = True
    speedup: PositiveFloat = 1.0


class MqttSettings(_Model):
    url: str | None = None
    prefix: str = "gcs-bridge"


class FleetConfig(_Model):
    scenario: Ident
    origin: Origin
    map: Bounds
    roads: Annotated[list[Road], Field(min_length=1)]
    depots: list[Depot] = []
    vehicles: Annotated[list[Vehicle], Field(min_length=1)]
    task_sites: list[TaskSite] | None = None  # None: the roads sampled at road_spacing_m
    rules: Rules = Rules()
    planner: PlannerSettings = PlannerSettings()
    mock: MockSettings = MockSettings()
    mqtt: MqttSettings = MqttSettings()

    @field_validator("vehicles")
    @classmethod
    def _unique_vehicles(cls, vehicles: list[Vehicle]) -> list[Vehicle]:
        _require_unique([v.id for v in vehicles], "vehicle id")
        ids = [v.system_id for v in vehicles if v.system_id is not None]
        _require_unique([str(i) for i in ids], "system_id")
        return vehicles

    @field_validator("depots")
    @classmethod
    def _unique_depots(cls, depots: list[Depot]) -> list[Depot]:
        _require_unique([d.id for d in depots], "depot id")
        return depots

    @model_validator(mode="after")
    def _references(self) -> FleetConfig:
        depot_ids = {d.id for d in self.depots}
        for v in self.vehicles:
            if isinstance(v.start, str) and v.start not in depot_ids:
                raise ValueError(f"vehicle {v.id}: start {v.start!r} is not a depot id")
        if self.task_sites is not None:
            _require_unique([s.id for s in self.task_sites], "task site id")
        return self

    # Derived views -------------------------------------------------------

    @property
    def uavs(self) -> list[Vehicle]:
        return [v for v in self.vehicles if v.type == "uav"]

    @property
    def ugvs(self) -> list[Vehicle]:
        return [v for v in self.vehicles if v.type == "ugv"]

    def depot(self, depot_id: str) -> Depot:
        for d in self.depots:
            if d.id == depot_id:
                return d
        raise KeyError(depot_id)

    def start_xy(self, vehicle: Vehicle) -> tuple[float, float]:
        if isinstance(vehicle.start, str):
            d = self.depot(vehicle.start)
            return (d.x, d.y)
        return (vehicle.start.x, vehicle.start.y)

    def connection(self, vehicle: Vehicle) -> str:
        """The MAVLink connection string; by default SITL's tcp:127.0.0.1:5760 + 10 i."""
        if vehicle.connection is not None:
            return vehicle.connection
        index = self.vehicles.index(vehicle)
        return f"tcp:127.0.0.1:{BASE_TCP_PORT + PORT_STRIDE * index}"

    def system_id(self, vehicle: Vehicle) -> int:
        if vehicle.system_id is not None:
            return vehicle.system_id
        return self.vehicles.index(vehicle) + 1

    def vehicle(self, vehicle_id: str) -> Vehicle:
        for v in self.vehicles:
            if v.id == vehicle_id:
                return v
        raise KeyError(vehicle_id)

    def uav_spec(self, vehicle: Vehicle) -> UavSpec:
        # The paper's charging knee sits at 270.4/287.7 of capacity; scale it with the battery.
        knee = vehicle.battery_j * (270_400.0 / 287_700.0)
        return UavSpec(
            capacity_j=vehicle.battery_j,
            max_speed_mps=vehicle.max_speed_mps,
            charge=ChargeCurve(knee_j=knee, capacity_j=vehicle.battery_j),
        )

    def ugv_spec(self, vehicle: Vehicle) -> UgvSpec:
        return UgvSpec(
            capacity_j=vehicle.battery_j, max_speed_mps=vehicle.max_speed_mps, pads=vehicle.pads
        )

    def ground_rules(self) -> GroundRules:
        r = self.rules
        return GroundRules(
            landing_time_s=r.landing_time_s,
            landing_energy_j=r.landing_energy_j,
            takeoff_time_s=r.takeoff_time_s,
            takeoff_energy_j=r.takeoff_energy_j,
            ugv_charge_efficiency=r.ugv_charge_efficiency,
            off_pad_landing=r.off_pad_landing,
            ugv_max_speed_docking_mps=r.ugv_max_speed_docking_mps,
            ugv_max_speed_charging_mps=r.ugv_max_speed_charging_mps,
            single_pad_operations=r.single_pad_operations,
        )

    def reserve_j(self, vehicle: Vehicle) -> float:
        return self.planner.reserve_fraction * vehicle.battery_j


def _require_unique(values: list[str], what: str) -> None:
    seen: set[str] = set()
    for value in values:
        if value in seen:
            raise ValueError(f"duplicate {what} {value!r}")
        seen.add(value)


def _describe(exc: ValidationError) -> str:
    err = exc.errors(include_url=False)[0]
    loc = ".".join(str(part) for part in err["loc"]) or "(top level)"
    msg = err["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    more = len(exc.errors()) - 1
    suffix = f" (and {more} more problem{'s' if more > 1 else ''})" if more else ""
    return f"{loc}: {msg}{suffix}"


def parse_fleet(data: object, source: str = "<fleet>") -> FleetConfig:
    """Validate an already-parsed fleet document."""
    if not isinstance(data, dict):
        raise FleetConfigError(f"{source}: (top level): expected a mapping of fields")
    try:
        return FleetConfig.model_validate(data)
    except ValidationError as exc:
        raise FleetConfigError(f"{source}: {_describe(exc)}") from exc


def load_fleet(path: str | Path) -> FleetConfig:
    """Read and validate a fleet YAML file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise FleetConfigError(f"{p}: cannot read: {exc.strerror or exc}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise FleetConfigError(f"{p}:{where}: {problem}") from exc
    return parse_fleet(data, str(p))


def polyline_length(points: list[tuple[float, float]]) -> float:
    return sum(math.dist(a, b) for a, b in itertools.pairwise(points))
