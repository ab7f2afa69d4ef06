"""QGC WPL 110 files: exact round trip, QGroundControl's home line, readable by pymavlink."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from gcs_bridge.missions.items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_MISSION,
    MissionItem,
)
from gcs_bridge.missions.legs import plan_to_missions
from gcs_bridge.missions.wpl import HEADER, WplFormatError, from_wpl, to_wpl
from planner.model.plan import Plan
from tests.paths import DATA
from vehicle_models.fleet import load_fleet
from vehicle_models.geo import LocalFrame

HOME = (39.5, -76.7, 123.25)
REL = MAV_FRAME_GLOBAL_RELATIVE_ALT
ITEMS = (
    MissionItem(MAV_CMD_NAV_TAKEOFF, REL, 0.0, 0.0, 0.0, 0.0, 39.5, -76.7, 30.0),
    MissionItem(MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_MISSION, 1.0, 12.345, -1.0, 0.0, 0, 0, 0),
    MissionItem(MAV_CMD_NAV_WAYPOINT, REL, 0.0, 0.0, 0.0, 0.0, 39.5012345, -76.6987654, 30.0),
    MissionItem(MAV_CMD_NAV_LOITER_UNLIM, REL, 0.0, 0.0, 0.0, 0.0, 39.51, -76.69, 30.0),
    MissionItem(MAV_CMD_NAV_LAND, REL, 0.0, 0.0, 0.0, 0.0, 39.5, -76.7, 0.0, autocontinue=False),
)


def test_file_layout_is_qgroundcontrols() -> None:
    """Header, home as item 0 (current 1, frame GLOBAL, NAV_WAYPOINT), items from seq 1."""
    lines = to_wpl(ITEMS, HOME).splitlines()
    assert lines[0] == HEADER
    home = lines[1].split("\t")
    assert home[:4] == ["0", "1", "0", "16"]
    assert [float(v) for v in home[8:11]] == list(HOME) and home[11] == "1"
    assert len(lines) == 2 + len(ITEMS)
    for seq, line in enumerate(lines[1:]):
        fields = line.split("\t")
        assert len(fields) == 12 and fields[0] == str(seq)
        assert fields[1] == ("1" if seq == 0 else "0")
    assert lines[-1].split("\t")[11] == "0"


def test_round_trip_is_exact() -> None:
    """from_wpl(to_wpl(items, home)) gives back home and equal items."""
    assert from_wpl(to_wpl(ITEMS, HOME)) == (HOME, ITEMS)


def test_round_trip_of_real_missions() -> None:
    """The missions of the stored tiny plan survive the file format unchanged."""
    fleet = load_fleet(DATA / "tiny.yaml")
    frame = LocalFrame(fleet.origin.lat, fleet.origin.lon)
    missions = plan_to_missions(Plan.load(DATA / "tiny-plan.json"), fleet, frame)
    legs = [leg for vm in missions.values() for leg in vm]
    assert legs
    for leg in legs:
        assert from_wpl(to_wpl(leg.items, HOME))[1] == leg.items


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@given(
    st.lists(
        st.builds(
            MissionItem,
            command=st.integers(0, 65535),
            frame=st.integers(0, 21),
            p1=finite,
            p2=finite,
            p3=finite,
            p4=finite,
            lat=st.floats(-90, 90),
            lon=st.floats(-180, 180),
            alt=finite,
            autocontinue=st.booleans(),
        ),
        max_size=8,
    )
)
def test_round_trip_of_any_items(items: list[MissionItem]) -> None:
    """Every finite item survives the file exactly."""
    assert from_wpl(to_wpl(items, HOME)) == (HOME, tuple(items))


def test_pymavlink_reads_the_file(tmp_path: Path) -> None:
    """pymavlink's MAVWPLoader loads the file: home plus every item, fields intact."""
    from pymavlink import mavwp

    path = tmp_path / "m.waypoints"
    path.write_text(to_wpl(ITEMS, HOME))
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(path)) == len(ITEMS) + 1
    home = loader.wp(0)
    assert (home.command, home.frame, home.current) == (MAV_CMD_NAV_WAYPOINT, 0, 1)
    assert (home.x, home.y, home.z) == pytest.approx(HOME)
    for seq, item in enumerate(ITEMS, start=1):
        w = loader.wp(seq)
        assert (w.seq, w.command, w.frame, w.autocontinue) == (
            seq,
            item.command,
            item.frame,
            int(item.autocontinue),
        )
        got = (w.param1, w.param2, w.param3, w.param4, w.x, w.y, w.z)
        want = (item.p1, item.p2, item.p3, item.p4, item.lat, item.lon, item.alt)
        assert got == pytest.approx(want)


@pytest.mark.parametrize(
    ("text", "line"),
    [
        ("", "line 1"),
        ("QGC WPL 100\n0\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n", "line 1"),
        (f"{HEADER}\n", "no home"),
        (f"{HEADER}\n0\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\n", "line 2"),
        (
            f"{HEADER}\n0\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n2\t0\t3\t16\t0\t0\t0\t0\t1\t2\t3\t1\n",
            "line 3",
        ),
        (f"{HEADER}\n0\t1\t0\t16\t0\t0\t0\tx\t1\t2\t3\t1\n", "line 2"),
    ],
)
def test_malformed_files_name_the_line(text: str, line: str) -> None:
    """Wrong header, field count, sequence number or number: WplFormatError naming the line."""
    with pytest.raises(WplFormatError, match=line):
        from_wpl(text)


def test_comments_and_crlf_are_accepted() -> None:
    """Files from other tools (comments, Windows line ends) read the same."""
    text = to_wpl(ITEMS, HOME).replace("\n", "\r\n")
    lines = text.split("\r\n")
    lines.insert(2, "# a comment")
    assert from_wpl("\r\n".join(lines)) == (HOME, ITEMS)
