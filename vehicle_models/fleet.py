"""The fleet file: the world (map, roads, depots, sites), the vehicles, the planner settings.

It lives beside the physics because everything that simulates or plans needs
the same description of the vehicles and the world they move in: the planner
and the bridge read it, and so does the mock autopilot, which may only depend
on `vehicle_models`. Loading validates everything once; a broken file raises
`FleetConfigError` with one line naming the field and the problem.

One module, over 500 lines: the whole schema, each field with the description
that `docs/fleet-file.md` is generated from.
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
from vehicle_models.power import ChargeCurve, UavPowerCurve, UgvPowerCurve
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

BASE_CRUISE_ALT_M = 30.0
LAYER_M = 10.0  # vertical separation of the UAVs' default cruise layers
BASE_TCP_PORT = 5760
PORT_STRIDE = 10


class FleetConfigError(ValueError):
    """The fleet file cannot be used; the message is one line naming the field."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Origin(_Model):
    """Geodetic origin of the local ENU frame (x east, y north, metres)."""

    lat: Annotated[float, Field(ge=-90, le=90)] = Field(
        description="Latitude of the origin, degrees (WGS84)."
    )
    lon: Annotated[float, Field(ge=-180, le=180)] = Field(
        description="Longitude of the origin, degrees (WGS84)."
    )
    alt: Coordinate = Field(
        default=0.0,
        description="Altitude of the origin, m: local heights (z up) are measured from it.",
    )


class Bounds(_Model):
    """The map: the box in local metres that every vehicle stays in."""

    x_min: Coordinate = Field(default=0.0, description="West edge of the map, m.")
    x_max: Coordinate = Field(description="East edge of the map, m; must exceed `x_min`.")
    y_min: Coordinate = Field(default=0.0, description="South edge of the map, m.")
    y_max: Coordinate = Field(description="North edge of the map, m; must exceed `y_min`.")

    @model_validator(mode="after")
    def _ordered(self) -> Bounds:
        if self.x_max <= self.x_min or self.y_max <= self.y_min:
            raise ValueError("x_max/y_max must exceed x_min/y_min")
        return self


class Road(_Model):
    """A road polyline in local metres; the UGV moves on roads only."""

    id: Ident = Field(
        description="The road's id; task sites sampled along it are named after it "
        "(`A00`, `A01`, ...)."
    )
    points: Annotated[list[tuple[Coordinate, Coordinate]], Field(min_length=2)] = Field(
        description="The polyline's vertices as `[x, y]` in metres; roads meet where "
        "vertices of theirs lie within 1 m of each other."
    )


class Depot(_Model):
    """A depot: pads where UAVs land (and charge), and where vehicles may start."""

    id: Ident = Field(
        description="The depot's id, unique; a vehicle's `start` and a plan's dock `host` name it."
    )
    x: Coordinate = Field(description="East of the origin, m.")
    y: Coordinate = Field(description="North of the origin, m.")
    charges_uavs: bool = Field(
        default=True,
        description="Whether a UAV docked here charges; if not, it can only land and wait.",
    )
    uav_pads: Annotated[int, Field(ge=0)] | None = Field(
        default=None,
        description="How many UAVs may be docked here at once; null: as many as need to.",
    )
    ugv_swap: bool = Field(
        default=True,
        description="Whether UGVs swap batteries here, as in the paper; nothing reads it yet "
        "(no planner, check or mock models a swap).",
    )


class TaskSite(_Model):
    """A task site: some vehicle must pass within `rules.visit_radius_m` of it."""

    id: Ident = Field(description="The site's id, unique.")
    x: Coordinate = Field(description="East of the origin, m.")
    y: Coordinate = Field(description="North of the origin, m.")


class Position(_Model):
    """A start position in local metres, instead of a depot id."""

    x: Coordinate = Field(description="East of the origin, m.")
    y: Coordinate = Field(description="North of the origin, m.")


class Vehicle(_Model):
    """One vehicle of the fleet; `start` is a depot id or a position."""

    id: Ident = Field(
        description="The vehicle's id, unique; plan files, missions and records name the "
        "vehicle by it."
    )
    type: Literal["uav", "ugv"] = Field(
        description="`uav`: flies, and docks on depots and UGVs (ArduCopter in the mock); "
        "`ugv`: drives on the roads and carries pads (ArduRover in the mock)."
    )
    start: Ident | Position = Field(
        description="Where the vehicle starts: a depot id (a UAV starts on its pad) or "
        "`{x, y}` in metres (a UAV starts landed there)."
    )
    battery_j: PositiveFloat = Field(
        description="Battery capacity, J; a UAV's charging curve scales with it (its knee "
        "at 270.4/287.7 of it)."
    )
    initial_energy_j: NonNegFloat | None = Field(
        default=None,
        description="Energy at the start, J, at most `battery_j`; null: a full battery.",
    )
    max_speed_mps: PositiveFloat = Field(
        description="Top speed, m/s; no segment of a plan may be faster."
    )
    pads: Annotated[int, Field(ge=0, le=16)] = Field(
        default=0,
        description="Charging pads a UGV carries: how many UAVs may dock on it at once "
        "(a UAV has none).",
    )
    connection: ConnectionString | None = Field(
        default=None,
        description="MAVLink connection string from the ground station's side "
        "(`tcp:HOST:PORT`, `udpin:HOST:PORT`, `udpout:HOST:PORT`, `serial:DEVICE:BAUD`; "
        "`udp:` means `udpout:`), checked at load; null: "
        "`tcp:127.0.0.1:` port 5760 + 10 × the vehicle's index, as for ArduPilot SITL.",
    )
    system_id: Annotated[int, Field(ge=1, le=254)] | None = Field(
        default=None,
        description="MAVLink system id, unique; null: the vehicle's index in `vehicles` plus 1.",
    )
    cruise_alt_m: PositiveFloat | None = Field(
        default=None,
        description="Altitude of a UAV's take-off and waypoints, m above its home "
        "(MAV_FRAME_GLOBAL_RELATIVE_ALT); null: its own layer, 30 m + 10 m × its index "
        "among the UAVs, so that UAVs crossing each other are 10 m apart.",
    )
    power_factor: PositiveFloat = Field(
        default=1.0,
        description="The airframe's power against the paper's curve (Eq. airpower for a UAV, "
        "Eq. gndpower for a UGV): 1.85 for ArduCopter SITL's stock quad, measured by "
        "`benchmarks/bench_sitl_phases.py`; the bridge also measures it in flight and "
        "corrects its plans.",
    )
    charge_source: Literal["vehicle", "bridge"] = Field(
        default="vehicle",
        description="Who knows a UAV's charge on a pad: `vehicle`, its own battery "
        "telemetry (the mock, a smart battery); `bridge`, the ground station, which "
        "integrates the charge curve while it stands on a charging pad and sets the "
        "autopilot's state of charge before take-off (MAV_CMD_BATTERY_RESET), for "
        "autopilots whose battery never rises on a pad (ArduPilot SITL); what such a charge "
        "costs a UGV is then debited from the UGV's reported energy too.",
    )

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
    """Scenario rules beyond the paper's model (the defaults are the paper's).

    They are the ground rules of the plan file format (docs/plan-format.md), and set the
    radii and the tolerance its feasibility check uses.
    """

    off_pad_landing: bool = Field(
        default=True,
        description="Whether a UAV may land away from any pad to wait (plan mode `landed`, "
        "0 W); if not, a waiting UAV hovers.",
    )
    landing_time_s: NonNegFloat = Field(
        default=0.0,
        description="Duration of a landing, s: a ground stay entered from the air starts "
        "with one, and it does not charge.",
    )
    landing_energy_j: NonNegFloat = Field(
        default=0.0, description="Energy a landing costs, J, paid when it starts."
    )
    takeoff_time_s: NonNegFloat = Field(
        default=0.0,
        description="Duration of a take-off, s: a ground stay followed by flight ends with "
        "one, and it does not charge.",
    )
    takeoff_energy_j: NonNegFloat = Field(
        default=0.0, description="Energy a take-off costs, J, paid when it starts."
    )
    ugv_charge_efficiency: Annotated[float, Field(ge=1.0, le=10.0)] = Field(
        default=1.0, description="Joules a UGV spends per joule it delivers to a docked UAV."
    )
    ugv_max_speed_docking_mps: PositiveFloat | None = Field(
        default=None,
        description="Top speed of a UGV while a UAV lands on it or takes off from it, m/s; "
        "null: no limit.",
    )
    ugv_max_speed_charging_mps: PositiveFloat | None = Field(
        default=None,
        description="A UAV on a UGV charges only while the UGV is no faster than this, m/s; "
        "null: at any speed.",
    )
    single_pad_operations: bool = Field(
        default=False,
        description="Whether at most one UAV at a time lands on or takes off from each depot "
        "or UGV.",
    )
    ugv_carries_uavs: bool = Field(
        default=True,
        description="Whether a UGV carries the UAVs docked on it when it drives on; if not "
        "(ArduPilot SITL: a copter stays where it landed), a UGV stands still while a UAV is "
        "docked on it: UAVs land on a parked UGV, charge there while it stays parked and "
        "take off before it moves.",
    )
    dock_radius_m: PositiveFloat = Field(
        default=30.0,
        description="How close a UAV must be to a depot or UGV to dock on it or end there, m.",
    )
    visit_radius_m: PositiveFloat = Field(
        default=50.0, description="How close a vehicle must come to a task site to visit it, m."
    )
    road_tolerance_m: PositiveFloat = Field(
        default=10.0, description="How far from the road network a UGV may be, m."
    )


class PlannerSettings(_Model):
    """The planner: the sampled system S_d (paper, Section VI-B) and Algorithms 1 and 2."""

    time_step_s: PositiveFloat = Field(
        default=300.0, description="γ_d, the time step of the sampled system S_d, s."
    )
    road_spacing_m: PositiveFloat = Field(
        default=1200.0,
        description="Greatest spacing of the road points P_g along the roads, m; also of the "
        "task sites when `task_sites` is null.",
    )
    grid_spacing_m: PositiveFloat = Field(
        default=1500.0, description="Spacing of the triangular grid of UAV points P_a, m."
    )
    uav_energy_levels: Annotated[int, Field(ge=10, le=100_000)] = Field(
        default=100, description="Number of discrete energy levels of a UAV battery in S_d."
    )
    ugv_energy_levels: Annotated[int, Field(ge=10, le=100_000)] = Field(
        default=1000, description="Number of discrete energy levels of a UGV battery in S_d."
    )
    compute_budget_s: PositiveFloat = Field(
        default=60.0,
        description="Compute budget of one run of the solver chain, s (`gcs-bridge plan`, "
        "each step of `simulate`, the live bridge's first plan; live replans get at most "
        "30 % of a step's wall time); `--budget` overrides it.",
    )
    step_s: PositiveFloat = Field(
        default=300.0,
        description="γ_step, the step of the shrinking-horizon execution (Algorithm 2), s: "
        "the mission time between replans; `simulate --step` overrides it.",
    )
    reserve_fraction: Annotated[float, Field(ge=0.0, lt=1.0)] = Field(
        default=0.0,
        description="Fraction of its `battery_j` every vehicle keeps: no plan lets its "
        "energy fall below it (the live bridge plans with a margin of 0.12 on top).",
    )
    max_horizon_steps: Annotated[int, Field(ge=1, le=500)] = Field(
        default=60,
        description="Longest horizon, in steps of `time_step_s`, that the discrete solvers "
        "(`tdo`, `greedy`) search.",
    )
    solvers: Annotated[list[str], Field(min_length=1)] = Field(
        default=["tdo"],
        description="Algorithm 1's solver chain, run in this order under one budget, each "
        "keeping the best plan so far: any of `tdo`, `retime`, `ao`, `greedy`, `sortie`; "
        "`--solvers` overrides it.",
    )


class MockSettings(_Model):
    """The built-in MAVLink mock vehicles (`sitl-mock`)."""

    enabled: bool = Field(
        default=True,
        description="Whether the vehicles are the built-in mock, which the bridge starts "
        "itself; if not, the bridge connects to each vehicle's `connection`.",
    )
    speedup: PositiveFloat = Field(
        default=1.0,
        description="Vehicle seconds per wall-clock second, of the mock and as the bridge "
        "expects of the vehicles; unset, the bridge runs its mock at 20 and `sitl-mock` "
        "runs at 1; `--speedup` overrides it.",
    )


class MqttSettings(_Model):
    """MQTT publishing of the live bridge (topics and payloads: docs/mqtt.md)."""

    url: str | None = Field(
        default=None,
        description="The broker, `mqtt://[user[:password]@]HOST[:PORT]` (port 1883 by "
        "default); null: no MQTT; `--mqtt` overrides it.",
    )
    prefix: str = Field(
        default="gcs-bridge", description="The prefix of every topic the bridge publishes."
    )


class FleetConfig(_Model):
    """A fleet file: the world, the vehicles, the rules, and the planner, mock and MQTT settings."""

    scenario: Ident = Field(
        description="The scenario's name, written into every plan file's `scenario`."
    )
    origin: Origin = Field(
        description="The geodetic origin of the local frame that every `x`/`y` here is in."
    )
    map: Bounds = Field(
        description="The box the vehicles operate in; every breakpoint of a plan lies in it."
    )
    roads: Annotated[list[Road], Field(min_length=1)] = Field(
        description="The road network the UGVs drive on."
    )
    depots: list[Depot] = Field(
        default=[], description="The depots, where UAVs land and charge and vehicles may start."
    )
    vehicles: Annotated[list[Vehicle], Field(min_length=1)] = Field(
        description="The fleet; the order sets each vehicle's default system id and connection."
    )
    task_sites: list[TaskSite] | None = Field(
        default=None,
        description="The task sites to visit; null: every road sampled at most "
        "`planner.road_spacing_m` apart, ends included.",
    )
    rules: Rules = Field(
        default=Rules(),
        description="The ground rules and the radii and tolerance of the feasibility check.",
    )
    planner: PlannerSettings = Field(
        default=PlannerSettings(),
        description="The planner's sampled system, solver chain, budgets and energy reserve.",
    )
    mock: MockSettings = Field(
        default=MockSettings(), description="The built-in mock vehicles the bridge can start."
    )
    mqtt: MqttSettings = Field(
        default=MqttSettings(), description="Where the live bridge publishes its run over MQTT."
    )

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
            power=UavPowerCurve(factor=UavPowerCurve().factor * vehicle.power_factor),
            charge=ChargeCurve(knee_j=knee, capacity_j=vehicle.battery_j),
        )

    def ugv_spec(self, vehicle: Vehicle) -> UgvSpec:
        base = UgvPowerCurve()
        power = UgvPowerCurve(
            idle_w=base.idle_w * vehicle.power_factor, factor=base.factor * vehicle.power_factor
        )
        return UgvSpec(
            capacity_j=vehicle.battery_j,
            max_speed_mps=vehicle.max_speed_mps,
            pads=vehicle.pads,
            power=power,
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
            ugv_carries_uavs=r.ugv_carries_uavs,
        )

    def cruise_alt_m(self, vehicle: Vehicle) -> float:
        """A UAV's cruise altitude: the file's, or its own layer (30 m + 10 m per UAV before it)."""
        if vehicle.cruise_alt_m is not None:
            return vehicle.cruise_alt_m
        return BASE_CRUISE_ALT_M + LAYER_M * [v.id for v in self.uavs].index(vehicle.id)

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
