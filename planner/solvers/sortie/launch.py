"""The ways a UAV can launch a sortie, the earliest first, for the sortie decoder.

From the air it flies on if its energy covers the sortie; from a depot pad or
the ground it takes off (after charging, where the depot charges, as long as
the sortie needs); standing next to a UGV it may hop onto it; on a UGV it rides
along while it charges and takes off wherever the UGV has carried it as soon as
the charge covers the sortie. A `Launch` is (time at the sortie's last site,
breakpoints before the take-off, the state in the air, the UGV ridden or None).

Where UGVs cannot carry UAVs (`rules.ugv_carries_uavs: false`), a UAV on a UGV that has
yet to drive on charges and takes off where the UGV stands, and the decoder holds the UGV
there until it has (`Decoder`); on a UGV parked for good it charges as on a depot.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from planner.model.plan import Mode
from planner.model.problem import PlanningProblem
from planner.solvers.sortie.havens import Havens
from planner.solvers.sortie.model import GroundBreakpoint, Launch, Occupancy, UavState, UgvTrack

__all__ = ["HOP_S", "Launcher"]

HOP_S = 20.0  # a hop from a pad onto a UGV standing next to it: take off, land
_GROUND_PAD_S = 0.01  # a ground stay is never shorter than its landing and take-off


class Launcher:
    """Launches of UAV sorties for one planning problem, priced by its `Havens`.

    `ugv_speed(g)` is the speed UGV g drives at; with `parked_only` a UAV lands on a UGV
    only once it has parked.
    """

    def __init__(
        self,
        problem: PlanningProblem,
        havens: Havens,
        *,
        ugv_speed: Callable[[str], float],
        parked_only: bool,
    ) -> None:
        self.rules = problem.rules
        self.havens = havens
        self.ugv_speed = ugv_speed
        self.parked_only = parked_only
        self.dock_radius = problem.world.dock_radius_m
        self.depots = {d.id: d for d in problem.world.depots}

    def best(
        self,
        uid: str,
        st: UavState,
        sites: Sequence[int],
        ugvs: dict[str, UgvTrack],
        occ: Occupancy,
    ) -> Launch | None:
        options = self._launches(uid, st, sites, ugvs, occ)
        return min(options, key=lambda o: o[0]) if options else None

    def longest_prefix(
        self,
        uid: str,
        st: UavState,
        sites: Sequence[int],
        ugvs: dict[str, UgvTrack],
        occ: Occupancy,
    ) -> int:
        lo, hi = 0, len(sites)  # lo feasible (0 trivially), hi infeasible
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if self.best(uid, st, sites[:mid], ugvs, occ) is not None:
                lo = mid
            else:
                hi = mid
        return lo

    def _launches(
        self,
        uid: str,
        st: UavState,
        sites: Sequence[int],
        ugvs: dict[str, UgvTrack],
        occ: Occupancy,
    ) -> list[Launch]:
        """Feasible ways to start a sortie."""
        spec = self.havens.params(uid)[0]
        r = self.rules
        out: list[Launch] = []
        if st.where == "air":
            need, t_last, _ = self.havens.sortie_need(uid, sites, st.p, st.t, ugvs)
            if st.e >= need:
                out.append((t_last, [], st, None))
            return out
        ground_mode: Mode = (
            "dock" if st.where in ("depot", "ugv") else ("landed" if r.off_pad_landing else "hover")
        )
        if st.where in ("depot", "landed"):
            charges = st.where == "depot" and self.depots[st.on_host()].charges_uavs
            t_off = max(st.t, st.charge_from) + r.takeoff_time_s + _GROUND_PAD_S
            need, _, _ = self.havens.sortie_need(uid, sites, st.p, t_off, ugvs)
            need += r.takeoff_energy_j
            e = st.e
            if need > e and charges:
                dt = spec.time_to_charge(e, need)
                if math.isfinite(dt):
                    t_off = max(t_off, st.charge_from + dt + r.takeoff_time_s)
                    e = spec.charged(e, t_off - r.takeoff_time_s - st.charge_from)
            if e >= need:
                _, t_last, _ = self.havens.sortie_need(uid, sites, st.p, t_off, ugvs)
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
        occ: Occupancy,
    ) -> Launch | None:
        """Board UGV g standing next to the UAV, then ride it (see `_ride`).

        Boarding is a short hop, as a ground station flies it (the UAV sits on a
        depot pad or the ground, not on the UGV): take off, land on the UGV where
        it is `HOP_S` later, paying take-off, flight and landing.
        """
        if math.dist(g.pos(st.t), st.p) > self.dock_radius:
            return None
        spec, v, _, reserve = self.havens.params(uid)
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
        occ: Occupancy,
    ) -> Launch | None:
        """Ride UGV g from st.t; take off as soon as the charge covers the sortie."""
        if not self.rules.ugv_carries_uavs and st.t < g.moving_until:
            return self._take_off_parked(uid, st, sites, g, ugvs, occ)
        spec, _, epm, _ = self.havens.params(uid)
        r = self.rules
        c0 = max(st.t, st.charge_from)
        if not self._charges_moving(g.id):
            c0 = max(c0, g.moving_until)  # it charges once the UGV has parked

        def margin(tau: float) -> tuple[float, float]:
            e = spec.charged(st.e, max(0.0, tau - r.takeoff_time_s - c0)) - r.takeoff_energy_j
            need, _, _ = self.havens.sortie_need(uid, sites, g.pos(tau), tau, ugvs)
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
        if not self.havens.pad_free(occ, g.id, st.t, found):
            return None
        _, e = margin(found)
        p = g.pos(found)
        _, t_last, _ = self.havens.sortie_need(uid, sites, p, found, ugvs)
        bps: list[GroundBreakpoint] = [(st.t, g.pos(st.t), "dock", g.id)]
        return (t_last, bps, UavState(found, p, e, "air"), g.id)

    def _take_off_parked(
        self,
        uid: str,
        st: UavState,
        sites: Sequence[int],
        g: UgvTrack,
        ugvs: dict[str, UgvTrack],
        occ: Occupancy,
    ) -> Launch | None:
        """Charge on UGV g where it stands, as long as the sortie needs, and take off there.

        UGV g cannot carry the UAV: it stays parked until the take-off, which the decoder
        makes it do (the track's hold); it charges the UAV meanwhile (it stands still).
        """
        spec = self.havens.params(uid)[0]
        r = self.rules
        p = g.pos(st.t)
        c0 = max(st.t, st.charge_from)
        t_off = c0 + r.takeoff_time_s + _GROUND_PAD_S
        need = self.havens.sortie_need(uid, sites, p, t_off, ugvs)[0] + r.takeoff_energy_j
        e = st.e
        if need > e:
            dt = spec.time_to_charge(e, need)
            if not math.isfinite(dt):
                return None
            t_off = max(t_off, c0 + dt + r.takeoff_time_s)
            e = spec.charged(e, t_off - r.takeoff_time_s - c0)
        if e < need or not self.havens.pad_free(occ, g.id, st.t, t_off):
            return None
        _, t_last, _ = self.havens.sortie_need(uid, sites, p, t_off, ugvs)
        bps: list[GroundBreakpoint] = [(st.t, p, "dock", g.id)]
        return (t_last, bps, UavState(t_off, p, e - r.takeoff_energy_j, "air"), g.id)

    def _charges_moving(self, gid: str) -> bool:
        """Whether a UAV aboard UGV gid charges while it drives (Eq. 22 under the rules)."""
        limit = self.rules.ugv_max_speed_charging_mps
        return limit is None or self.ugv_speed(gid) <= limit
