"""Team plans as routes and sorties, decoded in continuous time.

A candidate (`Routes`) is one ordered list of task sites per vehicle; a UAV's
list is cut into sorties by `BREAK` markers. `Decoder.decode` turns it into an
implementation ζ in the continuous model (no sampled system, no time step):

* every UGV drives the along-road shortest paths through its sites at its top
  speed (the charging speed limit, if the rules set one, so a UAV may charge
  on it at any time) and then waits where its last site is;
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

The decoder's energies use the same curves as `planner.implementation`
(Pe_a at the flown speed, Pe_a(0) hovering, the exact charge curve, the
rules' landing and take-off lumps) plus a small margin; the plan it builds is
still only accepted after the continuous-model check.
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from planner.implementation import simulate
from planner.plan import Breakpoint, Mode, Plan, TaskSitePoint, VehiclePlan
from planner.problem import Agent, PlanningProblem
from planner.transition import VehicleState
from vehicle_models.specs import UavSpec, UgvSpec

__all__ = ["BREAK", "Decoded", "Decoder", "Routes"]

XY = tuple[float, float]
BREAK = -1  # in a UAV's route: recharge between the sites before and after
SPEED_MARGIN_MPS = 0.02  # plan times are rounded to 1 ms
ENERGY_MARGIN = 0.002  # of a UAV's capacity, kept back from every sortie
UGV_SPEED_MARGIN_MPS = 0.01
_T_TOL = 1e-6
TIE_WEIGHT = 0.01
_HAVEN_BUCKET_S = 5.0
_GROUND_PAD_S = 0.01  # a ground stay is never shorter than its landing and take-off


@dataclass(frozen=True)
class Routes:
    """One candidate: every vehicle's ordered task-site indices (UAVs with BREAKs)."""

    routes: tuple[tuple[int, ...], ...]  # in the decoder's vehicle order

    def with_route(self, i: int, route: Sequence[int]) -> Routes:
        r = list(self.routes)
        r[i] = tuple(route)
        return Routes(tuple(r))


@dataclass
class _Ugv:
    """A decoded UGV trajectory: breakpoints (t, x, y), stationary after the last."""

    id: str
    ts: list[float]
    ps: list[XY]
    visits: dict[int, float]  # site index -> first time within the visit radius
    last_site_t: float
    drive_j: float

    def pos(self, t: float) -> XY:
        i = bisect.bisect_right(self.ts, t) - 1
        if i < 0:
            return self.ps[0]
        if i >= len(self.ts) - 1:
            return self.ps[-1]
        t0, t1 = self.ts[i], self.ts[i + 1]
        s = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
        (x0, y0), (x1, y1) = self.ps[i], self.ps[i + 1]
        return (x0 + s * (x1 - x0), y0 + s * (y1 - y0))

    @property
    def moving_until(self) -> float:
        return self.ts[-1]


@dataclass
class _State:
    t: float
    p: XY
    e: float
    where: str  # "air", "landed", "depot", "ugv"
    host: str | None = None
    charge_from: float = 0.0  # when charging may start (after a landing window)


@dataclass
class _UavOut:
    id: str
    bps: list[tuple[float, XY, Mode, str | None, int | None]]  # t, p, mode, host, site
    end_t: float
    docks: list[tuple[str, float, float]]  # host, t0, t1 (t1 = inf: to the end)
    gains: dict[str, float]  # UGV id -> energy the UAV took from it
    covered: set[int]
    cuts: int
    feasible: bool


@dataclass
class Decoded:
    """A candidate in the continuous model: its objective and what it covers."""

    routes: Routes
    mission_s: float
    uncovered: frozenset[int]
    feasible: bool
    ugvs: dict[str, _Ugv] = field(repr=False)
    uavs: dict[str, _UavOut] = field(repr=False)

    @property
    def cost(self) -> float:
        """The mission time, penalties for what is missing, and a small tie-breaker.

        The objective is a makespan, so most moves leave it unchanged; the sum of
        every vehicle's own finish time, weighted far below a second, tells the
        search which of two equally long missions leaves the others more slack.
        """
        penalty = 0.0 if self.feasible else 1e6
        finish = sum(u.end_t for u in self.uavs.values()) + sum(
            g.last_site_t for g in self.ugvs.values()
        )
        return self.mission_s + 1e5 * len(self.uncovered) + penalty + TIE_WEIGHT * finish


Launch = tuple[float, list[tuple[float, XY, Mode, str | None]], "_State", str | None]
"""(time of the sortie's last site, ground breakpoints before it, airborne state, ride host)."""


@dataclass(frozen=True)
class _Haven:
    kind: str  # "depot" or "ugv"
    id: str
    t_land: float  # the instant the dock starts
    p: XY
    wait_from: float  # arrival at p (waits until t_land)
    cost_j: float  # flight + wait + landing energy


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
        fleet = problem.fleet
        self.pads: dict[str, int | None] = {}
        for v in fleet.vehicles:
            if v.type == "ugv":
                self.pads[v.id] = fleet.ugv_spec(v).pads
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
        self._uav_cache: dict[tuple, _UavOut] = {}
        self._haven_cache: dict[tuple, float] = {}  # type: ignore[type-arg]  # type: ignore[type-arg]
        self._ugv_cache: dict[tuple[str, tuple[int, ...]], _Ugv] = {}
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
        d2 = (fx - s * dx) ** 2 + (fy - s * dy) ** 2
        return set(np.flatnonzero(d2 <= self.radius * self.radius).tolist())

    # -- UGVs --------------------------------------------------------------------------------

    def _ugv_spec(self, gid: str) -> UgvSpec:
        spec = self.problem.agent(gid).ugv
        if spec is None:
            raise ValueError(f"{gid} is not a UGV")
        return spec

    def ugv_speed(self, gid: str) -> float:
        v = self._ugv_spec(gid).max_speed_mps
        if self.rules.ugv_max_speed_charging_mps is not None:
            v = min(v, self.rules.ugv_max_speed_charging_mps)
        return max(0.1, v - UGV_SPEED_MARGIN_MPS)

    def decode_ugv(self, gid: str, route: Sequence[int]) -> _Ugv:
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
        return _Ugv(gid, ts, ps, visits, last, drive)

    def _first_time_near(self, ts: list[float], ps: list[XY], t_from: float, i: int) -> float:
        c = self.site_xy[i]
        k0 = bisect.bisect_left(ts, t_from - _T_TOL)
        for k in range(max(0, k0), len(ts) - 1):
            a, b = ps[k], ps[k + 1]
            if _seg_dist(c, a, b) <= self.radius:
                # the first point of the segment within the radius
                s = _entry(c, a, b, self.radius)
                return ts[k] + s * (ts[k + 1] - ts[k])
        return ts[-1]

    # -- UAV physics -----------------------------------------------------------------------

    def _uav(self, uid: str) -> tuple[UavSpec, float, float, float]:
        hit = self._uav_params.get(uid)
        if hit is not None:
            return hit
        a = self.problem.agent(uid)
        spec = a.uav
        if spec is None:
            raise ValueError(f"{uid} is not a UAV")
        v = spec.max_speed_mps - SPEED_MARGIN_MPS
        epm = spec.power.power_w(v) / v
        reserve = a.reserve_j + ENERGY_MARGIN * spec.capacity_j
        self._uav_params[uid] = (spec, v, epm, reserve)
        return spec, v, epm, reserve

    def _depot_havens(self, p: XY, t: float, v: float, epm: float, charging: bool) -> list[_Haven]:
        out = []
        for d in self.depots.values():
            if charging and not d.charges_uavs:
                continue
            dist = math.dist(p, (d.x, d.y))
            out.append(
                _Haven(
                    "depot",
                    d.id,
                    t + dist / v,
                    (d.x, d.y),
                    t + dist / v,
                    dist * epm + self.rules.landing_energy_j,
                )
            )
        return out

    def _ugv_havens(
        self, g: _Ugv, p: XY, t0: float, v: float, epm: float, hover_w: float
    ) -> list[_Haven]:
        """Ways to meet UGV `g` from p at t0: intercept it, or wait for it ahead of it."""
        landing = self.rules.landing_energy_j
        wait_w = 0.0 if self.rules.off_pad_landing else hover_w
        out: list[_Haven] = []
        if self.parked_only:
            q = g.ps[-1]
            arrive = t0 + math.dist(p, q) / v
            tq = max(arrive, g.ts[-1])
            return [
                _Haven(
                    "ugv",
                    g.id,
                    tq,
                    q,
                    arrive,
                    math.dist(p, q) * epm + wait_w * (tq - arrive) + landing,
                )
            ]
        ti, qi = self._intercept(g, p, t0, v)
        out.append(_Haven("ugv", g.id, ti, qi, ti, math.dist(p, qi) * epm + landing))
        k0 = max(0, bisect.bisect_right(g.ts, t0) - 1)
        for k in range(k0, len(g.ts)):
            if k + 1 < len(g.ts):
                a, b = g.ps[k], g.ps[k + 1]
                s = _project(p, a, b)
                tq = g.ts[k] + s * (g.ts[k + 1] - g.ts[k])
                q = (a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1]))
            else:
                q, tq = g.ps[-1], g.ts[-1]
            arrive = t0 + math.dist(p, q) / v
            if arrive > tq:
                continue  # the UGV has passed: the intercept covers it
            cost = math.dist(p, q) * epm + wait_w * (tq - arrive) + landing
            out.append(_Haven("ugv", g.id, tq, q, arrive, cost))
        return out

    def _intercept(self, g: _Ugv, p: XY, t0: float, v: float) -> tuple[float, XY]:
        """The earliest t >= t0 with |p_g(t) - p| <= v (t - t0) (the UGV is slower)."""

        def gap(t: float) -> float:
            return v * (t - t0) - math.dist(g.pos(t), p)

        k0 = max(0, bisect.bisect_right(g.ts, t0) - 1)
        lo = t0
        for k in range(k0 + 1, len(g.ts)):
            hi = g.ts[k]
            if hi <= t0:
                continue
            if gap(hi) >= 0.0:
                for _ in range(40):
                    mid = 0.5 * (lo + hi)
                    if gap(mid) >= 0.0:
                        hi = mid
                    else:
                        lo = mid
                return hi, g.pos(hi)
            lo = hi
        q = g.ps[-1]
        t = max(g.ts[-1], t0 + math.dist(p, q) / v)
        return t, q

    # -- pads --------------------------------------------------------------------------------

    def _pad_free(
        self, occ: dict[str, list[tuple[float, float]]], host: str, t0: float, t1: float
    ) -> bool:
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
        self, uid: str, sites: Sequence[int], p: XY, t: float, ugvs: dict[str, _Ugv]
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
        key = (
            uid,
            sites[-1] if sites else here,
            math.floor(t / _HAVEN_BUCKET_S),
            *map(id, ugvs.values()),
        )
        best = self._haven_cache.get(key)
        if best is None:
            t_hi = (key[2] + 1) * _HAVEN_BUCKET_S
            best = math.inf
            for dx, dy in self._depot_xy:
                best = min(best, math.dist(here, (dx, dy)))
            best *= epm
            wait_w = 0.0 if self.rules.off_pad_landing else spec.power.hover_w()
            for g in ugvs.values():
                best = min(best, self._ugv_min_cost(g, here, t_hi, v, epm, wait_w, best))
            if len(self._haven_cache) > 200_000:
                self._haven_cache.clear()
            self._haven_cache[key] = best
        return d * epm + best + self.rules.landing_energy_j + reserve, t, here

    def _ugv_min_cost(
        self, g: _Ugv, p: XY, t0: float, v: float, epm: float, wait_w: float, bound: float
    ) -> float:
        """The cheapest way to meet UGV g from p at t0 (flight and waiting energy)."""
        if self.parked_only:
            q = g.ps[-1]
            arrive = t0 + math.dist(p, q) / v
            return math.dist(p, q) * epm + wait_w * max(0.0, g.ts[-1] - arrive)
        best = math.inf
        lower = math.inf  # distance to the UGV's whole future path: no meeting is cheaper
        k0 = max(0, bisect.bisect_right(g.ts, t0) - 1)
        ts, ps = g.ts, g.ps
        n = len(ts)
        for k in range(k0, n):
            if k + 1 < n:
                a, b = ps[k], ps[k + 1]
                sk = _project(p, a, b)
                tq = ts[k] + sk * (ts[k + 1] - ts[k])
                q = (a[0] + sk * (b[0] - a[0]), a[1] + sk * (b[1] - a[1]))
            else:
                q, tq = ps[-1], ts[-1]
            dist = math.dist(p, q)
            lower = min(lower, dist)
            arrive = t0 + dist / v
            if arrive <= tq:
                best = min(best, dist * epm + wait_w * (tq - arrive))
        if best > lower * epm and lower * epm < bound:
            _, qi = self._intercept(g, p, t0, v)
            best = min(best, math.dist(p, qi) * epm)
        return best

    def _launches(
        self,
        uid: str,
        st: _State,
        sites: Sequence[int],
        ugvs: dict[str, _Ugv],
        occ: dict[str, list[tuple[float, float]]],
    ) -> list[Launch]:
        """Feasible ways to start a sortie."""
        spec = self._uav(uid)[0]
        r = self.rules
        out = []
        if st.where == "air":
            need, t_last, _ = self._sortie_need(uid, sites, st.p, st.t, ugvs)
            if st.e >= need:
                out.append((t_last, [], st, None))
            return out
        ground_mode: Mode = (
            "dock" if st.where in ("depot", "ugv") else ("landed" if r.off_pad_landing else "hover")
        )
        if st.where in ("depot", "landed"):
            charges = st.where == "depot" and self.depots[st.host].charges_uavs  # type: ignore[index]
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
                air = _State(t_off, st.p, e - r.takeoff_energy_j, "air")
                bps = [(st.t, st.p, ground_mode, st.host if st.where == "depot" else None)]
                out.append((t_last, bps, air, None))
            # board a UGV standing here
            for g in ugvs.values():
                if math.dist(g.pos(st.t), st.p) <= self.dock_radius * 0.5:
                    ride = self._ride(uid, replace(st, where="ugv", host=g.id), sites, g, ugvs, occ)
                    if ride is not None:
                        out.append(ride)
        elif st.where == "ugv":
            g = ugvs[st.host]  # type: ignore[index]
            ride = self._ride(uid, st, sites, g, ugvs, occ)
            if ride is not None:
                out.append(ride)
        return out

    def _ride(
        self,
        uid: str,
        st: _State,
        sites: Sequence[int],
        g: _Ugv,
        ugvs: dict[str, _Ugv],
        occ: dict[str, list[tuple[float, float]]],
    ) -> Launch | None:
        """Ride UGV g from st.t; take off as soon as the charge covers the sortie."""
        spec, _, epm, _ = self._uav(uid)
        r = self.rules
        c0 = max(st.t, st.charge_from)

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
        bps = [(st.t, g.pos(st.t), "dock", g.id)]
        return (t_last, bps, _State(found, p, e, "air"), g.id)

    def _arrive(
        self,
        uid: str,
        st: _State,
        ugvs: dict[str, _Ugv],
        occ: dict[str, list[tuple[float, float]]],
        charging: bool,
    ) -> list[_Haven]:
        spec, v, epm, reserve = self._uav(uid)
        floor = reserve - ENERGY_MARGIN * spec.capacity_j
        havens = self._depot_havens(st.p, st.t, v, epm, charging)
        for g in ugvs.values():
            options = [
                h
                for h in self._ugv_havens(g, st.p, st.t, v, epm, spec.power.hover_w())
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
        ugvs: dict[str, _Ugv],
        occ: dict[str, list[tuple[float, float]]],
    ) -> _UavOut:
        spec, v, epm, _ = self._uav(uid)
        r = self.rules
        s0 = self.problem.start.vehicle(uid)
        st = _initial_state(s0, self.depots, ugvs)
        sorties: list[list[int]] = [
            list(grp) for k, grp in itertools.groupby(route, key=lambda s: s == BREAK) if not k
        ]
        bps: list[tuple[float, XY, Mode, str | None, int | None]] = []
        docks: list[tuple[str, float, float]] = []
        gains: dict[str, float] = {}
        covered: set[int] = set()
        cuts = 0
        feasible = True
        first_mode: Mode = {"depot": "dock", "ugv": "dock", "air": "move"}.get(st.where, "landed")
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
                _put(bps, (t, p, mode, host, None))
            if ride is not None:
                docks.append((ride, lbps[0][0], air.t))
                gains[ride] = gains.get(ride, 0.0) + max(0.0, air.e + r.takeoff_energy_j - st.e)
            elif st.where == "depot":
                docks.append((st.host, st.t, air.t))  # type: ignore[arg-type]
            _put(bps, (air.t, air.p, "move", None, None))
            here, t, e = air.p, air.t, air.e
            for s in sites:
                q = self.site_xy[s]
                d = math.dist(here, q)
                covered |= self._leg_sites(here, q)
                t += d / v
                e -= d * epm
                _put(bps, (t, q, "move", None, s))
                here = q
            st = _State(t, here, e, "air")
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

                def score(h: _Haven, st: _State = st, nxt: list[int] = nxt) -> float:
                    sh = self._landed_state(st, h)
                    best = self._best_launch(uid, sh, nxt, ugvs, occ)
                    return best[0] if best is not None else math.inf

                h = min(havens, key=score)
            covered |= self._leg_sites(here, h.p)
            if h.wait_from > t + _T_TOL:
                _put(bps, (h.wait_from, h.p, "move", None, None))  # arrival at the wait point
            if h.t_land > h.wait_from + _T_TOL:
                wait_mode: Mode = "landed" if r.off_pad_landing else "hover"
                _put(bps, (h.wait_from, h.p, wait_mode, None, None))
            _put(bps, (h.t_land, h.p, "dock", h.id, None))
            st = self._landed_state(st, h)
            k += 1
        end_t = st.t + (r.landing_time_s if st.where != "air" else 0.0)
        if st.where in ("depot", "ugv"):
            docks.append((st.host, st.t, math.inf))  # type: ignore[arg-type]
            if st.where == "ugv":
                gains[st.host] = gains.get(st.host, 0.0) + spec.capacity_j - st.e  # type: ignore[index]
        if not sorties and st.where in ("air", "landed"):
            havens = self._arrive(uid, replace(st, where="air"), ugvs, occ, charging=False)
            if havens:
                h = min(havens, key=lambda h: (h.t_land, h.cost_j))
                if st.where == "landed":
                    _put(bps, (st.t, st.p, "move", None, None))
                _put(bps, (h.t_land, h.p, "dock", h.id, None))
                end_t = h.t_land + r.landing_time_s
                docks.append((h.id, h.t_land, math.inf))
            else:
                feasible = False
        if not bps:
            bps.append((0.0, st.p, "landed" if st.where == "landed" else "hover", None, None))
        return _UavOut(uid, bps, end_t, docks, gains, covered, cuts, feasible)

    def _landed_state(self, st: _State, h: _Haven) -> _State:
        return _State(
            h.t_land,
            h.p,
            st.e - h.cost_j,
            h.kind,
            h.id,
            charge_from=h.t_land + self.rules.landing_time_s,
        )

    def _best_launch(self, uid, st, sites, ugvs, occ):  # type: ignore[no-untyped-def]
        options = self._launches(uid, st, sites, ugvs, occ)
        return min(options, key=lambda o: o[0]) if options else None

    def _longest_prefix(self, uid, st, sites, ugvs, occ) -> int:  # type: ignore[no-untyped-def]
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
        occ: dict[str, list[tuple[float, float]]] = {}
        uavs: dict[str, _UavOut] = {}
        ugv_key = tuple(cand.routes[self.index[g]] for g in self.ugv_ids)
        for uid in self.uav_ids:
            route = cand.routes[self.index[uid]]
            key = (uid, route, ugv_key, tuple((h, tuple(v)) for h, v in sorted(occ.items())))
            out = self._uav_cache.get(key)
            if out is None:
                out = self.decode_uav(uid, route, ugvs, occ)
                if len(self._uav_cache) > 50000:
                    self._uav_cache.clear()
                self._uav_cache[key] = out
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

    # -- the plan file ---------------------------------------------------------------------------

    def to_plan(self, dec: Decoded) -> Plan:
        t_end = _ceil_ms(max(dec.mission_s, 1e-3)) + 0.05  # room for the rounding below
        vehicles: list[VehiclePlan] = []
        for v in self.problem.fleet.vehicles:
            if v.id not in self.index:
                continue
            start = self.problem.start.vehicle(v.id)
            if v.id in dec.ugvs:
                g = dec.ugvs[v.id]
                pts = [(t, p, "move", None, None) for t, p in zip(g.ts, g.ps, strict=True)]
                t_last, p_last, *_ = pts[-1]
                pts[-1] = (t_last, p_last, "wait", None, None)
                tl = _timeline(pts, t_end)
                vehicles.append(VehiclePlan(v.id, "ugv", start.energy_j, tl))
            else:
                u = dec.uavs[v.id]
                last = u.bps[-1]
                end_at = None
                if last[2] == "dock" and last[3] in dec.ugvs:
                    end_at = dec.ugvs[last[3]].pos(t_end)  # it rides its host to the end
                tl = _timeline(u.bps, t_end, end_at)
                vehicles.append(VehiclePlan(v.id, "uav", start.energy_j, tl))
        draft = Plan(
            scenario=self.world.scenario,
            origin_lat=self.world.origin_lat,
            origin_lon=self.world.origin_lon,
            task_sites=tuple(self.sites),
            vehicles=tuple(vehicles),
            mission_time_s=t_end,
            coverage_time_s=None,
        )
        sim = simulate(draft, self.problem.fleet, self.world)
        return replace(
            draft, coverage_time_s=sim.coverage_time_s, mission_time_s=sim.mission_time_s
        )


def _initial_state(s0: VehicleState, depots: dict, ugvs: dict[str, _Ugv]) -> _State:  # type: ignore[type-arg]
    p = (s0.x, s0.y)
    if s0.airborne:
        return _State(0.0, p, s0.energy_j, "air")
    if s0.host is not None and s0.host in ugvs:
        return _State(0.0, p, s0.energy_j, "ugv", s0.host)
    if s0.host is not None and s0.host in depots:
        return _State(0.0, p, s0.energy_j, "depot", s0.host)
    for d in depots.values():
        if math.dist(p, (d.x, d.y)) <= 30.0:
            return _State(0.0, p, s0.energy_j, "depot", d.id)
    return _State(0.0, p, s0.energy_j, "landed")


def _put(bps: list, bp: tuple) -> None:  # type: ignore[type-arg]
    """Append a breakpoint; one at the same instant replaces the previous one."""
    if bps and bp[0] <= bps[-1][0] + _T_TOL:
        t_prev = bps[-1][0]
        site = (
            bp[4]
            if len(bp) > 4 and bp[4] is not None
            else (bps[-1][4] if len(bps[-1]) > 4 else None)
        )
        bps[-1] = (max(t_prev, bp[0]), bp[1], bp[2], bp[3], site)
        return
    bps.append(bp if len(bp) == 5 else (*bp, None))


def _ceil_ms(t: float) -> float:
    return math.ceil(t * 1000.0 - 1e-6) / 1000.0


def _timeline(
    pts: Iterable[tuple[float, XY, Mode, str | None, int | None]],
    t_end: float,
    end_at: XY | None = None,
) -> tuple[Breakpoint, ...]:
    """Breakpoints rounded up to whole milliseconds (never faster than planned), closed at t_end."""
    out: list[Breakpoint] = []
    t_raw = 0.0
    for t, p, mode, host, _site in pts:
        tr = _ceil_ms(t)
        if out and out[-1].mode == "move":
            # every rounded move lasts at least as long as planned
            tr = max(tr, out[-1].t + _ceil_ms(t - t_raw))
        t_raw = t
        if out and tr <= out[-1].t:
            if mode != "move" or out[-1].mode == "move":
                out[-1] = replace(out[-1], x=p[0], y=p[1], mode=mode, host=host)
            continue
        if tr >= t_end:
            break
        out.append(Breakpoint(tr, p[0], p[1], mode, host=host))
    last = out[-1]
    if last.mode == "move":
        raise ValueError("a timeline cannot end moving")
    x, y = (last.x, last.y) if end_at is None else end_at
    out.append(Breakpoint(t_end, x, y, "end", host=last.host if last.mode == "dock" else None))
    return tuple(out)


def _project(c: XY, a: XY, b: XY) -> float:
    dx, dy = b[0] - a[0], b[1] - a[1]
    L2 = dx * dx + dy * dy
    if L2 <= 0.0:
        return 0.0
    return min(1.0, max(0.0, ((c[0] - a[0]) * dx + (c[1] - a[1]) * dy) / L2))


def _seg_dist(c: XY, a: XY, b: XY) -> float:
    s = _project(c, a, b)
    return math.dist(c, (a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])))


def _entry(c: XY, a: XY, b: XY, r: float) -> float:
    """The first s in [0, 1] with |a + s (b - a) - c| <= r (the segment is known to reach it)."""
    fx, fy = a[0] - c[0], a[1] - c[1]
    dx, dy = b[0] - a[0], b[1] - a[1]
    A, B, C = dx * dx + dy * dy, 2.0 * (fx * dx + fy * dy), fx * fx + fy * fy - r * r
    if C <= 0.0 or A == 0.0:
        return 0.0
    disc = max(0.0, B * B - 4.0 * A * C)
    return min(1.0, max(0.0, (-B - math.sqrt(disc)) / (2.0 * A)))
