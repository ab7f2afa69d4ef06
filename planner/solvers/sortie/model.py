"""Candidates (routes) and what decoding makes of them, plus the geometry they share."""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass, field

from planner.model.errors import InfeasibleError
from planner.model.plan import Mode

__all__ = [
    "BREAK",
    "Decoded",
    "GroundBreakpoint",
    "Haven",
    "Launch",
    "Routes",
    "UavBreakpoint",
    "UavDecoded",
    "UavState",
    "UgvTrack",
]

XY = tuple[float, float]
UavBreakpoint = tuple[float, XY, Mode, str | None, int | None]
"""A decoded UAV breakpoint: t, p, mode, host, site."""
GroundBreakpoint = tuple[float, XY, Mode, str | None]
"""A breakpoint before a sortie's launch: t, p, mode, host."""
Occupancy = dict[str, list[tuple[float, float]]]
"""The pads taken: host -> (start, end) of every dock on it."""
BREAK = -1  # in a UAV's route: recharge between the sites before and after
SPEED_MARGIN_MPS = 0.02  # plan times are rounded to 1 ms
ENERGY_MARGIN = 0.002  # of a UAV's capacity, kept back from every sortie
UGV_SPEED_MARGIN_MPS = 0.01
TIE_WEIGHT = 0.01  # of the sum of finish times, in the search cost


@dataclass(frozen=True)
class Routes:
    """One candidate: every vehicle's ordered task-site indices (UAVs with BREAKs)."""

    routes: tuple[tuple[int, ...], ...]  # in the decoder's vehicle order

    def with_route(self, i: int, route: Sequence[int]) -> Routes:
        r = list(self.routes)
        r[i] = tuple(route)
        return Routes(tuple(r))


@dataclass
class UgvTrack:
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
class UavState:
    t: float
    p: XY
    e: float
    where: str  # "air", "landed", "depot", "ugv"
    host: str | None = None
    charge_from: float = 0.0  # when charging may start (after a landing window)

    def on_host(self) -> str:
        """The depot or UGV that a UAV on a depot or aboard a UGV stands on."""
        if self.host is None:
            raise InfeasibleError(f"a UAV on a {self.where} at t = {self.t:.1f} s has no host")
        return self.host


@dataclass
class UavDecoded:
    id: str
    bps: list[UavBreakpoint]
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
    ugvs: dict[str, UgvTrack] = field(repr=False)
    uavs: dict[str, UavDecoded] = field(repr=False)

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


Launch = tuple[float, list[GroundBreakpoint], UavState, str | None]
"""(time of the sortie's last site, ground breakpoints before it, airborne state, ride host)."""


@dataclass(frozen=True)
class Haven:
    kind: str  # "depot" or "ugv"
    id: str
    t_land: float  # the instant the dock starts
    p: XY
    wait_from: float  # arrival at p (waits until t_land)
    cost_j: float  # flight + wait + landing energy
