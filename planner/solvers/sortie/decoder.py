"""Team plans as routes and sorties, decoded in continuous time.

A candidate (`Routes`) is one ordered list of task sites per vehicle; a UAV's
list is cut into sorties by `BREAK` markers. `Decoder.decode` turns it into an
implementation ζ in the continuous model (no sampled system, no time step):

* every UGV drives the along-road shortest paths through its sites at its top
  speed (the charging speed limit, if the rules set one, so a UAV may charge
  on it at any time, unless UAVs meet it only parked: then it charges them
  only once parked) and then waits where its last site is;
* every UAV, given those UGV trajectories, flies each sortie straight from
  site to site at its top speed (its energy per metre falls with speed up to
  the limit, so top speed is both the fastest and the cheapest way to cover a
  distance), and between two sorties recharges at the haven from which it
  reaches the end of its next sortie first: a charging depot, charged only as
  long as the next sortie needs, or a UGV: it flies to meet the UGV (where the
  UGV will be when it gets there, or a point ahead of the UGV where it waits
  landed, or hovering where the rules forbid landing off-pad), rides along
  while charging, and takes off wherever the UGV has carried it as soon as
  the charge covers the next sortie;
* a UAV that starts docked where a UGV stands may ride it before its first
  sortie, and launch near the sites it covers with a full battery;
* a sortie that cannot be flown on one battery from its best launch is cut
  where it must be, so every candidate decodes;
* where UGVs cannot carry UAVs (`rules.ugv_carries_uavs: false`), UAVs meet a
  UGV only where it has parked for good, as under the docking rules, and a UGV
  with UAVs on it at the start waits there until every one of them has taken
  off (its track begins with that hold, found by decoding again with it).

`Decoder` decodes the UGVs itself and each UAV with `planner.solvers.sortie.uav`
(its launches in `launch`, its havens and pads in `havens`).

The decoder's energies use the same curves as `planner.continuous.implementation`
(Pe_a at the flown speed, Pe_a(0) hovering, the exact charge curve, the
rules' landing and take-off lumps) plus a small margin; the plan it builds is
still only accepted after the continuous-model check.
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from planner.model.geometry import TOL_M2, circle_entry
from planner.model.plan import Plan, TaskSitePoint
from planner.model.problem import Agent, PlanningProblem
from planner.solvers.sortie.model import (
    UGV_SPEED_MARGIN_MPS,
    XY,
    Decoded,
    Occupancy,
    Routes,
    UavDecoded,
    UgvTrack,
)
from planner.solvers.sortie.planfile import plan_of
from planner.solvers.sortie.uav import UavDecoder
from vehicle_models.specs import UgvSpec

__all__ = ["Decoder"]

_T_TOL = 1e-6
_HOLD_ROUNDS = 4  # decodings to find how long UGVs must hold for the UAVs on them

# The cache key of a decoded UAV (UAV, route, UGV routes and holds, the pads other UAVs
# already occupy).
_UavKey = tuple[
    str,
    tuple[int, ...],
    tuple[tuple[int, ...], ...],
    tuple[tuple[str, tuple[XY, ...]], ...],
    tuple[float, ...],
]


class Decoder:
    """Decodes `Routes` for one planning problem (its vehicles, sites, depots, rules)."""

    def __init__(self, problem: PlanningProblem) -> None:
        self.problem = problem
        self.rules = problem.rules
        self.world = problem.world
        self.sites: tuple[TaskSitePoint, ...] = problem.sites
        self.site_xy: list[XY] = [(s.x, s.y) for s in self.sites]
        self.radius = self.world.visit_radius_m - 1.0
        self._sx = np.array([p[0] for p in self.site_xy], dtype=float)
        self._sy = np.array([p[1] for p in self.site_xy], dtype=float)
        self.agents: tuple[Agent, ...] = tuple(problem.agent(v.id) for v in problem.start.vehicles)
        self.ugv_ids = [a.id for a in self.agents if a.type == "ugv"]
        self.uav_ids = [a.id for a in self.agents if a.type == "uav"]
        self.order = [*self.ugv_ids, *self.uav_ids]
        self.index = {vid: i for i, vid in enumerate(self.order)}
        # Where the rules limit a UGV's speed while a UAV lands or takes off, or allow one
        # operation at a time, or let no UGV carry a UAV, UAVs meet a UGV only where it has
        # parked at the end of its route.
        self.carries = self.rules.ugv_carries_uavs
        self.parked_only = (
            self.rules.ugv_max_speed_docking_mps is not None
            or self.rules.single_pad_operations
            or not self.carries
        )
        self._road_points: list[XY] = [*self.site_xy]
        self._ugv_start_index: dict[str, int] = {}
        for gid in self.ugv_ids:
            st = problem.start.vehicle(gid)
            self._ugv_start_index[gid] = len(self._road_points)
            self._road_points.append((st.x, st.y))
        self._uav_cache: dict[_UavKey, UavDecoded] = {}
        self._ugv_cache: dict[tuple[str, tuple[int, ...], float], UgvTrack] = {}
        self._paths = self.world.roads.paths_between(self._road_points, math.inf)
        self._path_sites: dict[tuple[int, int], frozenset[int]] = {}
        self._uavs = UavDecoder(
            problem,
            site_xy=self.site_xy,
            leg_sites=self._leg_sites,
            ugv_speed=self.ugv_speed,
            parked_only=self.parked_only,
        )

    # -- geometry ----------------------------------------------------------------------------

    def _sites_near(self, path: Sequence[XY]) -> frozenset[int]:
        out: set[int] = set()
        for a, b in itertools.pairwise(path):
            out |= self._leg_sites(a, b)
        return frozenset(out)

    def _leg_sites(self, a: XY, b: XY) -> set[int]:
        """The sites within the visit radius of the straight leg a -> b."""
        if not self.site_xy:
            return set()
        dx, dy = b[0] - a[0], b[1] - a[1]
        l2 = dx * dx + dy * dy
        fx, fy = self._sx - a[0], self._sy - a[1]
        s = np.clip((fx * dx + fy * dy) / l2, 0.0, 1.0) if l2 > 0 else np.zeros_like(fx)
        d2 = (fx - s * dx) ** 2 + (fy - s * dy) ** 2  # geometry.segment_distance, vectorised
        return set(np.flatnonzero(d2 <= self.radius * self.radius + TOL_M2).tolist())

    # -- UGVs --------------------------------------------------------------------------------

    def _ugv_spec(self, gid: str) -> UgvSpec:
        return self.problem.ugv(gid).spec

    def ugv_speed(self, gid: str) -> float:
        v = self._ugv_spec(gid).max_speed_mps
        if self.rules.ugv_max_speed_charging_mps is not None and not self.parked_only:
            v = min(v, self.rules.ugv_max_speed_charging_mps)
        return max(0.1, v - UGV_SPEED_MARGIN_MPS)

    def decode_ugv(self, gid: str, route: Sequence[int], hold_s: float = 0.0) -> UgvTrack:
        """UGV gid's track through `route`, after waiting `hold_s` at its start."""
        st = self.problem.start.vehicle(gid)
        spec = self._ugv_spec(gid)
        v = self.ugv_speed(gid)
        ts, ps = [0.0], [(st.x, st.y)]
        if hold_s > 0.0:
            ts.append(hold_s)
            ps.append((st.x, st.y))
        visits: dict[int, float] = {}
        here = self._ugv_start_index[gid]
        for i, c in enumerate(self.site_xy):
            if math.dist(c, ps[0]) <= self.radius:
                visits[i] = 0.0
        last = 0.0
        for site in route:
            if site == here:
                continue
            path = self._paths.get((here, site))
            if path is None:
                continue  # unreachable on the road: the site stays uncovered
            t_leg0 = ts[-1]
            for q in path[1:]:
                d = math.dist(ps[-1], q)
                if d <= 1e-6:
                    continue
                ts.append(ts[-1] + d / v)
                ps.append(q)
            covers = self._path_sites.get((here, site))
            if covers is None:
                covers = self._path_sites[(here, site)] = self._sites_near(path)
            for i in covers:
                visits.setdefault(i, self._first_time_near(ts, ps, t_leg0, i))
            visits.setdefault(site, ts[-1])
            last = ts[-1]  # it ends its drive at the site (the plan must not end it moving)
            here = site
        drive = spec.power.power_w(v) * (ts[-1] - ts[0])
        if hold_s > 0.0:  # the hold draws the idle power, not the drive's
            drive = spec.power.power_w(v) * (ts[-1] - hold_s) + spec.power.power_w(0.0) * hold_s
        return UgvTrack(gid, ts, ps, visits, last, drive)

    def _first_time_near(self, ts: list[float], ps: list[XY], t_from: float, i: int) -> float:
        c = self.site_xy[i]
        k0 = bisect.bisect_left(ts, t_from - _T_TOL)
        for k in range(max(0, k0), len(ts) - 1):
            a, b = ps[k], ps[k + 1]
            s = circle_entry(c, a, b, self.radius)  # the first point within the radius
            if s is not None:
                return ts[k] + s * (ts[k + 1] - ts[k])
        return ts[-1]

    # -- the team ------------------------------------------------------------------------------

    def decode(self, cand: Routes) -> Decoded:
        holds = {gid: 0.0 for gid in self.ugv_ids}
        dec = self._decode(cand, holds)
        if self.carries:
            return dec
        # No UGV carries a UAV: one with UAVs on it before it drives holds until they have
        # taken off. The take-offs depend a little on the holds (the havens after the
        # sorties move with them), so decode again with the holds they ask for.
        for _ in range(_HOLD_ROUNDS):
            wanted = self._holds_wanted(dec, holds)
            if all(wanted[g] <= holds[g] + _T_TOL for g in holds):
                return dec
            if not all(math.isfinite(w) for w in wanted.values()):
                break  # a UAV that never leaves a UGV with a drive ahead of it
            holds = {g: max(holds[g], wanted[g]) for g in holds}
            dec = self._decode(cand, holds)
        return replace(dec, feasible=False)

    def _holds_wanted(self, dec: Decoded, holds: dict[str, float]) -> dict[str, float]:
        """How long each UGV must hold at its start: until the last UAV docked on it before
        it drives has taken off (infinite for one that would stay on for good)."""
        wanted = dict(holds)
        for u in dec.uavs.values():
            for host, t0, t1 in u.docks:
                g = dec.ugvs.get(host)
                if g is not None and t0 < g.moving_until - _T_TOL:
                    wanted[host] = max(wanted[host], t1)
        return wanted

    def _decode(self, cand: Routes, holds: dict[str, float]) -> Decoded:
        ugvs = {}
        for gid in self.ugv_ids:
            key = (gid, cand.routes[self.index[gid]], holds[gid])
            if key not in self._ugv_cache:
                self._ugv_cache[key] = self.decode_ugv(gid, key[1], key[2])
            ugvs[gid] = self._ugv_cache[key]
        occ: Occupancy = {}
        uavs: dict[str, UavDecoded] = {}
        ugv_key = tuple(cand.routes[self.index[g]] for g in self.ugv_ids)
        hold_key = tuple(holds[g] for g in self.ugv_ids)
        for uid in self.uav_ids:
            route = cand.routes[self.index[uid]]
            occupied = tuple((h, tuple(v)) for h, v in sorted(occ.items()))
            uav_key = (uid, route, ugv_key, occupied, hold_key)
            out = self._uav_cache.get(uav_key)
            if out is None:
                out = self._uavs.decode(uid, route, ugvs, occ)
                if len(self._uav_cache) > 50000:
                    self._uav_cache.clear()
                self._uav_cache[uav_key] = out
            uavs[uid] = out
            for host, a, b in out.docks:
                occ.setdefault(host, []).append((a, b))
        covered: set[int] = set()
        for g in ugvs.values():
            covered |= set(g.visits)
        for u in uavs.values():
            covered |= u.covered
        uncovered = frozenset(range(len(self.sites))) - covered
        mission = max(
            [u.end_t for u in uavs.values()] + [g.last_site_t for g in ugvs.values()] + [0.0]
        )
        feasible = all(u.feasible for u in uavs.values())
        for gid, g in ugvs.items():
            spec = self._ugv_spec(gid)
            idle = spec.power.power_w(0.0) * max(0.0, mission - g.moving_until)
            took = sum(u.gains.get(gid, 0.0) for u in uavs.values())
            use = g.drive_j + idle + took * self.rules.ugv_charge_efficiency
            if self.problem.start.vehicle(gid).energy_j - use < self.problem.agent(gid).reserve_j:
                feasible = False
        return Decoded(cand, mission, uncovered, feasible, ugvs, uavs)

    def to_plan(self, dec: Decoded) -> Plan:
        return plan_of(self.problem, dec)
