"""One UAV's route decoded in continuous time, given the UGVs' tracks (the decoder's UAV half).

A UAV's route is cut into sorties by `BREAK`s. Each sortie is launched the
earliest way its energy allows (`planner.solvers.sortie.launch`), flown
straight from site to site at top speed, and ends at the haven from which the
next sortie launches first, or at the earliest haven after the last sortie
(`planner.solvers.sortie.havens`). A sortie that no launch can fly on one
battery is cut where it must be, so every route decodes.

Where UGVs cannot carry UAVs, a UAV that starts on a UGV with no sortie to fly still
leaves it before the UGV drives on: it charges there for the flight to the nearest
haven and flies to it.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

from planner.model.plan import Mode
from planner.model.problem import PlanningProblem
from planner.model.transition import VehicleState
from planner.model.world import World
from planner.solvers.sortie.havens import Havens
from planner.solvers.sortie.launch import Launcher
from planner.solvers.sortie.model import (
    BREAK,
    XY,
    Haven,
    Launch,
    Occupancy,
    UavBreakpoint,
    UavDecoded,
    UavState,
    UgvTrack,
)
from planner.solvers.sortie.planfile import put

__all__ = ["UavDecoder"]

_T_TOL = 1e-6


@dataclass
class _Decoding:
    """One route's decoding so far: breakpoints, docks (host, on, off), charge taken per
    host, sites covered, sorties cut."""

    bps: list[UavBreakpoint]
    docks: list[tuple[str, float, float]] = field(default_factory=list)
    gains: dict[str, float] = field(default_factory=dict)
    covered: set[int] = field(default_factory=set)
    cuts: int = 0


class UavDecoder:
    """Decodes UAV routes for one planning problem against given UGV tracks.

    `leg_sites(a, b)` gives the sites within the visit radius of the straight leg
    a -> b, `ugv_speed(g)` the speed UGV g drives at; with `parked_only` UAVs meet a
    UGV only where it has parked at the end of its route.
    """

    def __init__(
        self,
        problem: PlanningProblem,
        *,
        site_xy: Sequence[XY],
        leg_sites: Callable[[XY, XY], set[int]],
        ugv_speed: Callable[[str], float],
        parked_only: bool,
    ) -> None:
        self.problem = problem
        self.rules = problem.rules
        self.world = problem.world
        self.site_xy = site_xy
        self._leg_sites = leg_sites
        self.havens = Havens(problem, site_xy=site_xy, parked_only=parked_only)
        self.launcher = Launcher(problem, self.havens, ugv_speed=ugv_speed, parked_only=parked_only)

    def decode(
        self,
        uid: str,
        route: Sequence[int],
        ugvs: dict[str, UgvTrack],
        occ: Occupancy,
    ) -> UavDecoded:
        """UAV uid's route, sortie by sortie; the pads in `occ` are taken by other UAVs."""
        st = _initial_state(self.problem.start.vehicle(uid), self.world, ugvs)
        sorties: list[list[int]] = [
            list(grp) for k, grp in itertools.groupby(route, key=lambda s: s == BREAK) if not k
        ]
        run = _Decoding([_first_breakpoint(st)])
        feasible = True
        if not sorties and self._must_leave(st, ugvs):
            launch = self.launcher.best(uid, st, [], ugvs, occ)
            h = None
            if launch is not None:
                st = self._fly_sortie(uid, st, launch, [], run)
                h = self._next_haven(uid, st, None, ugvs, occ)
            if h is None:
                return UavDecoded(uid, run.bps, st.t, run.docks, run.gains, set(), 0, False)
            st = self._land(st, h, run)
        k = 0
        while k < len(sorties):
            sites = sorties[k]
            launch = self.launcher.best(uid, st, sites, ugvs, occ)
            if launch is None:
                # cut: the longest prefix some launch can fly
                n = self.launcher.longest_prefix(uid, st, sites, ugvs, occ)
                if n == 0:
                    feasible = False
                    break
                sorties[k : k + 1] = [sites[:n], sites[n:]]
                run.cuts += 1
                continue
            st = self._fly_sortie(uid, st, launch, sites, run)
            last = k == len(sorties) - 1
            h = self._next_haven(uid, st, None if last else sorties[k + 1], ugvs, occ)
            if h is None:
                feasible = False
                break
            st = self._land(st, h, run)
            k += 1
        end_t, ended = self._end(uid, st, not sorties, ugvs, occ, run)
        return UavDecoded(
            uid, run.bps, end_t, run.docks, run.gains, run.covered, run.cuts, feasible and ended
        )

    def _must_leave(self, st: UavState, ugvs: dict[str, UgvTrack]) -> bool:
        """A UAV on a UGV that drives on later, which it cannot carry (the rules)."""
        if self.rules.ugv_carries_uavs or st.where != "ugv":
            return False
        return st.t < ugvs[st.on_host()].moving_until

    def _fly_sortie(
        self, uid: str, st: UavState, launch: Launch, sites: Sequence[int], run: _Decoding
    ) -> UavState:
        """Launch from st as `launch` says, then fly the sites straight; the state at the last."""
        _, v, epm, _ = self.havens.params(uid)
        _, lbps, air, ride = launch
        for t, p, mode, host in lbps:
            put(run.bps, (t, p, mode, host, None))
        if ride is not None:
            on = next(b[0] for b in lbps if b[2] == "dock" and b[3] == ride)
            run.docks.append((ride, on, air.t))
            gain = max(0.0, air.e + self.rules.takeoff_energy_j - st.e)
            run.gains[ride] = run.gains.get(ride, 0.0) + gain
        elif st.where == "depot":
            run.docks.append((st.on_host(), st.t, air.t))
        put(run.bps, (air.t, air.p, "move", None, None))
        here, t, e = air.p, air.t, air.e
        for s in sites:
            q = self.site_xy[s]
            d = math.dist(here, q)
            run.covered |= self._leg_sites(here, q)
            t += d / v
            e -= d * epm
            put(run.bps, (t, q, "move", None, s))
            here = q
        return UavState(t, here, e, "air")

    def _next_haven(
        self,
        uid: str,
        st: UavState,
        nxt: list[int] | None,
        ugvs: dict[str, UgvTrack],
        occ: Occupancy,
    ) -> Haven | None:
        """Where to land after a sortie: the earliest haven after the last one, else the
        haven from which the next sortie `nxt` launches first; None if none has a pad."""
        havens = self.havens.arrive(uid, st, ugvs, occ, charging=nxt is not None)
        havens = [h for h in havens if self.havens.pad_free(occ, h.id, h.t_land, h.t_land + 1.0)]
        if not havens:
            return None
        if nxt is None:
            return min(havens, key=lambda h: (h.t_land, h.cost_j))

        def score(h: Haven, st: UavState = st, nxt: list[int] = nxt) -> float:
            sh = self.havens.landed_state(st, h)
            best = self.launcher.best(uid, sh, nxt, ugvs, occ)
            return best[0] if best is not None else math.inf

        return min(havens, key=score)

    def _land(self, st: UavState, h: Haven, run: _Decoding) -> UavState:
        """Fly from st to haven h, wait there if it says so, and land."""
        run.covered |= self._leg_sites(st.p, h.p)
        if h.wait_from > st.t + _T_TOL:
            put(run.bps, (h.wait_from, h.p, "move", None, None))  # arrival at the wait point
        if h.t_land > h.wait_from + _T_TOL:
            wait_mode: Mode = "landed" if self.rules.off_pad_landing else "hover"
            put(run.bps, (h.wait_from, h.p, wait_mode, None, None))
        put(run.bps, (h.t_land, h.p, "dock", h.id, None))
        return self.havens.landed_state(st, h)

    def _end(
        self,
        uid: str,
        st: UavState,
        no_sorties: bool,
        ugvs: dict[str, UgvTrack],
        occ: Occupancy,
        run: _Decoding,
    ) -> tuple[float, bool]:
        """The UAV's end time after its last sortie (or without any), and whether it lands."""
        spec = self.havens.params(uid)[0]
        r = self.rules
        end_t = st.t + (r.landing_time_s if st.where != "air" else 0.0)
        if st.where in ("depot", "ugv"):
            end_host = st.on_host()
            run.docks.append((end_host, st.t, math.inf))
            if st.where == "ugv":
                run.gains[end_host] = run.gains.get(end_host, 0.0) + spec.capacity_j - st.e
        if no_sorties and st.where in ("air", "landed"):
            havens = self.havens.arrive(uid, replace(st, where="air"), ugvs, occ, charging=False)
            if not havens:
                return end_t, False
            h = min(havens, key=lambda h: (h.t_land, h.cost_j))
            if st.where == "landed":
                put(run.bps, (st.t, st.p, "move", None, None))
            put(run.bps, (h.t_land, h.p, "dock", h.id, None))
            end_t = h.t_land + r.landing_time_s
            run.docks.append((h.id, h.t_land, math.inf))
        return end_t, True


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


def _first_breakpoint(st: UavState) -> UavBreakpoint:
    """The breakpoint at t = 0: docked on a depot or UGV, flying, or landed."""
    first_modes: dict[str, Mode] = {"depot": "dock", "ugv": "dock", "air": "move"}
    first_mode = first_modes.get(st.where, "landed")
    return (0.0, st.p, first_mode, st.host if first_mode == "dock" else None, None)
