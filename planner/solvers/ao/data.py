"""AO's plain data: one UAV's problem (`AoTask`) and its answer (`AoRoute`).

Z3 objects do not pickle, so the worker processes get these and build their
own model (`planner.solvers.ao.model`); the encoding is described in `planner.solvers.ao`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from planner.model.errors import PlanningError

__all__ = ["AoNeedsIncumbent", "AoRoute", "AoTask", "Arc", "Node", "Visit"]

XY = tuple[float, float]
INF = math.inf
SPEED_MARGIN_MPS = 0.02  # plan files round times to 1 ms; 16 m/s * 1 ms would exceed 1 cm
ENERGY_MARGIN_J = 50.0  # and the rounding moves energies by a fraction of a joule per segment
COVER_MARGIN_M = 1.0
PARKED_M = 1e-3  # a UGV that travels no farther over a span stands still (rides chain spans)


class AoNeedsIncumbent(PlanningError):
    """AO improves a plan; it cannot start from nothing."""


@dataclass(frozen=True, slots=True)
class Node:
    kind: str  # "start" | "site" | "depot" | "rdv"
    x: float
    y: float
    host: str | None = None  # depot id or UGV id
    gamma: float = 0.0  # rdv: the UGV's timestamp gamma^g_q
    charges: bool = False
    final_ok: bool = False  # the route may end here (every pad not already taken)
    can_land: bool = True  # rdv: landing on the UGV at gamma is allowed (speed, single pad)
    can_takeoff: bool = True
    windows: tuple[tuple[float, float], ...] = ()  # depot: other UAVs' landing/take-off windows
    full: tuple[tuple[float, float], ...] = ()  # depot: intervals when others take every pad


@dataclass(frozen=True, slots=True)
class Arc:
    i: int
    j: int
    ride: bool
    length_m: float = 0.0
    charge_s: float = 0.0  # ride: seconds the UAV surely charges
    span_s: float = 0.0  # ride: gamma_j - gamma_i
    covers: tuple[str, ...] = ()  # flight: sites within the visit radius of the leg


@dataclass(frozen=True)
class AoTask:
    """One UAV's AO problem, as plain data."""

    uav: str
    nodes: tuple[Node, ...]
    arcs: tuple[Arc, ...]
    speeds: tuple[tuple[float, float], ...]  # (v m/s, Pe_a(v) / v J per metre)
    hover_w: float
    energy0_j: float
    reserve_j: float
    knee_j: float
    charge_w: float
    landing: tuple[float, float]  # (s, J)
    takeoff: tuple[float, float]
    off_pad: bool
    start_mode: str  # "depot" | "ground" | "air" | "ugv"
    depot_step_s: float | None
    required: tuple[str, ...]
    optional: tuple[tuple[str, float], ...]  # (site, c_s: when the fixed vehicles cover it)
    start_covers: tuple[str, ...]
    floor_s: float  # the other UAVs' finish: the bound cannot go below
    ceiling_s: float  # the incumbent's mission time
    allowance: tuple[tuple[str, float], ...]  # UGV -> most this UAV may draw (J, P * span)
    route: tuple[tuple[int, bool], ...] | None  # the incumbent: (node, arrived by ride)
    finish_s: float  # the incumbent's finish for this UAV


@dataclass(frozen=True, slots=True)
class Visit:
    node: int
    ride_in: bool
    arrive_s: float
    stay_s: float
    leave_s: float
    energy_j: float
    ground: bool
    prelanded: bool
    splits: tuple[tuple[float, float], ...]  # the leg out: (speed, metres)


@dataclass(frozen=True)
class AoRoute:
    uav: str
    visits: tuple[Visit, ...]
    finish_s: float
    bound_s: float
    checks: tuple[tuple[str, float, str, float], ...] = ()  # (phase, bound, result, s)
