"""What the bridge uploads: mission items, UAV legs, UGV holds, and their digests.

Items are plain frozen dataclasses holding MAVLink common's numeric ids; the
MAVLink layer turns them into MISSION_ITEM_INT. This module is where the
pymavlink-free layers (missions, execution) take those ids from, so that plain
data stays plain; a test checks each against pymavlink's generated dialect.
A leg's `items` never contain the home item: an ArduPilot uploader prepends it
as seq 0 (see `gcs_bridge.missions.wpl`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import astuple, dataclass
from typing import Any, Literal

__all__ = [
    "MAV_CMD_DO_CHANGE_SPEED",
    "MAV_CMD_DO_SET_MISSION_CURRENT",
    "MAV_CMD_NAV_DELAY",
    "MAV_CMD_NAV_LAND",
    "MAV_CMD_NAV_LOITER_TIME",
    "MAV_CMD_NAV_LOITER_UNLIM",
    "MAV_CMD_NAV_RETURN_TO_LAUNCH",
    "MAV_CMD_NAV_TAKEOFF",
    "MAV_CMD_NAV_WAYPOINT",
    "MAV_FRAME_GLOBAL",
    "MAV_FRAME_GLOBAL_RELATIVE_ALT",
    "MAV_FRAME_MISSION",
    "Hold",
    "Leg",
    "MissionItem",
    "Rendezvous",
    "VehicleMissions",
    "mission_digest",
    "missions_changed",
    "round_param",
]

# MAVLink common.xml MAV_CMD and MAV_FRAME ids.
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_UNLIM = 17
MAV_CMD_NAV_LOITER_TIME = 19
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_NAV_DELAY = 93
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_SET_MISSION_CURRENT = 224
MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3


def round_param(v: float) -> float:
    """A parameter or plan time as items and records carry it: to 1e-3, so re-deriving the
    missions of an unchanged plan gives equal items."""
    return round(float(v), 3)


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One MISSION_ITEM_INT's content (seq, target and mission type are the uploader's)."""

    command: int
    frame: int
    p1: float
    p2: float
    p3: float
    p4: float
    lat: float
    lon: float
    alt: float
    autocontinue: bool = True

    def to_json(self) -> dict[str, Any]:
        return {
            "command": self.command,
            "frame": self.frame,
            "params": [self.p1, self.p2, self.p3, self.p4],
            "lat": self.lat,
            "lon": self.lon,
            "alt": self.alt,
            "autocontinue": self.autocontinue,
        }


@dataclass(frozen=True, slots=True)
class Rendezvous:
    """Where and when (plan time) a UAV lands on or takes off from a parked UGV."""

    ugv: str
    x: float
    y: float
    lat: float
    lon: float
    t_s: float

    def to_json(self) -> dict[str, Any]:
        return {
            "ugv": self.ugv,
            "x": round_param(self.x),
            "y": round_param(self.y),
            "lat": self.lat,
            "lon": self.lon,
            "t_s": round_param(self.t_s),
        }


@dataclass(frozen=True, slots=True)
class Leg:
    """One UAV mission from a take-off to a landing (or a UGV's whole mission).

    A leg landing on a depot or off-pad ends with NAV_LAND. A leg landing on a
    UGV ends with NAV_WAYPOINT over the rendezvous and NAV_LOITER_UNLIM: the
    UAV hovers there until the bridge sees the UGV parked at `rendezvous`, and
    the bridge then commands the landing; a UAV that arrives early simply
    hovers longer. `takeoff` is set when the leg takes off from a UGV, which
    must be parked there too. `airborne` legs (cut by `from_t`) have no take-off.
    """

    index: int
    depart_after_s: float
    depart_energy_j: float
    items: tuple[MissionItem, ...]
    lands_on: str | None
    rendezvous: Rendezvous | None
    takes_off_from: str | None = None
    takeoff: Rendezvous | None = None
    arrive_s: float | None = None
    airborne: bool = False

    def to_json(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "depart_after_s": round_param(self.depart_after_s),
            "depart_energy_j": round_param(self.depart_energy_j),
            "arrive_s": None if self.arrive_s is None else round_param(self.arrive_s),
            "takes_off_from": self.takes_off_from,
            "lands_on": self.lands_on,
            "takeoff": None if self.takeoff is None else self.takeoff.to_json(),
            "rendezvous": None if self.rendezvous is None else self.rendezvous.to_json(),
            "airborne": self.airborne,
            "digest": mission_digest(self.items),
            "items": [i.to_json() for i in self.items],
        }


@dataclass(frozen=True, slots=True)
class Hold:
    """A NAV_LOITER_UNLIM in a UGV mission: parked for UAV landings / take-offs.

    `seq` indexes `items` of the UGV's leg. The bridge advances past it (to
    `seq + 1`) once every UAV in `landing` has landed and every UAV in
    `departing` has taken off, and not before `release_after_s` (plan time).
    """

    seq: int
    x: float
    y: float
    t_s: float
    release_after_s: float
    landing: tuple[str, ...]
    departing: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        return {
            "seq": self.seq,
            "x": round_param(self.x),
            "y": round_param(self.y),
            "t_s": round_param(self.t_s),
            "release_after_s": round_param(self.release_after_s),
            "landing": list(self.landing),
            "departing": list(self.departing),
        }


@dataclass(frozen=True, slots=True)
class VehicleMissions:
    """A vehicle's missions in order: a UAV's legs, or a UGV's single mission and holds."""

    vehicle_id: str
    type: Literal["uav", "ugv"]
    legs: tuple[Leg, ...]
    holds: tuple[Hold, ...] = ()

    def __iter__(self) -> Iterator[Leg]:
        return iter(self.legs)

    def __len__(self) -> int:
        return len(self.legs)

    def __getitem__(self, index: int) -> Leg:
        return self.legs[index]

    def item_tuples(self) -> tuple[tuple[MissionItem, ...], ...]:
        return tuple(leg.items for leg in self.legs)

    def to_json(self) -> dict[str, Any]:
        return {
            "vehicle": self.vehicle_id,
            "type": self.type,
            "legs": [leg.to_json() for leg in self.legs],
            "holds": [h.to_json() for h in self.holds],
        }


def mission_digest(items: Sequence[MissionItem]) -> str:
    """A stable hash of a mission's items (same items, same digest, in any process)."""
    rows = [
        [int(i.command), int(i.frame), *(float(v) for v in astuple(i)[2:9]), bool(i.autocontinue)]
        for i in items
    ]  # normalised, so items that compare equal (0 == 0.0) hash equal
    text = json.dumps(rows, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def missions_changed(
    old: Mapping[str, VehicleMissions], new: Mapping[str, VehicleMissions]
) -> set[str]:
    """The vehicles whose mission items differ (or that appear in only one of the two)."""
    ids = set(old) | set(new)
    return {
        vid
        for vid in ids
        if vid not in old or vid not in new or old[vid].item_tuples() != new[vid].item_tuples()
    }
