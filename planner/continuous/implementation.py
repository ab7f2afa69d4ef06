"""The implementation zeta(t) of a plan, re-simulated with nothing but the power curves.

A plan file is the implementation of a plan (plan-format.md, "Timeline
semantics"): every breakpoint's mode fixes the vehicle's segment up to the
next breakpoint. Because a docked UAV's charge is paid by its host UGV, all
vehicles advance together over the union of their breakpoint times plus the
landing / take-off boundaries inside ground segments. Inside one such
interval every vehicle's power flow is fixed, so every energy is an exact
closed form of time: a constant drain Pe(v) dt (Eqs. gndpower, airpower) or
the charge curve Pe_chg(E) integrated exactly (Eq. aircharge).

Semantics chosen where the format is silent:

* Energies are right-continuous: a lump landing / take-off energy paid at an
  instant is already gone in `state_at` at that instant; the trace lists the
  value before and after such a jump.
* After its `end` a vehicle has no energy flow of its own, but a UAV still
  docked on a UGV that has ended keeps charging and the UGV keeps paying.
* A UAV that ends docked on a UGV (its last segment docks on it, or its `end`
  names it as `host`, or it ends within the dock radius of a UGV and of no
  depot) rides on it for ever after and keeps occupying a pad.
* A vehicle the model does not have, or has with another type, cannot be
  simulated: it is left out (the verifier reports it).
* Where UGVs cannot carry UAVs (`rules.ugv_carries_uavs: false`) the simulation is the
  same; the verifier reports every UGV that travels while a UAV is docked on it
  (`Simulation.dock_spans`, `Simulation.distance_between`).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal

from planner.continuous.segments import (
    AIRBORNE_MODES,
    GroundPhase,
    Segment,
    first_within,
    ground_phases,
    segments_of,
)
from planner.model.geometry import inside
from planner.model.plan import Plan, TaskSitePoint
from planner.model.problem import PlanningModel, UavAgent
from planner.model.transition import SystemState, VehicleState
from planner.model.world import World
from vehicle_models.specs import GroundRules, UavSpec, UgvSpec

__all__ = ["Simulation", "simulate"]

XY = tuple[float, float]
HostKind = Literal["ugv", "depot", "unknown"]


@dataclass(frozen=True, slots=True)
class _Flow:
    """The power flow of one vehicle over one interval."""

    drain_w: float = 0.0
    charging: bool = False  # a UAV charging along its charge curve
    charges: tuple[str, ...] = ()  # a UGV: the UAVs it charges


class Simulation:
    """The implementation zeta(t) of a plan: positions, energies and visits at any time."""

    def __init__(self, plan: Plan, model: PlanningModel) -> None:
        self.plan = plan
        self.model = model
        self.world: World = model.world
        self.rules: GroundRules = model.rules
        self.dock_radius_m = model.world.dock_radius_m
        self.uav_specs: dict[str, UavSpec] = {}
        self.ugv_specs: dict[str, UgvSpec] = {}
        self.skipped: tuple[str, ...] = self._load_specs(model)
        self._plans = {v.id: v for v in plan.vehicles if v.id not in self.skipped}
        self._segments = {vid: segments_of(vp) for vid, vp in self._plans.items()}
        self._t0s = {vid: [s.t0 for s in segs] for vid, segs in self._segments.items()}
        self._phases = {
            vid: ground_phases(self._segments[vid], self.rules) for vid in self.uav_specs
        }
        self._jumps = {vid: self._lump_energies(vid) for vid in self._plans}
        self._rest = {vid: self._rest_host(vid) for vid in self.uav_specs}
        self.events: tuple[float, ...] = self._event_times()
        self._left: list[dict[str, float]] = []
        self._right: list[dict[str, float]] = []
        self._flows: list[dict[str, _Flow]] = []
        self._integrate()
        self.visit_times: dict[str, float] = self._visits()

    # Set-up ---------------------------------------------------------------

    def _load_specs(self, model: PlanningModel) -> tuple[str, ...]:
        known = {a.id: a for a in model.agents}
        skipped = []
        for vp in self.plan.vehicles:
            agent = known.get(vp.id)
            if agent is None or agent.type != vp.type:
                skipped.append(vp.id)
            elif isinstance(agent, UavAgent):
                self.uav_specs[vp.id] = agent.spec
            else:
                self.ugv_specs[vp.id] = agent.spec
        return tuple(skipped)

    def _lump_energies(self, vid: str) -> dict[float, float]:
        """Ground rules: landing energy paid at the landing's start, take-off's at its start."""
        jumps: dict[float, float] = {}
        for ph in self._phases.get(vid, ()):
            if ph.landing:
                jumps[ph.landing[0]] = jumps.get(ph.landing[0], 0.0) + self.rules.landing_energy_j
            if ph.takeoff:
                jumps[ph.takeoff[0]] = jumps.get(ph.takeoff[0], 0.0) + self.rules.takeoff_energy_j
        return {t: e for t, e in jumps.items() if e > 0.0}

    def _rest_host(self, vid: str) -> str | None:
        """Where a UAV sits after its `end` (see the module docstring)."""
        segs, end = self._segments[vid], self._plans[vid].timeline[-1]
        if segs and segs[-1].mode == "dock" and self.host_kind(segs[-1].host) != "unknown":
            return segs[-1].host
        if end.host is not None and self.host_kind(end.host) != "unknown":
            return end.host
        depot = self.world.depot_at(end.x, end.y)
        if depot is not None:
            return depot.id
        for ugv in self.ugv_specs:
            if math.dist(self.position_at(ugv, end.t), (end.x, end.y)) <= self.dock_radius_m:
                return ugv
        return None

    def _event_times(self) -> tuple[float, ...]:
        times = {bp.t for vp in self._plans.values() for bp in vp.timeline}
        for phases in self._phases.values():
            for ph in phases:
                times.update(w for win in ph.windows for w in win)
        return tuple(sorted(times))

    # Integration ------------------------------------------------------------

    def _integrate(self) -> None:
        energy = {vid: vp.initial_energy_j for vid, vp in self._plans.items()}
        for k, a in enumerate(self.events):
            self._left.append(dict(energy))
            for vid, jumps in self._jumps.items():
                energy[vid] -= jumps.get(a, 0.0)
            self._right.append(dict(energy))
            if k + 1 == len(self.events):
                break
            flows = self._interval_flows(a, self.events[k + 1])
            self._flows.append(flows)
            energy = self._evaluate(k, self.events[k + 1] - a)

    def _interval_flows(self, a: float, b: float) -> dict[str, _Flow]:
        mid = 0.5 * (a + b)  # every boundary is an event, so the midpoint decides
        flows = {vid: self._uav_flow(vid, mid) for vid in self.uav_specs}
        for vid in self.ugv_specs:
            charges = tuple(
                u for u, f in flows.items() if f.charging and self.host_at(u, mid) == vid
            )
            flows[vid] = _Flow(drain_w=self._ugv_power(vid, mid), charges=charges)
        return flows

    def _uav_flow(self, vid: str, t: float) -> _Flow:
        seg = self.segment_at(vid, t)
        if seg is None:
            return _Flow()
        power = self.uav_specs[vid].power
        if seg.mode == "move":
            return _Flow(drain_w=power.power_w(seg.speed))
        if seg.mode == "hover":
            return _Flow(drain_w=power.hover_w())
        if seg.mode == "dock":
            return _Flow(charging=self._charges(vid, seg, t))
        return _Flow()  # landed: 0 W

    def _charges(self, vid: str, seg: Segment, t: float) -> bool:
        phase = next(p for p in self._phases[vid] if p.segment is seg)
        lo, hi = phase.charge_window
        if not lo < t < hi:
            return False  # landing / take-off windows do not charge
        kind = self.host_kind(seg.host)
        if kind == "depot":
            return self.world.depot(str(seg.host)).charges_uavs
        if kind == "ugv":
            limit = self.rules.ugv_max_speed_charging_mps
            return limit is None or self.speed_at(str(seg.host), t) <= limit
        return False

    def _ugv_power(self, vid: str, t: float) -> float:
        seg = self.segment_at(vid, t)
        if seg is None:
            return 0.0
        # Eq. (gndpower): Pe_g(0) = 200 W while waiting, affine in v while moving.
        return self.ugv_specs[vid].power.power_w(seg.speed)

    def _evaluate(self, k: int, dt: float) -> dict[str, float]:
        """Every energy dt seconds into interval k, exactly."""
        start, flows = self._right[k], self._flows[k]
        out: dict[str, float] = {}
        for vid in self.uav_specs:
            out[vid] = self._uav_energy(vid, start[vid], flows[vid], dt)
        for vid in self.ugv_specs:
            flow = flows[vid]
            # Plan-format "dock": the UGV loses what the UAV gains (times the ARL efficiency).
            gained = sum(out[u] - start[u] for u in flow.charges)
            out[vid] = start[vid] - flow.drain_w * dt - self.rules.ugv_charge_efficiency * gained
        return out

    def _uav_energy(self, vid: str, e: float, flow: _Flow, dt: float) -> float:
        if not flow.charging:
            return e - flow.drain_w * dt
        spec = self.uav_specs[vid]
        if e >= spec.capacity_j:
            return e
        # Eq. (aircharge) integrated exactly, capped at capacity (plan-format rule 1).
        return min(spec.capacity_j, spec.charge.energy_after(e, dt))

    # Queries ------------------------------------------------------------------

    @property
    def vehicles(self) -> tuple[str, ...]:
        """The simulated vehicles, in plan order."""
        return tuple(self._plans)

    @property
    def mission_time_s(self) -> float:
        """Plan-format rule 5: the largest `t` of any `end` breakpoint."""
        return max((vp.end_time for vp in self.plan.vehicles), default=0.0)

    @property
    def coverage_time_s(self) -> float | None:
        """Plan-format rule 5: when the last of the plan's task sites is first visited."""
        times = [self.visit_times.get(s.id) for s in self.plan.task_sites]
        if any(t is None for t in times):
            return None
        return max((t for t in times if t is not None), default=0.0)

    @property
    def min_energy_j(self) -> dict[str, float]:
        """Each vehicle's lowest energy: flows are monotone inside an interval."""
        return {vid: min(e for _, e in self.energy_trace(vid)) for vid in self._plans}

    def energy_trace(self, vid: str) -> list[tuple[float, float]]:
        """(t, energy) at every event; a lump cost gives two entries at its instant."""
        out: list[tuple[float, float]] = []
        for t, left, right in zip(self.events, self._left, self._right, strict=True):
            out.append((t, left[vid]))
            if right[vid] != left[vid]:
                out.append((t, right[vid]))
        return out

    def energy_at(self, vid: str, t: float) -> float:
        """Right-continuous energy at t (recomputed exactly inside its interval)."""
        return self._energies_at(t)[vid]

    def energy_limits(self, vid: str, t: float) -> tuple[float, float]:
        """(left, right) limits of the energy at t: they differ at a lump cost."""
        k = bisect.bisect_left(self.events, t)
        if k < len(self.events) and self.events[k] == t:
            return (self._left[k][vid], self._right[k][vid])
        e = self.energy_at(vid, t)
        return (e, e)

    def _energies_at(self, t: float) -> dict[str, float]:
        _check_time(t)
        if not self.events:
            return {}
        k = bisect.bisect_right(self.events, t) - 1
        if k >= len(self._flows) or self.events[k] == t:
            return dict(self._right[k])
        return self._evaluate(k, t - self.events[k])

    def segments(self, vid: str) -> tuple[Segment, ...]:
        return self._segments[vid]

    def ground_phases(self, vid: str) -> tuple[GroundPhase, ...]:
        return self._phases.get(vid, ())

    def end_time(self, vid: str) -> float:
        return self._plans[vid].end_time

    def segment_at(self, vid: str, t: float) -> Segment | None:
        """The segment in force at t (the later one at a breakpoint); None after the end."""
        if t >= self.end_time(vid):
            return None
        k = bisect.bisect_right(self._t0s[vid], t) - 1
        return self._segments[vid][max(k, 0)]

    def host_kind(self, host: str | None) -> HostKind:
        if host in self.ugv_specs:
            return "ugv"
        if host is not None and any(d.id == host for d in self.world.depots):
            return "depot"
        return "unknown"

    def host_at(self, vid: str, t: float) -> str | None:
        """A UAV's host (depot or UGV id) at t, including after its end; None if not docked."""
        if vid not in self.uav_specs:
            return None
        seg = self.segment_at(vid, t)
        if seg is None:
            return self._rest.get(vid)
        return seg.host if seg.mode == "dock" else None

    def speed_at(self, vid: str, t: float) -> float:
        seg = self.segment_at(vid, t)
        return 0.0 if seg is None else seg.speed

    def max_speed_between(self, vid: str, t0: float, t1: float) -> float:
        """The fastest segment of `vid` overlapping (t0, t1) by a positive time."""
        return max((s.speed for s in self._segments[vid] if s.t0 < t1 and t0 < s.t1), default=0.0)

    def distance_between(self, vid: str, t0: float, t1: float) -> float:
        """How far `vid` travels in (t0, t1): its path length, segments clipped to the span."""
        out = 0.0
        for s in self._segments[vid]:
            lo, hi = max(t0, s.t0), min(t1, s.t1)
            if hi > lo and s.duration > 0.0:
                out += s.distance * (hi - lo) / s.duration
        return out

    def dock_spans(self, vid: str) -> tuple[tuple[str, float, float], ...]:
        """A UAV's spans on UGVs, (ugv, t0, t1): its runs of dock segments on one UGV, and
        its rest on a UGV after its end (to the UGV's own end)."""
        spans: list[tuple[str, float, float]] = []
        for s in self._segments.get(vid, ()):
            if s.mode != "dock" or self.host_kind(s.host) != "ugv" or s.host is None:
                continue
            if spans and spans[-1][0] == s.host and abs(spans[-1][2] - s.t0) < 1e-9:
                spans[-1] = (s.host, spans[-1][1], s.t1)
            else:
                spans.append((s.host, s.t0, s.t1))
        rest = self._rest.get(vid)
        if rest is not None and self.host_kind(rest) == "ugv":
            t_end, ugv_end = self.end_time(vid), self.end_time(rest)
            if spans and spans[-1][0] == rest and abs(spans[-1][2] - t_end) < 1e-9:
                spans[-1] = (rest, spans[-1][1], max(t_end, ugv_end))
            elif ugv_end > t_end:
                spans.append((rest, t_end, ugv_end))
        return tuple(spans)

    def position_at(self, vid: str, t: float) -> XY:
        """zeta(t)'s position; a UAV docked on a UGV rides along with it."""
        _check_time(t)
        host = self.host_at(vid, t)
        if host is not None and self.host_kind(host) == "ugv":
            return self.position_at(host, t)
        seg = self.segment_at(vid, t)
        if seg is None:
            end = self._plans[vid].timeline[-1]
            return (end.x, end.y)
        return seg.point_at(t)

    def docked_on(self, host: str, t: float) -> tuple[str, ...]:
        """The UAVs whose host at t is `host` (a UGV or depot id)."""
        return tuple(u for u in self.uav_specs if self.host_at(u, t) == host)

    def state_at(self, t: float) -> SystemState:
        """The implementation zeta(t) as a state x = [x_1, ..., x_J, gamma]."""
        energies = self._energies_at(t)
        states = []
        for vid, vp in self._plans.items():
            x, y = self.position_at(vid, t)
            seg = self.segment_at(vid, t)
            states.append(
                VehicleState(
                    id=vid,
                    type=vp.type,
                    x=x,
                    y=y,
                    energy_j=energies[vid],
                    host=self.host_at(vid, t),
                    docked=len(self.docked_on(vid, t)) if vp.type == "ugv" else 0,
                    airborne=seg is not None and seg.mode in AIRBORNE_MODES,
                )
            )
        return SystemState(tuple(states), t)

    # Visits -----------------------------------------------------------------

    def _visits(self) -> dict[str, float]:
        """Plan-format rule 4: first time some vehicle is within the visit radius of each site."""
        sites = {s.id: s for s in self.world.task_sites}
        sites.update({s.id: s for s in self.plan.task_sites})
        out: dict[str, float] = {}
        for site in sites.values():
            first = min((t for t in self._visit_candidates(site)), default=None)
            if first is not None:
                out[site.id] = first
        return out

    def _visit_candidates(self, site: TaskSitePoint) -> Iterable[float]:
        r = self.world.visit_radius_m
        for vid, segs in self._segments.items():
            for s in segs:
                # A docked UAV rides with its UGV, which sees the same points itself.
                if s.mode == "dock" and self.host_kind(s.host) == "ugv":
                    continue
                t = first_within(s, (site.x, site.y), r)
                if t is not None:
                    yield t
            end = self._plans[vid].timeline[-1]
            if inside((end.x, end.y), (site.x, site.y), r):
                yield end.t


def simulate(plan: Plan, model: PlanningModel) -> Simulation:
    """Re-simulate `plan` with the model's power curves and ground rules only."""
    return Simulation(plan, model)


def _check_time(t: float) -> None:
    if not t >= 0.0:
        raise ValueError(f"time must be >= 0, got {t}")
