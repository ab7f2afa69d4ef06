"""MAVProxy, run headless as a separate process, downloads a mission uploaded with pymavlink."""

from __future__ import annotations

import asyncio
import contextlib
import os
import sys
from pathlib import Path

import pytest

from sitl_mock import MockFleet
from tests.sitl_mock.helpers import fleet_config, items_for, mav_client, upload

pytest.importorskip(
    "MAVProxy", reason="MAVProxy is not installed (pip install MAVProxy); it is not a test dep"
)

pytestmark = pytest.mark.timeout(90)

WPL_HEADER = "QGC WPL 110"


async def mavproxy_save_mission(connection: str, out: Path, cwd: Path) -> str:
    """Run MAVProxy on `connection` until `wp save OUT` has written the file; its output.

    `wp save` downloads the mission (MISSION_REQUEST_LIST ... MISSION_ACK) and writes
    the waypoint file when the last item arrives. `--cmd` runs before MAVProxy has
    seen a heartbeat, so the target system/component are given up front. HOME points
    at `cwd` so no user's ~/.mavinit.scr changes what runs; --no-state writes no logs.
    """
    cmd = [
        sys.executable,
        "-m",
        "MAVProxy.mavproxy",
        f"--master={connection}",
        "--non-interactive",
        "--no-state",
        "--default-modules=wp",
        "--target-system=1",
        "--target-component=1",
        f"--cmd=wp save {out}",
    ]
    env = {**os.environ, "HOME": str(cwd), "PYTHONUNBUFFERED": "1"}
    proc = await asyncio.create_subprocess_exec(
        *cmd,
        stdin=asyncio.subprocess.DEVNULL,
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.STDOUT,
        cwd=cwd,
        env=env,
    )
    assert proc.stdout is not None
    said: list[str] = []
    try:
        async with asyncio.timeout(30):
            while not said or not said[-1].startswith("Saved "):
                line = await proc.stdout.readline()
                if not line:
                    raise AssertionError("MAVProxy exited before saving:\n" + "".join(said))
                said.append(line.decode(errors="replace"))
    finally:
        if proc.returncode is None:
            proc.terminate()
        try:
            async with asyncio.timeout(10):
                await proc.communicate()
        except TimeoutError:
            with contextlib.suppress(ProcessLookupError):
                proc.kill()
            await proc.wait()
    return "".join(said)


def read_wpl(path: Path) -> list[list[str]]:
    """The item rows of a QGC WPL 110 file (after checking its header)."""
    lines = path.read_text().splitlines()
    assert lines[0].strip() == WPL_HEADER, lines[:1]
    return [line.split("\t") for line in lines[1:] if line.strip()]


async def test_mavproxy_lists_and_saves_the_uploaded_mission(tmp_path: Path) -> None:
    """MAVProxy's `wp save` over TCP gets home plus every uploaded item, as QGC WPL 110."""
    async with MockFleet(fleet_config(), speedup=10, base_port=0) as fleet:
        specs = items_for(fleet)
        async with mav_client(fleet.address("uav1")) as c:
            assert (await upload(c, specs)).type == 0  # MAV_MISSION_ACCEPTED
        out = tmp_path / "mission.txt"
        said = await mavproxy_save_mission(fleet.connection("uav1"), out, tmp_path)
    assert f"Requesting {len(specs)} waypoints" in said, said
    assert f"Saved {len(specs)} waypoints to {out}" in said, said
    rows = read_wpl(out)
    assert [int(r[0]) for r in rows] == list(range(len(specs)))
    assert [int(r[1]) for r in rows] == [1] + [0] * (len(specs) - 1)  # home is current
    assert int(rows[0][3]) == 16  # home: NAV_WAYPOINT at the vehicle's position
    home = fleet.autopilots["uav1"].home
    assert [float(rows[0][8]), float(rows[0][9])] == pytest.approx(home[:2], abs=1e-6)
    for row, (command, frame, lat, lon, alt) in zip(rows[1:], specs[1:], strict=True):
        assert int(row[3]) == command
        assert int(row[2]) in (frame, 3)  # GLOBAL_RELATIVE_ALT(_INT)
        assert [float(row[8]), float(row[9])] == pytest.approx([lat, lon], abs=1e-6)
        assert float(row[10]) == pytest.approx(alt, abs=1e-3)
        assert int(row[11]) == 1  # autocontinue
