"""The executed record of a live run: telemetry samples compressed into a `uavugv-plan/1` plan.

The bridge adds one sample per vehicle telemetry update; `to_plan` turns the
samples into breakpoints any plan consumer (verifier, plots) reads. The
record is meant to pass every check of the continuous-model verifier: how
each vehicle's samples become segments (compression, snapped stationary
drift, where landings, touch-downs and take-offs go, speed repair, and why
the energy beliefs stay at or under the re-simulated energy) is
`gcs_bridge.records.timeline`. Here:

* UGVs are built first: a UAV docked on a UGV rides on it, so its samples
  take the position of the UGV's record at their times, and its dock's
  breakpoints are the UGV's positions (plan-format rule 3).
* The first sample that visits each task site (within the visit radius) is a
  breakpoint tagged with the site, so the verifier sees every visit the
  samples saw, at the same time.

Semantics chosen where the issue is silent: a vehicle whose first sample is
after t = 0 stands still at its first position from t = 0 (a sample within
0.01 s of an earlier one, or of t = 0, is merged into it, which keeps
breakpoint times strictly increasing at the plan file's millisecond
precision); breakpoints carry the measured `energy_j` (BATTERY_STATUS), so
the verifier's belief check compares the battery with the power model;
vehicles without samples are left out of the plan.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable, Sequence
from dataclasses import replace

from gcs_bridge.records.timeline import (
    MERGE_S,
    Limits,
    ModeHint,
    Sample,
    Vertical,
    build_timeline,
)
from planner.continuous.segments import segments_of
from planner.model.plan import Breakpoint, Mode, Plan, SolverRecord, TaskSitePoint, VehiclePlan
from planner.model.world import RoadNetwork
from vehicle_models.fleet import FleetConfig
from vehicle_models.geo import LocalFrame
from vehicle_models.power import UavPowerCurve

__all__ = ["ExecutedRecorder", "ModeHint", "Sample"]

_UAV_HINTS = frozenset({"move", "hover", "landed", "dock"})
_UGV_HINTS = frozenset({"move", "wait"})


class ExecutedRecorder:
    """Collects per-vehicle samples during a run and builds the executed plan from them."""

    def __init__(self, fleet: FleetConfig, frame: LocalFrame, *, position_tol_m: float = 5.0):
        self.fleet = fleet
        self.frame = frame
        self.position_tol_m = position_tol_m
        self._types = {v.id: v.type for v in fleet.vehicles}
        self._samples: dict[str, list[Sample]] = {v.id: [] for v in fleet.vehicles}

    # Collecting ------------------------------------------------------------

    def add(
        self,
        vehicle_id: str,
        t: float,
        x: float,
        y: float,
        energy_j: float,
        mode_hint: ModeHint,
        host: str | None = None,
        vertical: Vertical | None = None,
    ) -> None:
        """Record a sample; raises ValueError for an unknown vehicle or an impossible hint.
        `vertical`: the UAV is climbing from ("up") or descending to ("down") the ground."""
        vtype = self._types.get(vehicle_id)
        if vtype is None:
            raise ValueError(f"{vehicle_id!r} is not a fleet vehicle")
        if mode_hint not in (_UAV_HINTS if vtype == "uav" else _UGV_HINTS):
            raise ValueError(f"{vehicle_id}: mode hint {mode_hint!r} is not a {vtype} mode")
        if mode_hint == "dock" and not host:
            raise ValueError(f"{vehicle_id}: a dock sample names its host")
        if not all(math.isfinite(v) for v in (t, x, y, energy_j)) or t < 0.0:
            raise ValueError(f"{vehicle_id}: sample values must be finite and t >= 0")
        host = host if mode_hint == "dock" else None
        self._samples[vehicle_id].append(Sample(t, x, y, energy_j, mode_hint, host, vertical))

    def add_geodetic(
        self,
        vehicle_id: str,
        t: float,
        lat: float,
        lon: float,
        energy_j: float,
        mode_hint: ModeHint,
        host: str | None = None,
    ) -> None:
        x, y, _ = self.frame.to_local(lat, lon)
        self.add(vehicle_id, t, x, y, energy_j, mode_hint, host)

    def samples(self, vehicle_id: str) -> tuple[Sample, ...]:
        """The vehicle's samples sorted by time, near-duplicate times merged."""
        return tuple(_clean(self._samples[vehicle_id]))

    @property
    def last_t(self) -> float:
        return max((s.t for ss in self._samples.values() for s in ss), default=0.0)

    def min_energy_j(self) -> dict[str, float]:
        """The lowest measured energy of every vehicle that has samples."""
        return {vid: min(s.energy_j for s in ss) for vid, ss in self._samples.items() if ss}

    def visit_times(
        self, task_sites: Sequence[TaskSitePoint] | None = None, radius_m: float | None = None
    ) -> dict[str, float]:
        """The first sample time within the visit radius of each visited site."""
        return {site: t for site, (t, _, _) in self._first_visits(task_sites, radius_m).items()}

    # Building the plan -------------------------------------------------------

    def to_plan(
        self,
        scenario: str | None = None,
        task_sites: Sequence[TaskSitePoint] | None = None,
        *,
        coverage_time_s: float | None = None,
        compute_total_s: float = 0.0,
        solvers: Iterable[SolverRecord] = (),
    ) -> Plan:
        """The executed plan; `coverage_time_s` defaults to the samples' last first visit."""
        sites = self._sites(task_sites)
        visits = self._first_visits(sites, None)
        tracks = {vid: _clean(ss) for vid, ss in self._samples.items() if ss}
        built: dict[str, VehiclePlan] = {}
        order = sorted(tracks, key=lambda v: self._types[v] != "ugv")  # UGVs first: UAVs ride
        for vid in order:
            marks = {i: site for site, (_, v, i) in visits.items() if v == vid}
            built[vid] = self._vehicle_plan(vid, tracks[vid], marks, built)
        if coverage_time_s is None and sites and len(visits) == len(sites):
            coverage_time_s = max(t for t, _, _ in visits.values())
        return Plan(
            scenario=scenario or self.fleet.scenario,
            origin_lat=self.frame.lat0,
            origin_lon=self.frame.lon0,
            task_sites=tuple(sites),
            vehicles=tuple(built[v.id] for v in self.fleet.vehicles if v.id in built),
            mission_time_s=max((vp.end_time for vp in built.values()), default=0.0),
            coverage_time_s=coverage_time_s,
            compute_total_s=compute_total_s,
            solvers=tuple(solvers),
        )

    def _sites(self, task_sites: Sequence[TaskSitePoint] | None) -> list[TaskSitePoint]:
        if task_sites is not None:
            return list(task_sites)
        if self.fleet.task_sites is not None:
            return [TaskSitePoint(s.id, s.x, s.y) for s in self.fleet.task_sites]
        roads = RoadNetwork(tuple((r.id, tuple(r.points)) for r in self.fleet.roads))
        return roads.sample(self.fleet.planner.road_spacing_m)

    def _first_visits(
        self, task_sites: Sequence[TaskSitePoint] | None, radius_m: float | None
    ) -> dict[str, tuple[float, str, int]]:
        """site id -> (time, vehicle, sample index) of the first sample within the radius.

        A UAV docked on a UGV is skipped: its host's own samples see the same places.
        """
        sites = self._sites(task_sites)
        r = self.fleet.rules.visit_radius_m if radius_m is None else radius_m
        out: dict[str, tuple[float, str, int]] = {}
        for vid, raw in self._samples.items():
            for i, s in enumerate(_clean(raw)):
                if s.mode == "dock" and self._types.get(s.host or "") == "ugv":
                    continue
                for site in sites:
                    if math.dist((s.x, s.y), (site.x, site.y)) <= r:
                        best = out.get(site.id)
                        if best is None or s.t < best[0]:
                            out[site.id] = (s.t, vid, i)
        return out

    def _vehicle_plan(
        self,
        vid: str,
        track: list[Sample],
        marks: dict[int, str],
        built: dict[str, VehiclePlan],
    ) -> VehiclePlan:
        vtype = self._types[vid]
        ugvs = frozenset(v.id for v in self.fleet.ugvs)
        body = build_timeline(
            vtype,
            track,
            marks=marks,
            ugvs=ugvs,
            ride_at=lambda host, t: _ride_position(host, t, built),
            dock_radius_m=self.fleet.rules.dock_radius_m,
            tol_m=self.position_tol_m,
            limits=self._limits(vid),
            vehicle_id=vid,
            windows=(self.fleet.rules.landing_time_s > 0.0, self.fleet.rules.takeoff_time_s > 0.0),
        )
        first = track[0]
        e0 = first.energy_j
        if first.t > 0.0:
            mode = _still_mode(first, vtype)
            host = first.host if mode == "dock" else None
            body.insert(0, replace(body[0], t=0.0, mode=mode, host=host, site=None))
            # Standing still from t = 0 costs what the first sample's mode costs: the vehicle
            # had that much more at t = 0 (a dock's charge is left out: the record then gains
            # less than the battery did, which keeps the beliefs conservative).
            e0 = min(self.fleet.vehicle(vid).battery_j, e0 + self._still_power(vid, mode) * first.t)
        return VehiclePlan(vid, vtype, e0, tuple(self._geodetic(bp) for bp in body))

    def _still_power(self, vid: str, mode: Mode) -> float:
        """Pe_a(0) hovering, Pe_g(0) waiting (Eqs. airpower, gndpower); 0 landed or docked."""
        v = self.fleet.vehicle(vid)
        if mode == "hover":
            return self.fleet.uav_spec(v).power.hover_w()
        if mode == "wait":
            return self.fleet.ugv_spec(v).power.power_w(0.0)
        return 0.0

    def _limits(self, vid: str) -> Limits:
        v = self.fleet.vehicle(vid)
        if v.type != "uav":
            return Limits(v.max_speed_mps)
        return Limits(v.max_speed_mps, _hover_speed(self.fleet.uav_spec(v).power, v.max_speed_mps))

    def _geodetic(self, bp: Breakpoint) -> Breakpoint:
        lat, lon, _ = self.frame.to_geodetic(bp.x, bp.y)
        return replace(bp, lat=round(lat, 7), lon=round(lon, 7))


def _clean(samples: Sequence[Sample]) -> list[Sample]:
    """Sorted by time; a sample within MERGE_S of the previous kept one is dropped."""
    out: list[Sample] = []
    for s in sorted(samples, key=lambda s: s.t):
        if s.t < MERGE_S:
            s = replace(s, t=0.0)
        if out and s.t - out[-1].t < MERGE_S:
            continue
        out.append(s)
    return out


def _ride_position(
    host: str, t: float, built: dict[str, VehiclePlan]
) -> tuple[float, float] | None:
    """Where the UGV `host`'s record is at t (None if it has no record)."""
    if host not in built:
        return None
    segs = segments_of(built[host])
    if not segs or t >= segs[-1].t1:
        end = built[host].timeline[-1]
        return (end.x, end.y)
    k = max(0, bisect.bisect_right([g.t0 for g in segs], t) - 1)
    return segs[k].point_at(t)


def _hover_speed(power: UavPowerCurve, vmax: float) -> float | None:
    """The fastest speed up to vmax at which Pe_a(v) <= Pe_a(0) (Eq. airpower), on a 1 cm/s grid."""
    hover = power.hover_w()
    for k in range(int(vmax * 100.0), 0, -1):
        if power.power_w(k / 100.0) <= hover:
            return k / 100.0
    return None


def _still_mode(s: Sample, vtype: str) -> Mode:
    if s.mode in ("landed", "wait", "dock", "hover"):
        return s.mode
    return "hover" if vtype == "uav" else "wait"
