"""The plan file (`uavugv-plan/1`): the serialised implementation of a plan.

See `shared/spec/plan-format.md`. Every breakpoint's `mode` describes the
segment from it to the next breakpoint; the last breakpoint of a timeline has
mode `end`. The key order of `to_json` is the spec's, so files diff cleanly.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal, cast

__all__ = [
    "FORMAT",
    "MODES",
    "Breakpoint",
    "Mode",
    "Plan",
    "PlanFormatError",
    "SolverRecord",
    "TaskSitePoint",
    "VehiclePlan",
]

FORMAT = "uavugv-plan/1"
Mode = Literal["move", "hover", "landed", "wait", "dock", "end"]
MODES: frozenset[str] = frozenset({"move", "hover", "landed", "wait", "dock", "end"})
UAV_MODES = frozenset({"move", "hover", "landed", "dock", "end"})
UGV_MODES = frozenset({"move", "wait", "end"})


class PlanFormatError(ValueError):
    """A plan document does not follow `uavugv-plan/1`."""


@dataclass(frozen=True, slots=True)
class Breakpoint:
    t: float
    x: float
    y: float
    mode: Mode
    host: str | None = None
    energy_j: float | None = None
    site: str | None = None
    note: str | None = None
    lat: float | None = None
    lon: float | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"t": _num(self.t), "x": _num(self.x), "y": _num(self.y)}
        out["mode"] = self.mode
        for key in ("host", "energy_j", "site", "note", "lat", "lon"):
            value = getattr(self, key)
            if value is not None:
                out[key] = _num(value) if isinstance(value, float) else value
        return out

    @staticmethod
    def from_json(data: Mapping[str, Any], where: str) -> Breakpoint:
        try:
            mode = data["mode"]
            if mode not in MODES:
                raise PlanFormatError(f"{where}.mode: unknown mode {mode!r}")
            bp = Breakpoint(
                t=_finite(data["t"], f"{where}.t"),
                x=_finite(data["x"], f"{where}.x"),
                y=_finite(data["y"], f"{where}.y"),
                mode=cast(Mode, mode),
                host=_opt_str(data.get("host"), f"{where}.host"),
                energy_j=_opt_finite(data.get("energy_j"), f"{where}.energy_j"),
                site=_opt_str(data.get("site"), f"{where}.site"),
                note=_opt_str(data.get("note"), f"{where}.note"),
                lat=_opt_finite(data.get("lat"), f"{where}.lat"),
                lon=_opt_finite(data.get("lon"), f"{where}.lon"),
            )
        except KeyError as exc:
            raise PlanFormatError(f"{where}: missing field {exc.args[0]!r}") from exc
        if bp.mode == "dock" and not bp.host:
            raise PlanFormatError(f"{where}.host: a dock breakpoint names its host")
        return bp


@dataclass(frozen=True, slots=True)
class VehiclePlan:
    id: str
    type: Literal["uav", "ugv"]
    initial_energy_j: float
    timeline: tuple[Breakpoint, ...]

    def __post_init__(self) -> None:
        where = f"vehicles[{self.id}].timeline"
        if not self.timeline:
            raise PlanFormatError(f"{where}: empty")
        if self.timeline[0].t != 0.0:
            raise PlanFormatError(f"{where}[0].t: the first breakpoint is at t = 0")
        if self.timeline[-1].mode != "end":
            raise PlanFormatError(f"{where}[-1].mode: the last breakpoint has mode 'end'")
        allowed = UAV_MODES if self.type == "uav" else UGV_MODES
        for i, (a, b) in enumerate(zip(self.timeline, self.timeline[1:], strict=False)):
            if not b.t > a.t:
                raise PlanFormatError(f"{where}[{i + 1}].t: times must increase strictly")
            if a.mode == "end":
                raise PlanFormatError(f"{where}[{i}].mode: 'end' only at the last breakpoint")
        for i, bp in enumerate(self.timeline):
            if bp.mode not in allowed:
                raise PlanFormatError(f"{where}[{i}].mode: {bp.mode!r} is not a {self.type} mode")

    @property
    def end_time(self) -> float:
        return self.timeline[-1].t

    def to_json(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "type": self.type,
            "initial_energy_j": _num(self.initial_energy_j),
            "timeline": [bp.to_json() for bp in self.timeline],
        }

    @staticmethod
    def from_json(data: Mapping[str, Any], index: int) -> VehiclePlan:
        where = f"vehicles[{index}]"
        try:
            vtype = data["type"]
            if vtype not in ("uav", "ugv"):
                raise PlanFormatError(f"{where}.type: expected 'uav' or 'ugv', got {vtype!r}")
            timeline = data["timeline"]
            if not isinstance(timeline, list):
                raise PlanFormatError(f"{where}.timeline: expected a list")
            return VehiclePlan(
                id=str(data["id"]),
                type=vtype,
                initial_energy_j=_finite(data["initial_energy_j"], f"{where}.initial_energy_j"),
                timeline=tuple(
                    Breakpoint.from_json(bp, f"{where}.timeline[{i}]")
                    for i, bp in enumerate(timeline)
                ),
            )
        except KeyError as exc:
            raise PlanFormatError(f"{where}: missing field {exc.args[0]!r}") from exc


@dataclass(frozen=True, slots=True)
class SolverRecord:
    name: str
    objective_s: float | None
    compute_s: float
    accepted: bool

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "objective_s": None if self.objective_s is None else _num(self.objective_s),
            "compute_s": _num(self.compute_s),
            "accepted": self.accepted,
        }


@dataclass(frozen=True, slots=True)
class TaskSitePoint:
    id: str
    x: float
    y: float

    def to_json(self) -> dict[str, Any]:
        return {"id": self.id, "x": _num(self.x), "y": _num(self.y)}


@dataclass(frozen=True, slots=True)
class Plan:
    """An implementation zeta: every vehicle's state as a function of continuous time."""

    scenario: str
    origin_lat: float
    origin_lon: float
    task_sites: tuple[TaskSitePoint, ...]
    vehicles: tuple[VehiclePlan, ...]
    mission_time_s: float
    coverage_time_s: float | None
    compute_total_s: float = 0.0
    solvers: tuple[SolverRecord, ...] = field(default=())

    def vehicle(self, vehicle_id: str) -> VehiclePlan:
        for v in self.vehicles:
            if v.id == vehicle_id:
                return v
        raise KeyError(vehicle_id)

    def with_compute(self, total_s: float, solvers: Iterable[SolverRecord]) -> Plan:
        return replace(self, compute_total_s=total_s, solvers=tuple(solvers))

    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "scenario": self.scenario,
            "origin": {"lat": self.origin_lat, "lon": self.origin_lon},
            "mission_time_s": _num(self.mission_time_s),
            "coverage_time_s": None if self.coverage_time_s is None else _num(self.coverage_time_s),
            "compute": {
                "total_s": _num(self.compute_total_s),
                "solvers": [s.to_json() for s in self.solvers],
            },
            "task_sites": [s.to_json() for s in self.task_sites],
            "vehicles": [v.to_json() for v in self.vehicles],
        }

    def dumps(self) -> str:
        return json.dumps(self.to_json(), indent=1)

    def save(self, path: str | Path) -> None:
        """Write atomically: a reader never sees a partial file."""
        target = Path(path)
        fd, tmp = tempfile.mkstemp(dir=target.parent or Path("."), prefix=f".{target.name}.")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(self.dumps())
                fh.write("\n")
            os.replace(tmp, target)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    @staticmethod
    def from_json(data: Any) -> Plan:
        if not isinstance(data, Mapping):
            raise PlanFormatError("(top level): expected a JSON object")
        if data.get("format") != FORMAT:
            raise PlanFormatError(f"format: expected {FORMAT!r}, got {data.get('format')!r}")
        try:
            origin = data["origin"]
            compute = data.get("compute") or {}
            vehicles = tuple(VehiclePlan.from_json(v, i) for i, v in enumerate(data["vehicles"]))
            ids = [v.id for v in vehicles]
            if len(set(ids)) != len(ids):
                raise PlanFormatError("vehicles: duplicate vehicle id")
            coverage = data.get("coverage_time_s")
            return Plan(
                scenario=str(data["scenario"]),
                origin_lat=_finite(origin["lat"], "origin.lat"),
                origin_lon=_finite(origin["lon"], "origin.lon"),
                task_sites=tuple(
                    TaskSitePoint(
                        str(s["id"]),
                        _finite(s["x"], f"task_sites[{i}].x"),
                        _finite(s["y"], f"task_sites[{i}].y"),
                    )
                    for i, s in enumerate(data["task_sites"])
                ),
                vehicles=vehicles,
                mission_time_s=_finite(data["mission_time_s"], "mission_time_s"),
                coverage_time_s=None if coverage is None else _finite(coverage, "coverage_time_s"),
                compute_total_s=_finite(compute.get("total_s", 0.0), "compute.total_s"),
                solvers=tuple(
                    SolverRecord(
                        name=str(s["name"]),
                        objective_s=None
                        if s.get("objective_s") is None
                        else float(s["objective_s"]),
                        compute_s=float(s.get("compute_s", 0.0)),
                        accepted=bool(s.get("accepted", False)),
                    )
                    for s in compute.get("solvers", [])
                ),
            )
        except KeyError as exc:
            raise PlanFormatError(f"missing field {exc.args[0]!r}") from exc
        except (TypeError, ValueError) as exc:
            if isinstance(exc, PlanFormatError):
                raise
            raise PlanFormatError(str(exc)) from exc

    @staticmethod
    def loads(text: str) -> Plan:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise PlanFormatError(f"not JSON: {exc}") from exc
        return Plan.from_json(data)

    @staticmethod
    def load(path: str | Path) -> Plan:
        return Plan.loads(Path(path).read_text(encoding="utf-8"))


def _num(value: float) -> float:
    """Round to a millimetre / millisecond / millijoule: stable, diff-friendly files."""
    return round(float(value), 3)


def _finite(value: Any, where: str) -> float:
    try:
        f = float(value)
    except (TypeError, ValueError) as exc:
        raise PlanFormatError(f"{where}: expected a number, got {value!r}") from exc
    if not math.isfinite(f):
        raise PlanFormatError(f"{where}: must be finite")
    return f


def _opt_finite(value: Any, where: str) -> float | None:
    return None if value is None else _finite(value, where)


def _opt_str(value: Any, where: str) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str):
        raise PlanFormatError(f"{where}: expected a string")
    return value
