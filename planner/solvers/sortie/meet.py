"""Meeting a UGV on its decoded trajectory: where, when and at what energy a UAV can land on it."""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterator

from planner.model.geometry import closest_fraction
from planner.solvers.sortie.model import XY, Haven, UgvTrack

__all__ = ["intercept", "ugv_havens", "ugv_min_cost"]


def ugv_havens(
    g: UgvTrack,
    p: XY,
    t0: float,
    v: float,
    epm: float,
    *,
    wait_w: float,
    landing_j: float,
    parked_only: bool,
) -> list[Haven]:
    """Ways to meet UGV `g` from p at t0: intercept it, or wait for it ahead of it."""
    out: list[Haven] = []
    if parked_only:
        q = g.ps[-1]
        arrive = t0 + math.dist(p, q) / v
        tq = max(arrive, g.ts[-1])
        return [
            Haven(
                "ugv",
                g.id,
                tq,
                q,
                arrive,
                math.dist(p, q) * epm + wait_w * (tq - arrive) + landing_j,
            )
        ]
    ti, qi = intercept(g, p, t0, v)
    out.append(Haven("ugv", g.id, ti, qi, ti, math.dist(p, qi) * epm + landing_j))
    for q, tq in _ahead(g, p, t0):
        arrive = t0 + math.dist(p, q) / v
        if arrive > tq:
            continue  # the UGV has passed: the intercept covers it
        cost = math.dist(p, q) * epm + wait_w * (tq - arrive) + landing_j
        out.append(Haven("ugv", g.id, tq, q, arrive, cost))
    return out


def _ahead(g: UgvTrack, p: XY, t0: float) -> Iterator[tuple[XY, float]]:
    """Per segment of g's trajectory from t0 on (and its final stop): the point closest
    to p and when the UGV is there."""
    ts, ps = g.ts, g.ps
    n = len(ts)
    for k in range(max(0, bisect.bisect_right(ts, t0) - 1), n):
        if k + 1 < n:
            a, b = ps[k], ps[k + 1]
            s = closest_fraction(p, a, b)
            yield (
                (a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])),
                ts[k] + s * (ts[k + 1] - ts[k]),
            )
        else:
            yield ps[-1], ts[-1]


def intercept(g: UgvTrack, p: XY, t0: float, v: float) -> tuple[float, XY]:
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


def ugv_min_cost(
    g: UgvTrack,
    p: XY,
    t0: float,
    v: float,
    epm: float,
    *,
    wait_w: float,
    bound: float,
    parked_only: bool,
) -> float:
    """The cheapest way to meet UGV g from p at t0 (flight and waiting energy)."""
    if parked_only:
        q = g.ps[-1]
        arrive = t0 + math.dist(p, q) / v
        return math.dist(p, q) * epm + wait_w * max(0.0, g.ts[-1] - arrive)
    best = math.inf
    lower = math.inf  # distance to the UGV's whole future path: no meeting is cheaper
    for q, tq in _ahead(g, p, t0):
        dist = math.dist(p, q)
        lower = min(lower, dist)
        arrive = t0 + dist / v
        if arrive <= tq:
            best = min(best, dist * epm + wait_w * (tq - arrive))
    if best > lower * epm and lower * epm < bound:
        _, qi = intercept(g, p, t0, v)
        best = min(best, math.dist(p, qi) * epm)
    return best
