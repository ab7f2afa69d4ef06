"""Plane geometry in local metres: the one definition of "near a segment" and "inside a circle".

A task site is visited, a UAV docks, a flight passes a site: every layer asks
the same two questions of a straight segment, and they must get the same
answers, or a decoder and the verifier can disagree on a visit exactly at the
visit radius. One boundary rule holds everywhere: a point is inside a circle
of radius r when its squared distance to the centre is at most r² + `TOL_M2`.
"""

from __future__ import annotations

import math

__all__ = ["TOL_M2", "XY", "circle_entry", "closest_fraction", "inside", "segment_distance"]

XY = tuple[float, float]
TOL_M2 = 1e-9  # squared metres: a point this close outside a circle is on it


def inside(p: XY, c: XY, r: float) -> bool:
    """`p` is within `r` of `c` (the boundary rule above)."""
    dx, dy = p[0] - c[0], p[1] - c[1]
    return dx * dx + dy * dy <= r * r + TOL_M2


def closest_fraction(c: XY, a: XY, b: XY) -> float:
    """The s in [0, 1] of the point a + s (b - a) closest to `c` (0 for a point segment)."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    length2 = dx * dx + dy * dy
    if length2 <= 0.0:
        return 0.0
    return min(1.0, max(0.0, ((c[0] - a[0]) * dx + (c[1] - a[1]) * dy) / length2))


def segment_distance(c: XY, a: XY, b: XY) -> float:
    """The distance from `c` to the segment from `a` to `b`."""
    s = closest_fraction(c, a, b)
    return math.dist(c, (a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])))


def circle_entry(c: XY, a: XY, b: XY, r: float) -> float | None:
    """The first s in [0, 1] with a + s (b - a) inside the circle (c, r); None if none is.

    |a + s d - c|² = r² is a quadratic in s; its smaller root is the entry. The segment
    enters exactly when its closest point is inside (so `circle_entry` is not None
    exactly when `inside` holds for that point), whatever rounding does to the root.
    """
    fx, fy = a[0] - c[0], a[1] - c[1]
    dx, dy = b[0] - a[0], b[1] - a[1]
    qa, qb, qc = dx * dx + dy * dy, 2.0 * (fx * dx + fy * dy), fx * fx + fy * fy - r * r
    if qc <= TOL_M2:
        return 0.0
    if qa == 0.0:
        return None
    s_close = min(1.0, max(0.0, -qb / (2.0 * qa)))
    px, py = fx + s_close * dx, fy + s_close * dy
    if px * px + py * py > r * r + TOL_M2:
        return None
    disc = max(0.0, qb * qb - 4.0 * qa * qc)
    return min(s_close, max(0.0, (-qb - math.sqrt(disc)) / (2.0 * qa)))
