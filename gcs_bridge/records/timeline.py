"""One vehicle's telemetry samples -> the breakpoints of its executed timeline (`uavugv-plan/1`).

The executed record must be an implementation the continuous-model verifier
accepts exactly: speeds at or under the limit, stationary segments that stand
still, docks that start and end on their host, and energy beliefs that never
exceed the re-simulated energy (plan-format "Timeline semantics", rules 1-3).
Samples arrive at about 1 Hz (one per BATTERY_STATUS), so every change of
state happened somewhere between two samples; the rules below decide where the
record puts it, and they are chosen so that re-simulating the record never
spends more energy than the vehicle did under the same power curves:

* Compression (greedy longest segments over the samples): a segment is kept
  only if every sample it spans lies within `tol_m` of it, so a `move` from
  sample i to j is no faster than the fastest observed step between them
  (triangle inequality); the rules below then move a few breakpoints.
* Stationary drift on the ground is snapped: inside a run of samples standing
  on the ground (`wait`, `landed`, docked on a depot) every sample within
  `tol_m` of the run's anchor takes the anchor's position, so position noise
  of a standing vehicle stays one `wait` / `landed` / `dock` segment, not a
  slow `move` priced at Pe_g(v > 0) (Eq. gndpower: 374 W against 200 W) or,
  for a UAV, in the air. A hover is not snapped: a drift in the air is priced
  at Pe_a(v), which is at most Pe_a(0) below 15.3 m/s (Eq. airpower).
* A UAV's landing (air -> ground) is put at its *last air sample*: ArduCopter
  and the mock descend vertically, so that sample is already over the landing
  spot, and from there the record charges (Eq. aircharge) or stands at 0 W
  while the UAV still hovered for part of the interval: the record spends
  less, never more. A take-off (ground -> air) is put at the first air sample
  for the same reason (the ground segment lasts until then).
* A touch-down on a UGV starts the dock *at the UGV's position* (rule 3 with
  no gap). The mock, like a deck-landing, seats a UAV that comes down within
  the dock radius (30 m) of a UGV on that UGV, even when the UGV is still
  driving up: the UAV then jumps onto it. The record flies that last stretch
  as a `move` to the UGV, timed by taking the time from the hover of the
  descent before it (see speed repair).
* Across a gap in telemetry (a link cut while a UAV lands), the record flies
  from the last air sample straight to where the first ground sample stands,
  at the hover-equivalent speed below, and touches down at once: the least
  the UAV can have spent on the way (about 15.7 J/m), then charging or 0 W.
* A UAV standing off-pad that is taken on board without flying (a pick-up)
  docks where it stands, if that is within the dock radius of the UGV.
* Speed repair: a `move` faster than the limit (a jump: the touch-down above,
  or a position glitch) starts earlier, taking time from the `hover` / `wait`
  / `move` before it, or ends later, taking time from the `hover` / `wait`
  after it. A UAV taking time from a hover flies no faster than the speed at
  which Pe_a(v) = Pe_a(0) (15.3 m/s for the paper's curve), so the record does
  not spend more than the hover did. A moved breakpoint believes the lowest
  energy measured around its old and new times. A jump that cannot be repaired
  is logged and left for the verifier to report.

Remaining over-spending, all within the verifier's 1 % belief tolerance by
orders of magnitude: a UGV's start or stop between two samples prices up to one
sample interval of standing at Pe_g(0+) - Pe_g(0) = 174 W, a repair that takes
time from a `wait` likewise, and a UGV pays a docked UAV's charge for up to one
sample interval more than it did (Eq. 22), at most 310.8 W per docking.

Ground rules with landing and take-off windows (arl-strict): the mock, like
the model, charges nothing for `landing_time_s` after a touch-down and stands
`takeoff_time_s` on the pad before it lifts off. The record's ground segment
runs from the last air sample to the first one, so it starts up to a sample
before the touch-down and ends up to a sample after the lift-off: its windows
sit within a sample of the true ones, and its re-simulation charges at least
as long as the vehicle did, so the measured energies stay at or under it.
(Under single-pad rules the bridge keeps a host's windows 1.5 s further apart
than the rules ask, for that slop.) ArduCopter sits no window on the pad: its
windows are the descent and the climb themselves, which it reports as landed
states LANDING and TAKEOFF; those samples then belong to the stay
(`_absorb_vertical`).

One module, over 500 lines: the rules above are one algorithm whose steps
rely on each other's guarantees (a quarter of the module is this docstring).
"""

from __future__ import annotations

import bisect
import itertools
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from gcs_bridge.state.placement import ModeHint
from planner.model.plan import Breakpoint, Mode

__all__ = ["MERGE_S", "Limits", "ModeHint", "RideAt", "Sample", "build_timeline"]

log = logging.getLogger(__name__)

XY = tuple[float, float]
Vertical = Literal["up", "down"]
RideAt = Callable[[str, float], XY | None]  # a UGV's recorded position at a time

STILL_TOL_M = 0.9  # the verifier's stationary tolerance is 1 m; keep a margin for rounding
MERGE_S = 0.01
ROUNDING_M = 0.01  # plan files keep millimetres
SPEED_SLACK_M = 0.005  # the verifier allows 1 cm over a segment; half of it for rounding
SPEED_MARGIN = 1e-3  # a repaired move stays this fraction under the limit
_STILL_MODES: dict[str, Mode] = {"landed": "landed", "dock": "dock", "wait": "wait"}
_GROUND = frozenset({"landed", "dock", "ride"})


@dataclass(frozen=True, slots=True)
class Sample:
    """One telemetry sample in mission time and local metres."""

    t: float
    x: float
    y: float
    energy_j: float
    mode: ModeHint
    host: str | None = None
    # EXTENDED_SYS_STATE said MAV_LANDED_STATE_TAKEOFF ("up") or _LANDING ("down").
    vertical: Vertical | None = None


@dataclass(frozen=True, slots=True)
class Limits:
    """A vehicle's speed limit, and (UAV) the fastest speed that costs no more than hovering."""

    max_speed_mps: float
    hover_speed_mps: float | None = None

    @property
    def target_mps(self) -> float:
        return self.max_speed_mps * (1.0 - SPEED_MARGIN)


@dataclass
class _Run:
    """Samples a..z of one kind; its segments run from sample `start` to the next run's start."""

    a: int
    z: int
    kind: str  # "air" (move / hover), "landed", "wait", "dock" (depot), "ride" (on a UGV)
    host: str | None
    start: int


def build_timeline(
    vtype: str,
    track: Sequence[Sample],
    *,
    marks: dict[int, str],
    ugvs: frozenset[str],
    ride_at: RideAt,
    dock_radius_m: float,
    tol_m: float,
    limits: Limits,
    vehicle_id: str = "",
    windows: tuple[bool, bool] = (False, False),
) -> list[Breakpoint]:
    """The breakpoints of one vehicle from its cleaned samples (see the module docstring).

    `marks` maps sample indices to the task site they visit first; those samples
    are breakpoints and keep their measured position. Breakpoints carry no lat/lon.
    `windows`: whether the ground rules have a landing window and a take-off window
    (`_absorb_vertical`).
    """
    synthetic: set[int] = set()
    if vtype == "uav":
        track = _absorb_vertical(track, windows, tol_m)
        track, marks, synthetic = _insert_touchdowns(track, marks, ugvs, ride_at, limits)
    xy = np.array([_position(s, ugvs, ride_at) for s in track], dtype=float)
    still = np.array([s.mode != "move" for s in track], dtype=bool)
    _snap(track, xy, set(marks), ugvs, tol_m)
    runs = _runs(track, ugvs)
    if vtype == "uav":
        _place_transitions(runs, track, xy, still, ride_at, dock_radius_m, synthetic, vehicle_id)
    comp = _Compressor(track, xy, still, set(marks), tol_m, vtype)
    picks: list[tuple[int, Mode, str | None]] = []
    for k, run in enumerate(runs):
        end = runs[k + 1].start if k + 1 < len(runs) else len(track) - 1
        if run.start < end:  # a last run of one sample is only the `end`
            picks += comp.run(run, end)
    last = track[-1]
    picks.append((len(track) - 1, "end", last.host if last.mode == "dock" else None))
    bps = [_bp(track[i], xy[i], mode, host, marks.get(i)) for i, mode, host in picks]
    return _repair_speeds(bps, track, limits, vehicle_id)


# Positions -------------------------------------------------------------------------


def _absorb_vertical(
    track: Sequence[Sample], windows: tuple[bool, bool], tol_m: float
) -> list[Sample]:
    """A descent that ends in a touch-down, and a climb that starts from the ground, belong
    to the ground stay when the rules have landing and take-off windows.

    The rules' `landing_time_s` / `takeoff_time_s` (and their energies) are the time and
    energy of coming down to the pad and climbing from it, measured on the airframe
    (`benchmarks/bench_sitl_phases.py`). An autopilot that says so (ArduCopter:
    MAV_LANDED_STATE_LANDING from the start of LAND, MAV_LANDED_STATE_TAKEOFF until
    NAV_TAKEOFF's altitude) descends and climbs in the air, over the pad: recording those
    samples as air would price the phase twice, once as a hover at Pe_a(0) and once as the
    window. So the samples of a descent directly before a ground sample, and of a climb
    directly after one, take that ground sample's mode and host, when they stand within
    `tol_m` of it. The stay then starts up to a sample after the descent began (a battery
    report is needed) and ends at the first sample in cruise flight; the model charges
    nothing in its windows and the UAV draws 0 W there, so the measured energies (the
    descent spends) stay at or under the re-simulated ones.
    """
    landing, takeoff = windows
    out = list(track)
    for i in range(1, len(out)):
        prev, s = out[i - 1], out[i]
        if takeoff and s.vertical == "up" and _joins(s, prev, tol_m):
            out[i] = replace(s, mode=prev.mode, host=prev.host)
    for i in range(len(out) - 2, -1, -1):
        s, nxt = out[i], out[i + 1]
        if landing and s.vertical == "down" and _joins(s, nxt, tol_m):
            out[i] = replace(s, mode=nxt.mode, host=nxt.host)
    return out


def _joins(air: Sample, ground: Sample, tol_m: float) -> bool:
    """An air sample standing over a ground sample (within `tol_m`) joins its stay."""
    return (
        air.mode in ("move", "hover")
        and ground.mode in ("landed", "dock")
        and math.dist((air.x, air.y), (ground.x, ground.y)) <= tol_m
    )


def _position(s: Sample, ugvs: frozenset[str], ride_at: RideAt) -> XY:
    """A UAV docked on a UGV is where the UGV's record is (it rides along)."""
    if s.mode == "dock" and s.host in ugvs:
        p = ride_at(str(s.host), s.t)
        if p is not None:
            return p
    return (s.x, s.y)


def _insert_touchdowns(
    track: Sequence[Sample],
    marks: dict[int, str],
    ugvs: frozenset[str],
    ride_at: RideAt,
    limits: Limits,
) -> tuple[list[Sample], dict[int, str], set[int]]:
    """Across a gap in telemetry, a UAV lands as early as its positions allow.

    When the last air sample is away from where the first ground sample stands (a
    link cut while it landed), the record flies straight there at the hover-equivalent
    speed and touches down at once: the least the UAV can have spent (Eq. airpower:
    15.7 J/m at best), then charging or 0 W, so the beliefs stay conservative. The
    inserted sample believes the lower of its neighbours' energies. Returns the new
    track, the marks re-indexed, and the indices of the inserted samples.
    """
    v = limits.hover_speed_mps or limits.target_mps
    out: list[Sample] = []
    index: dict[int, int] = {}
    synthetic: set[int] = set()
    for i, s in enumerate(track):
        prev = track[i - 1] if i else None
        if prev is not None and prev.mode in ("move", "hover") and s.mode in ("landed", "dock"):
            touch = _touchdown(prev, s, ugvs, ride_at, v)
            if touch is not None:
                synthetic.add(len(out))
                out.append(touch)
        index[i] = len(out)
        out.append(s)
    return out, {index[i]: site for i, site in marks.items()}, synthetic


def _touchdown(
    air: Sample, ground: Sample, ugvs: frozenset[str], ride_at: RideAt, v: float
) -> Sample | None:
    """The earliest touch-down between two samples, if it falls strictly between them."""
    t = air.t
    spot: XY = (ground.x, ground.y)
    for _ in range(3):  # a UGV host moves while the UAV flies to it: settle its position
        if ground.mode == "dock" and ground.host in ugvs:
            spot = ride_at(str(ground.host), t) or spot
        d = math.dist((air.x, air.y), spot)
        if d <= STILL_TOL_M:
            return None  # a vertical descent: the landing goes at the last air sample
        t = math.ceil((air.t + d / v) * 1000.0) / 1000.0
    if t > ground.t - MERGE_S:
        return None
    return Sample(t, spot[0], spot[1], min(air.energy_j, ground.energy_j), ground.mode, ground.host)


def _ground_key(s: Sample, ugvs: frozenset[str]) -> tuple[str, str | None] | None:
    """Samples standing on the ground: a UGV waiting, a UAV landed off-pad or on a depot."""
    if s.mode in ("landed", "wait") or (s.mode == "dock" and s.host not in ugvs):
        return (s.mode, s.host)
    return None


def _snap(
    track: Sequence[Sample], xy: np.ndarray, marks: set[int], ugvs: frozenset[str], radius: float
) -> None:
    """Ground runs stand on their anchor; a marked sample or a stray one starts a new anchor.

    A hover is not snapped: a slow drift in the air is priced at Pe_a(v) <= Pe_a(0) anyway.
    """
    radius -= ROUNDING_M
    i, n = 0, len(track)
    while i < n:
        key = _ground_key(track[i], ugvs)
        if key is None:
            i += 1
            continue
        anchor = xy[i].copy()
        j = i + 1
        while j < n and _ground_key(track[j], ugvs) == key:
            if j in marks or float(np.hypot(*(xy[j] - anchor))) > radius:
                anchor = xy[j].copy()
            else:
                xy[j] = anchor
            j += 1
        i = j


def _kind(s: Sample, ugvs: frozenset[str]) -> tuple[str, str | None]:
    if s.mode in ("move", "hover"):
        return ("air", None)
    if s.mode == "dock":
        return ("ride" if s.host in ugvs else "dock", s.host)
    return (s.mode, None)


def _runs(track: Sequence[Sample], ugvs: frozenset[str]) -> list[_Run]:
    runs: list[_Run] = []
    for i, s in enumerate(track):
        kind, host = _kind(s, ugvs)
        if runs and (runs[-1].kind, runs[-1].host) == (kind, host):
            runs[-1].z = i
        else:
            runs.append(_Run(i, i, kind, host, i))
    return runs


def _place_transitions(
    runs: list[_Run],
    track: Sequence[Sample],
    xy: np.ndarray,
    still: np.ndarray,
    ride_at: RideAt,
    radius: float,
    synthetic: set[int],
    vid: str,
) -> None:
    """Landings at the last air sample, touch-downs on a UGV at its position, pick-ups in place."""
    for cur, nxt in itertools.pairwise(runs):
        if nxt.a in synthetic:
            continue  # a touch-down already placed after a gap
        if cur.kind == "air" and nxt.kind in _GROUND and cur.z > cur.a:
            z = cur.z
            if nxt.kind == "ride":
                ground = ride_at(str(nxt.host), track[z].t) or tuple(xy[nxt.a])
            else:
                ground = tuple(xy[nxt.a])
                if math.dist(tuple(xy[z]), ground) > STILL_TOL_M:
                    continue  # not a vertical descent: keep the sampled boundary
            xy[z] = ground
            still[z] = True
            nxt.start = z
        elif cur.kind == "landed" and nxt.kind == "ride":
            spot = tuple(xy[cur.z])
            if math.dist(spot, tuple(xy[nxt.a])) <= radius:
                xy[nxt.a] = spot  # plan-format rule 3: within the dock radius of its UGV
            else:
                log.warning(
                    "%s: taken on board %s at t=%.1f s while %.0f m from it; the record jumps",
                    vid,
                    nxt.host,
                    track[nxt.a].t,
                    math.dist(spot, tuple(xy[nxt.a])),
                )


def _bp(s: Sample, p: np.ndarray, mode: Mode, host: str | None, site: str | None) -> Breakpoint:
    # Rounded as the plan file stores them, so the checks below see what the verifier will.
    h = host if mode in ("dock", "end") else None
    return Breakpoint(round(s.t, 3), round(float(p[0]), 3), round(float(p[1]), 3), mode,
                      host=h, energy_j=s.energy_j, site=site)  # fmt: skip


# Compression -----------------------------------------------------------------------


class _Compressor:
    """Greedy longest valid segments over runs of samples of one kind."""

    def __init__(
        self,
        track: Sequence[Sample],
        xy: np.ndarray,
        still: np.ndarray,
        marks: set[int],
        tol: float,
        vtype: str,
    ):
        self.xy, self.tol, self.vtype = xy, tol - ROUNDING_M, vtype
        self.ts = np.array([s.t for s in track], dtype=float)
        self.marks = sorted(marks)
        # moving[j] - moving[i]: how many of samples i .. j-1 count as moving.
        self.moving = np.cumsum(np.concatenate(([0], ~still)))

    def run(self, run: _Run, end: int) -> list[tuple[int, Mode, str | None]]:
        if run.kind == "ride":
            # One dock from the touch-down to the next run's first sample (the take-off).
            return [(run.start, "dock", run.host)]
        still: Mode | None = _STILL_MODES.get(run.kind)
        if run.kind == "air":
            still = "hover" if self.vtype == "uav" else None
        out: list[tuple[int, Mode, str | None]] = []
        i = run.start
        while i < end:
            cap = self._cap(i, end)
            j = None if still is None else self._longest(i, cap, still=True)
            if j is not None and still is not None:
                out.append((i, still, run.host))
            else:
                j = self._longest(i, cap, still=False)
                out.append((i, "move", None))
            i = int(j if j is not None else i + 1)
        return out

    def _cap(self, i: int, e: int) -> int:
        """Segments end at task-site visits, which must be breakpoints."""
        k = bisect.bisect_right(self.marks, i)
        return min(e, self.marks[k]) if k < len(self.marks) else e

    def _longest(self, i: int, cap: int, *, still: bool) -> int | None:
        """The furthest j in (i, cap] found to make a valid segment i -> j (galloping search)."""
        if not self._valid(i, i + 1, still):
            return None  # never for a move: a two-sample segment is exact
        good, step = i + 1, 1
        bad: int | None = None
        while good < cap:
            probe = min(cap, good + step)
            if not self._valid(i, probe, still):
                bad = probe
                break
            good, step = probe, step * 2
        while bad is not None and bad - good > 1:
            mid = (good + bad) // 2
            if self._valid(i, mid, still):
                good = mid
            else:
                bad = mid
        return good

    def _valid(self, i: int, j: int, still: bool) -> bool:
        p0, p1 = self.xy[i], self.xy[j]
        moved = bool(self.moving[j] - self.moving[i]) or float(np.hypot(*(p1 - p0))) > STILL_TOL_M
        if still and moved:
            return False
        t = self.ts[i : j + 1]
        frac = ((t - t[0]) / (t[-1] - t[0]))[:, None]
        dev = self.xy[i : j + 1] - (p0 + frac * (p1 - p0))
        return bool(np.all(np.hypot(dev[:, 0], dev[:, 1]) <= self.tol))


# Speed repair ----------------------------------------------------------------------


def _too_fast(a: Breakpoint, b: Breakpoint, vmax: float) -> bool:
    return math.dist((a.x, a.y), (b.x, b.y)) > vmax * (b.t - a.t) + SPEED_SLACK_M


def _repair_speeds(
    bps: list[Breakpoint], track: Sequence[Sample], limits: Limits, vid: str
) -> list[Breakpoint]:
    """Re-time every `move` faster than the limit (see the module docstring)."""
    out = list(bps)
    energy = _EnergyFloor(track)
    vmax = limits.max_speed_mps
    for k in range(len(out) - 1):
        if out[k].mode != "move" or not _too_fast(out[k], out[k + 1], vmax):
            continue
        if k > 0 and out[k - 1].mode in ("hover", "wait", "move"):
            out[k] = _start_earlier(out[k - 1], out[k], out[k + 1], limits, energy)
        later = k + 2 < len(out) and out[k + 1].mode in ("hover", "wait")
        if later and _too_fast(out[k], out[k + 1], vmax):
            out[k + 1] = _end_later(out[k], out[k + 1], out[k + 2], limits, energy)
        if _too_fast(out[k], out[k + 1], vmax):
            a, b = out[k], out[k + 1]
            speed = math.dist((a.x, a.y), (b.x, b.y)) / (b.t - a.t)
            log.warning(
                "%s: the record moves at %.1f m/s at t=%.1f s (max %.1f) and cannot be re-timed",
                vid,
                speed,
                a.t,
                vmax,
            )
    return out


def _start_earlier(
    prev: Breakpoint, cur: Breakpoint, nxt: Breakpoint, limits: Limits, energy: _EnergyFloor
) -> Breakpoint:
    """Move `cur` back along `prev`'s segment until cur -> nxt fits (or as far as it goes)."""
    v = limits.target_mps
    if prev.mode == "hover" and limits.hover_speed_mps is not None:
        v = min(v, limits.hover_speed_mps)  # no dearer than the hover it replaces
    lo = prev.t + MERGE_S

    def at(t: float) -> XY:
        if prev.mode != "move":
            return (cur.x, cur.y)  # a stationary segment keeps its end point
        f = (t - prev.t) / (cur.t - prev.t)
        return (prev.x + f * (cur.x - prev.x), prev.y + f * (cur.y - prev.y))

    def fits(t: float) -> bool:
        return math.dist(at(t), (nxt.x, nxt.y)) <= v * (nxt.t - t)

    if fits(lo):
        good, bad = lo, cur.t
        for _ in range(60):
            mid = 0.5 * (good + bad)
            good, bad = (mid, bad) if fits(mid) else (good, mid)
        t_new = max(lo, math.floor(good * 1000.0) / 1000.0)
    else:
        t_new = math.ceil(lo * 1000.0) / 1000.0
    if t_new >= cur.t:
        return cur
    x, y = at(t_new)
    low = min(cur.energy_j or math.inf, energy.between(t_new, cur.t))
    return replace(cur, t=t_new, x=round(x, 3), y=round(y, 3), energy_j=_finite_or(low, cur))


def _end_later(
    cur: Breakpoint, nxt: Breakpoint, after: Breakpoint, limits: Limits, energy: _EnergyFloor
) -> Breakpoint:
    """Move `nxt` (the start of a hover / wait) later until cur -> nxt fits, within its segment."""
    v = limits.target_mps
    if nxt.mode == "hover" and limits.hover_speed_mps is not None:
        v = min(v, limits.hover_speed_mps)
    need = cur.t + math.dist((cur.x, cur.y), (nxt.x, nxt.y)) / v
    latest = math.floor((after.t - MERGE_S) * 1000.0) / 1000.0
    t_new = min(math.ceil(need * 1000.0) / 1000.0, latest)
    if t_new <= nxt.t:
        return nxt
    low = min(nxt.energy_j or math.inf, energy.between(nxt.t, t_new))
    return replace(nxt, t=t_new, energy_j=_finite_or(low, nxt))


def _finite_or(value: float, bp: Breakpoint) -> float | None:
    return value if math.isfinite(value) else bp.energy_j


class _EnergyFloor:
    """The lowest measured energy over a time window, including the samples just outside it.

    Inside one segment the energy is monotone (a drain or a charge), so this bounds
    the energy at any time of the window from below: a conservative belief.
    """

    def __init__(self, track: Sequence[Sample]) -> None:
        self.ts = [s.t for s in track]
        self.es = [s.energy_j for s in track]

    def between(self, t0: float, t1: float) -> float:
        lo = max(0, bisect.bisect_right(self.ts, t0) - 1)
        hi = min(len(self.ts), bisect.bisect_left(self.ts, t1) + 1)
        return min(self.es[lo:hi], default=math.inf)
