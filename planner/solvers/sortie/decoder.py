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
  where it must be, so every candidate decodes.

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
from planner.model.plan import Mode, Plan, TaskSitePoint
from planner.model.problem import Agent, PlanningProblem
from planner.model.transition import VehicleState
from planner.model.world import World
from planner.solvers.sortie.meet import ugv_havens, ugv_min_cost
from planner.solvers.sortie.model import (
    BREAK,
    ENERGY_MARGIN,
    SPEED_MARGIN_MPS,
    UGV_SPEED_MARGIN_MPS,
    XY,
    Decoded,
    GroundBreakpoint,
    Haven,
    Launch,
    Routes,
    UavBreakpoint,
    UavDecoded,
    UavState,
    UgvTrack,
)
from planner.solvers.sortie.planfile import plan_of, put
from vehicle_models.specs import UavSpec, UgvSpec

__all__ = ["Decoder"]

_T_TOL = 1e-6
_HAVEN_BUCKET_S = 5.0
HOP_S = 20.0  # a hop from a pad onto a UGV standing next to it: take off, land
_GROUND_PAD_S = 0.01  # a ground stay is never shorter than its landing and take-off

# The cache keys: a sortie's haven estimate (UAV, last site or point, time bucket, UGV tracks)
# and a decoded UAV (UAV, route, UGV routes, the pads other UAVs already occupy).
_HavenKey = tuple[str, int | XY, int, *tuple[int, ...]]
_UavKey = tuple[
    str, tuple[int, ...], tuple[tuple[int, ...], ...], tuple[tuple[str, tuple[XY, ...]], ...]
]
_Occupancy = dict[str, list[tuple[float, float]]]  # host -> (start, end) of the docks on it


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
        self.dock_radius = self.world.dock_radius_m
        self.agents: tuple[Agent, ...] = tuple(problem.agent(v.id) for v in problem.start.vehicles)
        self.ugv_ids = [a.id for a in self.agents if a.type == "ugv"]
        self.uav_ids = [a.id for a in self.agents if a.type == "uav"]
        self.order = [*self.ugv_ids, *self.uav_ids]
        self.index = {vid: i for i, vid in enumerate(self.order)}
        self.pads: dict[str, int | None] = {g.id: g.spec.pads for g in problem.ugvs}
        # Where the rules limit a UGV's speed while a UAV lands or takes off, or allow one
        # operation at a time, UAVs meet a UGV only where it has parked at the end of its route.
        self.parked_only = (
            self.rules.ugv_max_speed_docking_mps is not None or self.rules.single_pad_operations
        )
        self.depots = {d.id: d for d in self.world.depots}
        self._depot_xy = [(d.x, d.y) for d in self.world.depots]
        for d in self.world.depots:
            self.pads[d.id] = d.uav_pads
        self._road_points: list[XY] = [*self.site_xy]
        self._ugv_start_index: dict[str, int] = {}
        for gid in self.ugv_ids:
            st = problem.start.vehicle(gid)
            self._ugv_start_index[gid] = len(self._road_points)
            self._road_points.append((st.x, st.y))
        self._uav_params: dict[str, tuple[UavSpec, float, float, float]] = {}
        self._uav_cache: dict[_UavKey, UavDecoded] = {}
        self._haven_cache: dict[_HavenKey, float] = {}
        self._ugv_cache: dict[tuple[str, tuple[int, ...]], UgvTrack] = {}
        self._paths = self.world.roads.paths_between(self._road_points, math.inf)
        self._path_sites: dict[tuple[int, int], frozenset[int]] = {}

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

    def _charges_moving(self, gid: str) -> bool:
        """Whether a UAV aboard UGV gid charges while it drives (Eq. 22 under the rules)."""
        limit = self.rules.ugv_max_speed_charging_mps
        return limit is None or self.ugv_speed(gid) <= limit

    def decode_ugv(self, gid: str, route: Sequence[int]) -> UgvTrack:
        st = self.problem.start.vehicle(gid)
        spec = self._ugv_spec(gid)
        v = self.ugv_speed(gid)
        ts, ps = [0.0], [(st.x, st.y)]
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

    # -- UAV physics -----------------------------------------------------------------------

    def _uav(self, uid: str) -> tuple[UavSpec, float, float, float]:
        hit = self._uav_params.get(uid)
        if hit is not None:
            return hit
        a = self.problem.uav(uid)
        spec = a.spec
        v = spec.max_speed_mps - SPEED_MARGIN_MPS
        epm = spec.power.power_w(v) / v
        reserve = a.reserve_j + ENERGY_MARGIN * spec.capacity_j
        self._uav_params[uid] = (spec, v, epm, reserve)
        return spec, v, epm, reserve

    def _depot_havens(self, p: XY, t: float, v: float, epm: float, charging: bool) -> list[Haven]:
        out = []
        for d in self.depots.values():
            if charging and not d.charges_uavs:
                continue
            dist = math.dist(p, (d.x, d.y))
            out.append(
                Haven(
                    "depot",
                    d.id,
                    t + dist / v,
                    (d.x, d.y),
                    t + dist / v,
                    dist * epm + self.rules.landing_energy_j,
                )
            )
        return out

    def _meetings(
        self, g: UgvTrack, p: XY, t0: float, v: float, epm: float, hover_w: float
    ) -> list[Haven]:
        """Ways to meet UGV `g` from p at t0: intercept it, or wait for it ahead of it."""
        wait_w = 0.0 if self.rules.off_pad_landing else hover_w
        return ugv_havens(
            g,
            p,
            t0,
            v,
            epm,
            wait_w=wait_w,
            landing_j=self.rules.landing_energy_j,
            parked_only=self.parked_only,
        )

    def _meet_cost(
        self, g: UgvTrack, p: XY, t0: float, v: float, epm: float, wait_w: float, bound: float
    ) -> float:
        return ugv_min_cost(
            g, p, t0, v, epm, wait_w=wait_w, bound=bound, parked_only=self.parked_only
        )

    # -- pads --------------------------------------------------------------------------------

    def _pad_free(self, occ: _Occupancy, host: str, t0: float, t1: float) -> bool:
        pads = self.pads.get(host)
        if pads is None:
            return True
        inside = [(a, b) for a, b in occ.get(host, ()) if a < t1 and b > t0]
        if len(inside) < pads:
            return True
        events = sorted(
            [(max(a, t0), 1) for a, b in inside] + [(min(b, t1), -1) for a, b in inside]
        )
        n = 0
        for _, d in events:
            n += d
            if n >= pads:
                return False
        return True

    # -- one UAV -------------------------------------------------------------------------------

    def _sortie_need(
        self, uid: str, sites: Sequence[int], p: XY, t: float, ugvs: dict[str, UgvTrack]
    ) -> tuple[float, float, XY]:
        """Energy to fly `sites` from p (airborne at t) and reach the cheapest haven."""
        spec, v, epm, reserve = self._uav(uid)
        d = 0.0
        here = p
        xy = self.site_xy
        for s in sites:
            q = xy[s]
            d += math.dist(here, q)
            here = q
        t += d / v
        # The haven after the sortie, priced at the end of a short time bucket. This is
        # only the decoder's estimate of what a launch needs: where the sortie really
        # ends is chosen by `_arrive`, which checks the exact energy.
        bucket = math.floor(t / _HAVEN_BUCKET_S)
        key: _HavenKey = (uid, sites[-1] if sites else here, bucket, *map(id, ugvs.values()))
        best = self._haven_cache.get(key)
        if best is None:
            t_hi = (bucket + 1) * _HAVEN_BUCKET_S
            best = math.inf
            for dx, dy in self._depot_xy:
                best = min(best, math.dist(here, (dx, dy)))
            best *= epm
            wait_w = 0.0 if self.rules.off_pad_landing else spec.power.hover_w()
            for g in ugvs.values():
                best = min(best, self._meet_cost(g, here, t_hi, v, epm, wait_w, best))
            if len(self._haven_cache) > 200_000:
                self._haven_cache.clear()
            self._haven_cache[key] = best
        return d * epm + best + self.rules.landing_energy_j + reserve, t, here

    def _launches(
        self,
        uid: str,
        st: UavState,
        sites: Sequence[int],
        ugvs: dict[str, UgvTrack],
        occ: _Occupancy,
    ) -> list[Launch]:
        """Feasible ways to start a sortie."""
        spec = self._uav(uid)[0]
        r = self.rules
        out: list[Launch] = []
        if st.where == "air":
            need, t_last, _ = self._sortie_need(uid, sites, st.p, st.t, ugvs)
            if st.e >= need:
                out.append((t_last, [], st, None))
            return out
        ground_mode: Mode = (
            "dock" if st.where in ("depot", "ugv") else ("landed" if r.off_pad_landing else "hover")
        )
        if st.where in ("depot", "landed"):
            charges = st.where == "depot" and self.depots[st.on_host()].charges_uavs
            t_off = max(st.t, st.charge_from) + r.takeoff_time_s + _GROUND_PAD_S
            need, _, _ = self._sortie_need(uid, sites, st.p, t_off, ugvs)
            need += r.takeoff_energy_j
            e = st.e
            if need > e and charges:
                dt = spec.time_to_charge(e, need)
                if math.isfinite(dt):
                    t_off = max(t_off, st.charge_from + dt + r.takeoff_time_s)
                    e = spec.charged(e, t_off - r.takeoff_time_s - st.charge_from)
            if e >= need:
                _, t_last, _ = self._sortie_need(uid, sites, st.p, t_off, ugvs)
                air = UavState(t_off, st.p, e - r.takeoff_energy_j, "air")
                bps: list[GroundBreakpoint] = [
                    (st.t, st.p, ground_mode, st.host if st.where == "depot" else None)
                ]
                out.append((t_last, bps, air, None))
            for g in ugvs.values():
                board = self._board(uid, st, g, ground_mode, sites, ugvs, occ)
                if board is not None:
                    out.append(board)
        elif st.where == "ugv":
            g = ugvs[st.on_host()]
            ride = self._ride(uid, st, sites, g, ugvs, occ)
            if ride is not None:
                out.append(ride)
        return out

    def _board(
        self,
        uid: str,
        st: UavState,
        g: UgvTrack,
        ground_mode: Mode,
        sites: Sequence[int],
        ugvs: dict[str, UgvTrack],
        occ: _Occupancy,
    ) -> Launch | None:
        """Board UGV g standing next to the UAV, then ride it (see `_ride`).

        Boarding is a short hop, as a ground station flies it (the UAV sits on a
        depot pad or the ground, not on the UGV): take off, land on the UGV where
        it is `HOP_S` later, paying take-off, flight and landing.
        """
        if math.dist(g.pos(st.t), st.p) > self.dock_radius:
            return None
        spec, v, _, reserve = self._uav(uid)
        r = self.rules
        t_air = max(st.t, st.charge_from) + r.takeoff_time_s + _GROUND_PAD_S
        t_on = t_air + HOP_S
        if self.parked_only and g.moving_until > t_air:
            return None  # it may land only on a parked UGV
        q = g.pos(t_on)
        d = math.dist(st.p, q)
        if d > v * HOP_S:
            return None
        cost = r.takeoff_energy_j + spec.power.power_w(d / HOP_S) * HOP_S + r.landing_energy_j
        if st.e - cost < reserve:
            return None
        on = UavState(t_on, q, st.e - cost, "ugv", g.id, charge_from=t_on + r.landing_time_s)
        ride = self._ride(uid, on, sites, g, ugvs, occ)
        if ride is None:
            return None
        t_last, bps, air, host = ride
        host_here = st.host if st.where == "depot" else None
        hop: list[GroundBreakpoint] = [
            (st.t, st.p, ground_mode, host_here),
            (t_air, st.p, "move", None),
        ]
        return (t_last, [*hop, *bps], air, host)

    def _ride(
        self,
        uid: str,
        st: UavState,
        sites: Sequence[int],
        g: UgvTrack,
        ugvs: dict[str, UgvTrack],
        occ: _Occupancy,
    ) -> Launch | None:
        """Ride UGV g from st.t; take off as soon as the charge covers the sortie."""
        spec, _, epm, _ = self._uav(uid)
        r = self.rules
        c0 = max(st.t, st.charge_from)
        if not self._charges_moving(g.id):
            c0 = max(c0, g.moving_until)  # it charges once the UGV has parked

        def margin(tau: float) -> tuple[float, float]:
            e = spec.charged(st.e, max(0.0, tau - r.takeoff_time_s - c0)) - r.takeoff_energy_j
            need, _, _ = self._sortie_need(uid, sites, g.pos(tau), tau, ugvs)
            return e - need, e

        t_min = c0 + r.takeoff_time_s + _GROUND_PAD_S
        if self.parked_only:
            t_min = max(t_min, g.moving_until + r.takeoff_time_s + 0.5)  # after rounding, too
        full_t = spec.time_to_charge(st.e, spec.capacity_j * 0.999)
        t_max = (
            max(g.moving_until, c0 + (full_t if math.isfinite(full_t) else 0.0)) + r.takeoff_time_s
        )
        # The earliest take-off whose charge covers the sortie. d(margin)/d(tau) is the
        # charge power minus how fast the need grows as the UGV moves (at most its speed
        # times the UAV's energy per metre, for the flight and for the haven after it),
        # so stepping by -margin / (charge power + that bound) never steps past the root.
        drift_w = 2.0 * self.ugv_speed(g.id) * epm
        tau = t_min
        found = None
        for _ in range(80):
            m, e = margin(tau)
            if m >= 0.0:
                found = tau
                break
            if tau >= t_max:
                break
            rate = spec.charge.charge_power_w(e) + drift_w
            tau = min(t_max, tau + max(0.5, -m / rate))
        if found is None:
            return None
        if not self._pad_free(occ, g.id, st.t, found):
            return None
        _, e = margin(found)
        p = g.pos(found)
        _, t_last, _ = self._sortie_need(uid, sites, p, found, ugvs)
        bps: list[GroundBreakpoint] = [(st.t, g.pos(st.t), "dock", g.id)]
        return (t_last, bps, UavState(found, p, e, "air"), g.id)

    def _arrive(
        self,
        uid: str,
        st: UavState,
        ugvs: dict[str, UgvTrack],
        occ: _Occupancy,
        charging: bool,
    ) -> list[Haven]:
        spec, v, epm, reserve = self._uav(uid)
        floor = reserve - ENERGY_MARGIN * spec.capacity_j
        havens = self._depot_havens(st.p, st.t, v, epm, charging)
        for g in ugvs.values():
            options = [
                h
                for h in self._meetings(g, st.p, st.t, v, epm, spec.power.hover_w())
                if st.e - h.cost_j >= floor
            ]
            # the earliest meeting and the cheapest one are the ones worth trying
            if options:
                havens.append(min(options, key=lambda h: h.t_land))
                havens.append(min(options, key=lambda h: h.cost_j))
        return [h for h in havens if st.e - h.cost_j >= floor]

    def decode_uav(
        self,
        uid: str,
        route: Sequence[int],
        ugvs: dict[str, UgvTrack],
        occ: _Occupancy,
    ) -> UavDecoded:
        spec, v, epm, _ = self._uav(uid)
        r = self.rules
        s0 = self.problem.start.vehicle(uid)
        st = _initial_state(s0, self.world, ugvs)
        sorties: list[list[int]] = [
            list(grp) for k, grp in itertools.groupby(route, key=lambda s: s == BREAK) if not k
        ]
        bps: list[UavBreakpoint] = []
        docks: list[tuple[str, float, float]] = []
        gains: dict[str, float] = {}
        covered: set[int] = set()
        cuts = 0
        feasible = True
        first_modes: dict[str, Mode] = {"depot": "dock", "ugv": "dock", "air": "move"}
        first_mode = first_modes.get(st.where, "landed")
        bps.append((0.0, st.p, first_mode, st.host if first_mode == "dock" else None, None))
        k = 0
        while k < len(sorties):
            sites = sorties[k]
            launch = self._best_launch(uid, st, sites, ugvs, occ)
            if launch is None:
                # cut: the longest prefix some launch can fly
                n = self._longest_prefix(uid, st, sites, ugvs, occ)
                if n == 0:
                    feasible = False
                    break
                sorties[k : k + 1] = [sites[:n], sites[n:]]
                cuts += 1
                continue
            _, lbps, air, ride = launch
            for t, p, mode, host in lbps:
                put(bps, (t, p, mode, host, None))
            if ride is not None:
                on = next(b[0] for b in lbps if b[2] == "dock" and b[3] == ride)
                docks.append((ride, on, air.t))
                gains[ride] = gains.get(ride, 0.0) + max(0.0, air.e + r.takeoff_energy_j - st.e)
            elif st.where == "depot":
                docks.append((st.on_host(), st.t, air.t))
            put(bps, (air.t, air.p, "move", None, None))
            here, t, e = air.p, air.t, air.e
            for s in sites:
                q = self.site_xy[s]
                d = math.dist(here, q)
                covered |= self._leg_sites(here, q)
                t += d / v
                e -= d * epm
                put(bps, (t, q, "move", None, s))
                here = q
            st = UavState(t, here, e, "air")
            last = k == len(sorties) - 1
            havens = self._arrive(uid, st, ugvs, occ, charging=not last)
            havens = [h for h in havens if self._pad_free(occ, h.id, h.t_land, h.t_land + 1.0)]
            if not havens:
                feasible = False
                break
            if last:
                h = min(havens, key=lambda h: (h.t_land, h.cost_j))
            else:
                nxt = sorties[k + 1]

                def score(h: Haven, st: UavState = st, nxt: list[int] = nxt) -> float:
                    sh = self._landed_state(st, h)
                    best = self._best_launch(uid, sh, nxt, ugvs, occ)
                    return best[0] if best is not None else math.inf

                h = min(havens, key=score)
            covered |= self._leg_sites(here, h.p)
            if h.wait_from > t + _T_TOL:
                put(bps, (h.wait_from, h.p, "move", None, None))  # arrival at the wait point
            if h.t_land > h.wait_from + _T_TOL:
                wait_mode: Mode = "landed" if r.off_pad_landing else "hover"
                put(bps, (h.wait_from, h.p, wait_mode, None, None))
            put(bps, (h.t_land, h.p, "dock", h.id, None))
            st = self._landed_state(st, h)
            k += 1
        end_t = st.t + (r.landing_time_s if st.where != "air" else 0.0)
        if st.where in ("depot", "ugv"):
            end_host = st.on_host()
            docks.append((end_host, st.t, math.inf))
            if st.where == "ugv":
                gains[end_host] = gains.get(end_host, 0.0) + spec.capacity_j - st.e
        if not sorties and st.where in ("air", "landed"):
            havens = self._arrive(uid, replace(st, where="air"), ugvs, occ, charging=False)
            if havens:
                h = min(havens, key=lambda h: (h.t_land, h.cost_j))
                if st.where == "landed":
                    put(bps, (st.t, st.p, "move", None, None))
                put(bps, (h.t_land, h.p, "dock", h.id, None))
                end_t = h.t_land + r.landing_time_s
                docks.append((h.id, h.t_land, math.inf))
            else:
                feasible = False
        return UavDecoded(uid, bps, end_t, docks, gains, covered, cuts, feasible)

    def _landed_state(self, st: UavState, h: Haven) -> UavState:
        return UavState(
            h.t_land,
            h.p,
            st.e - h.cost_j,
            h.kind,
            h.id,
            charge_from=h.t_land + self.rules.landing_time_s,
        )

    def _best_launch(
        self,
        uid: str,
        st: UavState,
        sites: Sequence[int],
        ugvs: dict[str, UgvTrack],
        occ: _Occupancy,
    ) -> Launch | None:
        options = self._launches(uid, st, sites, ugvs, occ)
        return min(options, key=lambda o: o[0]) if options else None

    def _longest_prefix(
        self,
        uid: str,
        st: UavState,
        sites: Sequence[int],
        ugvs: dict[str, UgvTrack],
        occ: _Occupancy,
    ) -> int:
        lo, hi = 0, len(sites)  # lo feasible (0 trivially), hi infeasible
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if self._best_launch(uid, st, sites[:mid], ugvs, occ) is not None:
                lo = mid
            else:
                hi = mid
        return lo

    # -- the team ------------------------------------------------------------------------------

    def decode(self, cand: Routes) -> Decoded:
        ugvs = {}
        for gid in self.ugv_ids:
            key = (gid, cand.routes[self.index[gid]])
            if key not in self._ugv_cache:
                self._ugv_cache[key] = self.decode_ugv(gid, key[1])
            ugvs[gid] = self._ugv_cache[key]
        occ: _Occupancy = {}
        uavs: dict[str, UavDecoded] = {}
        ugv_key = tuple(cand.routes[self.index[g]] for g in self.ugv_ids)
        for uid in self.uav_ids:
            route = cand.routes[self.index[uid]]
            uav_key = (uid, route, ugv_key, tuple((h, tuple(v)) for h, v in sorted(occ.items())))
            out = self._uav_cache.get(uav_key)
            if out is None:
                out = self.decode_uav(uid, route, ugvs, occ)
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


def _initial_state(s0: VehicleState, world: World, ugvs: dict[str, UgvTrack]) -> UavState:
    p = (s0.x, s0.y)
    if s0.airborne:
        return UavState(0.0, p, s0.energy_j, "air")
    if s0.host is not None and s0.host in ugvs:
        return UavState(0.0, p, s0.energy_j, "ugv", s0.host)
    if s0.host is not None and any(d.id == s0.host for d in world.depots):
        return UavState(0.0, p, s0.energy_j, "depot", s0.host)
    depot = world.depot_at(*p)
    if depot is not None:
        return UavState(0.0, p, s0.energy_j, "depot", depot.id)
    return UavState(0.0, p, s0.energy_j, "landed")
