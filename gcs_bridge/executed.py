"""The executed record of a live run: telemetry samples compressed into a `uavugv-plan/1` plan.

The bridge adds one sample per vehicle telemetry update; `to_plan` turns the
samples into breakpoints any plan consumer (verifier, plots) reads. The
compression is conservative for the verifier by construction:

* Every breakpoint is a sample (its time and position), so a `move` segment
  from sample i to sample j has speed |p_j - p_i| / (t_j - t_i), at most the
  fastest observed step between them (triangle inequality): the record never
  moves faster than the vehicle was seen to.
* A segment is kept only if every sample it spans lies within
  `position_tol_m` (5 m) of the segment's position at that sample's time.
* A stationary segment (`hover`, `landed`, `wait`, a `dock` on a depot) ends
  within 0.9 m of where it starts (the verifier allows 1 m); a stationary run
  that drifts more is split, with `move` segments where it jumps. For a UAV
  that over-states its energy use, never under-states it.
* A UAV docked on a UGV rides on it: its samples take the position of the
  UGV's compressed record at their times, so the dock's breakpoints are the
  UGV's positions at its start and end (plan-format rule 3).
* The first sample that visits each task site (within the visit radius) is a
  breakpoint tagged with the site, so the verifier sees every visit the
  samples saw, at the same time.

Semantics chosen where the issue is silent: a vehicle whose first sample is
after t = 0 stands still at its first position from t = 0 (a sample within
0.01 s of an earlier one, or of t = 0, is merged into it, which keeps
breakpoint times strictly increasing at the plan file's millisecond
precision); breakpoints carry the measured `energy_j`, so the verifier's
belief check compares the battery with the power model; vehicles without
samples are left out of the plan.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Literal, cast

import numpy as np

from planner.implementation import segments_of
from planner.plan import Breakpoint, Mode, Plan, SolverRecord, TaskSitePoint, VehiclePlan
from planner.world import RoadNetwork
from vehicle_models.fleet import FleetConfig
from vehicle_models.geo import LocalFrame

__all__ = ["ExecutedRecorder", "ModeHint", "Sample"]

ModeHint = Literal["move", "hover", "landed", "wait", "dock"]
_UAV_HINTS = frozenset({"move", "hover", "landed", "dock"})
_UGV_HINTS = frozenset({"move", "wait"})
STILL_TOL_M = 0.9  # the verifier's stationary tolerance is 1 m; keep a margin for rounding
MERGE_S = 0.01
_ROUNDING_M = 0.01  # plan files keep millimetres


@dataclass(frozen=True, slots=True)
class Sample:
    """One telemetry sample in mission time and local metres."""

    t: float
    x: float
    y: float
    energy_j: float
    mode: ModeHint
    host: str | None = None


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
    ) -> None:
        """Record a sample; raises ValueError for an unknown vehicle or an impossible hint."""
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
        self._samples[vehicle_id].append(Sample(t, x, y, energy_j, mode_hint, host))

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
        xy = np.array([_ride_position(s, built) for s in track], dtype=float)
        ugvs = frozenset(v.id for v in self.fleet.ugvs)
        # A UAV touching down on a UGV is where it touched down (within the dock radius of the
        # UGV), not where the UGV's record puts it: taking the UGV's place at once would show a
        # jump faster than any UAV flies.
        radius = self.fleet.rules.dock_radius_m
        for i in range(1, len(track)):
            s, prev = track[i], track[i - 1]
            touchdown = s.mode == "dock" and s.host in ugvs and prev.mode in ("move", "hover")
            if touchdown and math.dist(xy[i - 1], xy[i]) <= radius:
                xy[i] = xy[i - 1]
        c = _Compressor(track, xy, set(marks), self.position_tol_m - _ROUNDING_M, vtype, ugvs)
        out: list[Breakpoint] = []
        first = track[0]
        if first.t > 0.0:
            out.append(self._bp(0.0, xy[0], _still_mode(first, vtype), first))
        for i, mode in c.breakpoints():
            s = track[i]
            out.append(self._bp(s.t, xy[i], mode, s, marks.get(i)))
        if vtype == "uav":
            out = self._touchdowns(vid, out, ugvs)
        return VehiclePlan(vid, vtype, first.energy_j, tuple(out))

    def _touchdowns(
        self, vid: str, out: list[Breakpoint], ugvs: frozenset[str]
    ) -> list[Breakpoint]:
        """A touch-down on a UGV starts where the UAV came down, not where the UGV is.

        An autopilot (and the mock) counts a landing within the dock radius of a UGV as a
        landing on it; taking the UGV's position at that instant would record a jump faster
        than the UAV flies. The dock's first breakpoint stays within the dock radius.
        """
        vmax = self.fleet.vehicle(vid).max_speed_mps
        radius = self.fleet.rules.dock_radius_m
        fixed = list(out)
        for i in range(1, len(fixed)):
            a, b = fixed[i - 1], fixed[i]
            if b.mode != "dock" or b.host not in ugvs or a.mode != "move":
                continue
            d = math.dist((a.x, a.y), (b.x, b.y))
            if d <= radius and d > vmax * (b.t - a.t):
                fixed[i] = replace(b, x=a.x, y=a.y, lat=a.lat, lon=a.lon)
        return fixed

    def _bp(
        self, t: float, p: np.ndarray, mode: Mode, s: Sample, site: str | None = None
    ) -> Breakpoint:
        x, y = float(p[0]), float(p[1])
        lat, lon, _ = self.frame.to_geodetic(x, y)
        host = s.host if mode in ("dock", "end") else None
        return Breakpoint(t, x, y, mode, host=host, energy_j=s.energy_j, site=site,
                          lat=round(lat, 7), lon=round(lon, 7))  # fmt: skip


def _clean(samples: Sequence[Sample]) -> list[Sample]:
    """Sorted by time; a sample within MERGE_S of the previous kept one is dropped."""
    out: list[Sample] = []
    for s in sorted(samples, key=lambda s: s.t):
        if s.t < MERGE_S:
            s = Sample(0.0, s.x, s.y, s.energy_j, s.mode, s.host)
        if out and s.t - out[-1].t < MERGE_S:
            continue
        out.append(s)
    return out


def _ride_position(s: Sample, built: dict[str, VehiclePlan]) -> tuple[float, float]:
    """A UAV docked on a UGV is where the UGV's record is (it rides along)."""
    if s.mode != "dock" or s.host not in built:
        return (s.x, s.y)
    segs = segments_of(built[s.host])
    if not segs or s.t >= segs[-1].t1:
        end = built[s.host].timeline[-1]
        return (end.x, end.y)
    k = max(0, bisect.bisect_right([g.t0 for g in segs], s.t) - 1)
    return segs[k].point_at(s.t)


def _still_mode(s: Sample, vtype: str) -> Mode:
    if s.mode in ("landed", "wait", "dock", "hover"):
        return s.mode
    return "hover" if vtype == "uav" else "wait"


def _class_key(s: Sample, ugvs: frozenset[str]) -> tuple[str, str | None]:
    """Samples of one key form a run: flying, landed, waiting, docked on a depot, riding a UGV."""
    if s.mode in ("move", "hover"):
        return ("air", None)
    if s.mode == "dock":
        return ("ride" if s.host in ugvs else "dock", s.host)
    return (s.mode, None)


class _Compressor:
    """Greedy longest valid segments over runs of samples of one kind."""

    def __init__(
        self,
        track: list[Sample],
        xy: np.ndarray,
        marks: set[int],
        tol: float,
        vtype: str,
        ugvs: frozenset[str],
    ):
        self.track, self.xy, self.tol, self.vtype = track, xy, tol, vtype
        self.ts = np.array([s.t for s in track], dtype=float)
        self.marks = sorted(marks)
        self.keys = [_class_key(s, ugvs) for s in track]
        # moving[j] - moving[i]: how many of samples i .. j-1 were hinted "move".
        self.moving = np.cumsum([0] + [s.mode == "move" for s in track])

    def breakpoints(self) -> list[tuple[int, Mode]]:
        """(sample index, mode) of every breakpoint; the last is `end`."""
        n = len(self.track)
        out: list[tuple[int, Mode]] = []
        a = 0
        while a < n - 1:
            z = a
            while z + 1 < n and self.keys[z + 1] == self.keys[a]:
                z += 1
            out += self._run(a, z, min(z + 1, n - 1))  # segments end at the next run's first
            a = z + 1
        out.append((n - 1, "end"))
        return out

    def _run(self, a: int, z: int, e: int) -> list[tuple[int, Mode]]:
        kind = self.keys[a][0]
        if kind == "ride":
            if z == a:
                return [(a, "move")]
            # One dock from the first to the last ride sample, then the step off the UGV.
            ride: list[tuple[int, Mode]] = [(a, "dock")]
            return ride + ([(z, "move")] if e > z else [])
        still: Mode | None = {
            "air": "hover" if self.vtype == "uav" else None,
            "landed": "landed",
            "dock": "dock",
            "wait": "wait",
        }[kind]
        out: list[tuple[int, Mode]] = []
        i = a
        while i < e:
            cap = self._cap(i, e)
            j = None if still is None else self._longest(i, cap, still=True)
            if j is not None and still is not None:
                out.append((i, still))
            else:
                j = self._longest(i, cap, still=False)
                out.append((i, "move"))
            i = cast(int, j)
        return out

    def _cap(self, i: int, e: int) -> int:
        """Segments end at task-site visits, which must be breakpoints."""
        k = bisect.bisect_right(self.marks, i)
        return min(e, self.marks[k]) if k < len(self.marks) else e

    def _longest(self, i: int, cap: int, *, still: bool) -> int | None:
        """The furthest j in (i, cap] found to make a valid segment i -> j (galloping search)."""
        if not self._valid(i, i + 1, still):
            return None  # never for a move: a two-sample segment is exact
        good, step = i + 1, 1
        bad: int | None = None
        while good < cap:
            probe = min(cap, good + step)
            if not self._valid(i, probe, still):
                bad = probe
                break
            good, step = probe, step * 2
        while bad is not None and bad - good > 1:
            mid = (good + bad) // 2
            if self._valid(i, mid, still):
                good = mid
            else:
                bad = mid
        return good

    def _valid(self, i: int, j: int, still: bool) -> bool:
        p0, p1 = self.xy[i], self.xy[j]
        moved = bool(self.moving[j] - self.moving[i]) or float(np.hypot(*(p1 - p0))) > STILL_TOL_M
        if still and moved:
            return False
        t = self.ts[i : j + 1]
        frac = ((t - t[0]) / (t[-1] - t[0]))[:, None]
        dev = self.xy[i : j + 1] - (p0 + frac * (p1 - p0))
        return bool(np.all(np.hypot(dev[:, 0], dev[:, 1]) <= self.tol))
