"""A plan's timelines as segments, and a UAV's ground stays with their landing / take-off windows.

Plan-format "Timeline semantics": breakpoint i's mode holds until breakpoint i + 1, so a
timeline is a sequence of straight constant-speed `Segment`s. A UAV's ground segments in one
place form a stay whose first seconds are a landing and whose last are a take-off
(`GroundPhase`, the ground rules). `planner.continuous.implementation` integrates energies
over them.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

from planner.model.geometry import circle_entry
from planner.model.plan import Mode, VehiclePlan
from vehicle_models.specs import GroundRules

__all__ = [
    "AIRBORNE_MODES",
    "GROUND_MODES",
    "GroundPhase",
    "Segment",
    "first_within",
    "ground_phases",
    "segments_of",
]

XY = tuple[float, float]
AIRBORNE_MODES = frozenset({"move", "hover"})
GROUND_MODES = frozenset({"dock", "landed"})


@dataclass(frozen=True, slots=True)
class Segment:
    """One breakpoint's segment: from (t0, p0) to (t1, p1) in `mode`."""

    vehicle: str
    index: int
    mode: Mode
    t0: float
    t1: float
    p0: XY
    p1: XY
    host: str | None = None

    @property
    def duration(self) -> float:
        return self.t1 - self.t0

    @property
    def distance(self) -> float:
        return math.dist(self.p0, self.p1)

    @property
    def speed(self) -> float:
        """Plan-format "move": constant speed v = distance / dt (0 for the stationary modes)."""
        return self.distance / self.duration if self.mode == "move" else 0.0

    def point_at(self, t: float) -> XY:
        s = min(1.0, max(0.0, (t - self.t0) / self.duration))
        (x0, y0), (x1, y1) = self.p0, self.p1
        return (x0 + s * (x1 - x0), y0 + s * (y1 - y0))


@dataclass(frozen=True, slots=True)
class GroundPhase:
    """A UAV ground segment (dock / landed) with its landing and take-off windows.

    Ground rules: a stay on the ground entered from the air starts with a landing
    of `landing_time_s`, one followed by flight ends with a take-off of
    `takeoff_time_s`; neither window charges. A stay is the run of consecutive
    ground segments in one place (one host, or one spot off-pad): a plan may cut
    it with breakpoints (a UGV's, a step's), and the windows belong to the whole
    run, clipped to it. `landing` is set on the run's first segment, `takeoff` on
    its last, `required_s` on its first (with `run`, the run's span).
    """

    segment: Segment
    landing: tuple[float, float] | None
    takeoff: tuple[float, float] | None
    required_s: float
    run: tuple[float, float]
    charge_span: tuple[float, float]  # the run's time between its windows

    @property
    def charge_window(self) -> tuple[float, float]:
        lo = max(self.segment.t0, self.charge_span[0])
        hi = min(self.segment.t1, self.charge_span[1])
        return (lo, max(lo, hi))

    @property
    def windows(self) -> tuple[tuple[float, float], ...]:
        return tuple(w for w in (self.landing, self.takeoff) if w is not None)


def _same_stay(a: Segment, b: Segment) -> bool:
    """Two consecutive ground segments of one stay: same mode and host, no move between."""
    return (
        b.mode in GROUND_MODES
        and a.mode == b.mode
        and a.host == b.host
        and (a.mode == "dock" or math.dist(a.p1, b.p0) < 1e-6)
    )


def ground_phases(segs: tuple[Segment, ...], rules: GroundRules) -> tuple[GroundPhase, ...]:
    """A UAV's ground phases: each ground segment with its stay's landing and take-off windows."""
    out = []
    i = 0
    while i < len(segs):
        if segs[i].mode not in GROUND_MODES:
            i += 1
            continue
        j = i  # the run of ground segments in one place: segs[i..j]
        while j + 1 < len(segs) and _same_stay(segs[j], segs[j + 1]):
            j += 1
        t0, t1 = segs[i].t0, segs[j].t1
        lands = i > 0 and segs[i - 1].mode in AIRBORNE_MODES
        takes_off = j + 1 < len(segs) and segs[j + 1].mode in AIRBORNE_MODES
        landing = (t0, min(t1, t0 + rules.landing_time_s)) if lands else None
        takeoff = (max(t0, t1 - rules.takeoff_time_s), t1) if takes_off else None
        required = rules.landing_time_s * lands + rules.takeoff_time_s * takes_off
        span = (landing[1] if landing else t0, takeoff[0] if takeoff else t1)
        for k in range(i, j + 1):
            out.append(
                GroundPhase(
                    segs[k],
                    landing if k == i else None,
                    takeoff if k == j else None,
                    required if k == i else 0.0,
                    (t0, t1),
                    span,
                )
            )
        i = j + 1
    return tuple(out)


def first_within(seg: Segment, c: XY, radius: float) -> float | None:
    """The first time on a straight constant-speed segment within `radius` of c, or None."""
    s = circle_entry(c, seg.p0, seg.p1, radius)
    return None if s is None else seg.t0 + s * seg.duration


def segments_of(vp: VehiclePlan) -> tuple[Segment, ...]:
    """A timeline's segments: breakpoint i's mode holds until breakpoint i + 1."""
    tl = vp.timeline
    return tuple(
        Segment(vp.id, i, a.mode, a.t, b.t, (a.x, a.y), (b.x, b.y), a.host)
        for i, (a, b) in enumerate(itertools.pairwise(tl))
    )
