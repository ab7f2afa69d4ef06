"""QGroundControl's plain-text mission format, `QGC WPL 110`.

One header line, then one tab-separated line per item:
`seq current frame command p1 p2 p3 p4 lat lon alt autocontinue`. Line 0 is
home as QGroundControl and MAVProxy write it (current 1, frame GLOBAL,
NAV_WAYPOINT, absolute altitude); the mission's items follow from seq 1, as
ArduPilot numbers them. Numbers are written with Python's shortest exact
`repr`, so `from_wpl(to_wpl(items, home))` gives back equal items.
"""

from __future__ import annotations

from collections.abc import Sequence

from gcs_bridge.missions.items import MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, MissionItem

__all__ = ["HEADER", "WplFormatError", "from_wpl", "to_wpl"]

HEADER = "QGC WPL 110"
Home = tuple[float, float, float]
_FIELDS = 12


class WplFormatError(ValueError):
    """A waypoint file is not `QGC WPL 110`; the message names the line."""


def to_wpl(items: Sequence[MissionItem], home: Home) -> str:
    """The file text: header, home as item 0, then `items` from seq 1."""
    lat, lon, alt = home
    home_item = MissionItem(MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, 0, 0, 0, 0, lat, lon, alt)
    lines = [HEADER, _line(0, True, home_item)]
    lines += [_line(seq, False, item) for seq, item in enumerate(items, start=1)]
    return "\n".join(lines) + "\n"


def from_wpl(text: str) -> tuple[Home, tuple[MissionItem, ...]]:
    """Parse a file: (home (lat, lon, alt), the items after it). Comments (#) are skipped."""
    rows = [
        (n, line.strip())
        for n, line in enumerate(text.splitlines(), start=1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not rows or rows[0][1] != HEADER:
        raise WplFormatError(f"line 1: expected the header {HEADER!r}")
    parsed = [_parse(n, line) for n, line in rows[1:]]
    if not parsed:
        raise WplFormatError("no home item (seq 0)")
    for expected, (n, seq, _) in enumerate(parsed):
        if seq != expected:
            raise WplFormatError(f"line {n}: seq {seq}, expected {expected}")
    home = parsed[0][2]
    return (home.lat, home.lon, home.alt), tuple(item for _, _, item in parsed[1:])


def _line(seq: int, current: bool, i: MissionItem) -> str:
    fields = [str(seq), str(int(current)), str(i.frame), str(i.command)]
    fields += [repr(float(v)) for v in (i.p1, i.p2, i.p3, i.p4, i.lat, i.lon, i.alt)]
    fields.append(str(int(i.autocontinue)))
    return "\t".join(fields)


def _parse(n: int, line: str) -> tuple[int, int, MissionItem]:
    a = line.split("\t") if "\t" in line else line.split()
    if len(a) != _FIELDS:
        raise WplFormatError(f"line {n}: {len(a)} fields, expected {_FIELDS}")
    try:
        seq, frame, command, auto = int(a[0]), int(a[2]), int(a[3]), int(a[11])
        p1, p2, p3, p4, lat, lon, alt = (float(v) for v in a[4:11])
    except ValueError as exc:
        raise WplFormatError(f"line {n}: {exc}") from exc
    return n, seq, MissionItem(command, frame, p1, p2, p3, p4, lat, lon, alt, bool(auto))
