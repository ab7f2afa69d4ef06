"""Where a UAV stands (a depot pad, a UGV's pad, the ground off-pad, or in the air).

This is the status flag f of Table I, decided from telemetry: EXTENDED_SYS_STATE's
landed state (or the relative altitude) says whether a vehicle flies, and the
nearest host within the dock radius says which pad it stands on.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

from gcs_bridge.mavlink import LandedState, Telemetry
from planner.model.problem import PlanningModel

__all__ = ["MOVING_MPS", "ModeHint", "Placement", "is_airborne", "mode_hint", "place_of"]

AIRBORNE_ALT_M = 1.0  # relative altitude above which a UAV without EXTENDED_SYS_STATE flies
MOVING_MPS = 0.3  # ground speed under which a vehicle counts as standing still
TIE_M = 1.0  # hosts whose distances differ by less are a tie (landed-on pad, then depot)

# What a vehicle does between two samples of the executed record (a plan mode but `end`).
ModeHint = Literal["move", "hover", "landed", "wait", "dock"]


def is_airborne(tel: Telemetry) -> bool:
    """EXTENDED_SYS_STATE's landed state; relative altitude when the vehicle does not send it."""
    if tel.landed_state in (LandedState.IN_AIR, LandedState.TAKEOFF, LandedState.LANDING):
        return True
    if tel.landed_state is LandedState.ON_GROUND:
        return False
    return (tel.relative_alt or 0.0) > AIRBORNE_ALT_M


@dataclass(frozen=True, slots=True)
class Placement:
    """Where a UAV is: in the air, on a depot pad or a UGV (`host`), or on the ground off-pad."""

    airborne: bool
    host: str | None
    host_kind: str | None  # "depot", "ugv" or None


def place_of(
    model: PlanningModel,
    tel: Telemetry,
    latest: Mapping[str, Telemetry],
    *,
    prefer: str | None = None,
) -> Placement:
    """A UAV's placement from its telemetry and the UGVs' positions, by proximity.

    On the ground its host is what the mock's world (and a deck) seats it on: the
    nearest depot (charging or not: `World.depot_at`) or UGV within the dock radius, and
    no UGV that drives faster than the rules' docking speed limit. Hosts within `TIE_M`
    of the nearest are a tie (telemetry rounds positions to 1 cm, GPS is noisier):
    `prefer` (the pad the bridge landed it on) wins a tie, then a depot, so a UAV
    standing on a depot where a UGV also stands is on the depot's pad, as the mock seats
    it at the start. Only meaningful at a touchdown or at the start: a UAV on the ground
    does not change host when a UGV drives past (`FleetTelemetry` keeps the host decided
    at touchdown).
    """
    if is_airborne(tel) or tel.x is None or tel.y is None:
        return Placement(True, None, None)
    world, limit = model.world, model.rules.ugv_max_speed_docking_mps
    here = (tel.x, tel.y)
    near: list[tuple[float, int, str, str]] = []  # (distance, depot first on a tie, id, kind)
    depot = world.depot_at(*here)
    if depot is not None:
        near.append((math.dist(here, (depot.x, depot.y)), 0, depot.id, "depot"))
    for ugv in model.ugvs:
        u = latest.get(ugv.id)
        if u is None or u.x is None or u.y is None:
            continue
        if limit is not None and (u.ground_speed_mps or 0.0) > limit:
            continue
        dist = math.dist(here, (u.x, u.y))
        if dist <= world.dock_radius_m:
            near.append((dist, 1, ugv.id, "ugv"))
    if not near:
        return Placement(False, None, None)
    nearest = min(near)[0]
    tied = [c for c in near if c[0] <= nearest + TIE_M]
    _, _, host, kind = min(tied, key=lambda c: (c[2] != prefer, c[1], c[0]))
    return Placement(False, host, kind)


def mode_hint(vtype: str, tel: Telemetry, place: Placement | None) -> tuple[ModeHint, str | None]:
    """The executed record's segment kind for a sample: (mode hint, host)."""
    moving = (tel.ground_speed_mps or 0.0) > MOVING_MPS
    if vtype == "ugv":
        return ("move" if moving else "wait", None)
    if place is None or place.airborne:
        return ("move" if moving else "hover", None)
    if place.host is not None:
        return ("dock", place.host)
    return ("landed", None)
