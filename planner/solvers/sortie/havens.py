"""What a UAV's sortie needs and where it can land after it, for the sortie decoder.

A UAV flies at its top speed less a margin (its energy per metre falls with
speed up to the limit), keeps its reserve plus a margin, and lands at a haven:
a depot pad, or a meeting with a UGV (intercepting it, or waiting for it ahead
of it). `sortie_need` prices a sortie with the cheapest haven after it, an
estimate cached per time bucket; `arrive` lists the havens worth trying with
their exact costs; `pad_free` says whether a host has a pad free over a time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from planner.model.problem import PlanningProblem
from planner.solvers.sortie.meet import ugv_havens, ugv_min_cost
from planner.solvers.sortie.model import (
    ENERGY_MARGIN,
    SPEED_MARGIN_MPS,
    XY,
    Haven,
    Occupancy,
    UavState,
    UgvTrack,
)
from vehicle_models.specs import UavSpec

__all__ = ["Havens"]

_HAVEN_BUCKET_S = 5.0

# The cache key of a sortie's haven estimate (UAV, last site or point, time bucket, UGV tracks).
_HavenKey = tuple[str, int | XY, int, *tuple[int, ...]]


class Havens:
    """UAV flight parameters, sortie energies, havens and pads for one planning problem.

    With `parked_only` UAVs meet a UGV only where it has parked at the end of its route.
    """

    def __init__(
        self, problem: PlanningProblem, *, site_xy: Sequence[XY], parked_only: bool
    ) -> None:
        self.problem = problem
        self.rules = problem.rules
        self.site_xy = site_xy
        self.parked_only = parked_only
        self.pads: dict[str, int | None] = {g.id: g.spec.pads for g in problem.ugvs}
        self.depots = {d.id: d for d in problem.world.depots}
        self._depot_xy = [(d.x, d.y) for d in problem.world.depots]
        for d in problem.world.depots:
            self.pads[d.id] = d.uav_pads
        self._uav_params: dict[str, tuple[UavSpec, float, float, float]] = {}
        self._haven_cache: dict[_HavenKey, float] = {}

    def params(self, uid: str) -> tuple[UavSpec, float, float, float]:
        """(spec, cruise speed, energy per metre at it, reserve with margin) of a UAV."""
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

    def sortie_need(
        self, uid: str, sites: Sequence[int], p: XY, t: float, ugvs: dict[str, UgvTrack]
    ) -> tuple[float, float, XY]:
        """Energy to fly `sites` from p (airborne at t) and reach the cheapest haven."""
        spec, v, epm, reserve = self.params(uid)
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
        # ends is chosen by `arrive`, which checks the exact energy.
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

    def arrive(
        self,
        uid: str,
        st: UavState,
        ugvs: dict[str, UgvTrack],
        occ: Occupancy,
        charging: bool,
    ) -> list[Haven]:
        spec, v, epm, reserve = self.params(uid)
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

    def landed_state(self, st: UavState, h: Haven) -> UavState:
        return UavState(
            h.t_land,
            h.p,
            st.e - h.cost_j,
            h.kind,
            h.id,
            charge_from=h.t_land + self.rules.landing_time_s,
        )

    def pad_free(self, occ: Occupancy, host: str, t0: float, t1: float) -> bool:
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
