"""The records folder of one live run.

Layout (every file written atomically, so a reader never sees half a file)::

    <run>/
      executed.json            the executed record (uavugv-plan/1)
      executed.png             its map and energy plot
      summary.json             RunSummary
      missions/<vehicle>-<n>.waypoints   every uploaded mission, QGC WPL 110, n = 1, 2, ...
      plans/<v>-at-<t>s.json   every adopted plan (uavugv-plan/1), v its version; its
                               times count from mission time t, when it was adopted
      <vehicle>.tlog           MAVLink telemetry logs, written by the MAVLink layer
"""

from __future__ import annotations

import json
import logging
import os
import re
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcs_bridge.missions.items import MissionItem
from gcs_bridge.missions.wpl import Home, to_wpl
from gcs_bridge.records.executed import ExecutedRecorder
from gcs_bridge.records.plot import plot_plan
from planner.continuous.verify import VerificationReport
from planner.model.plan import Plan
from planner.model.world import World
from vehicle_models.fleet import FleetConfig

__all__ = ["RecordsDir", "RunSummary"]

log = logging.getLogger(__name__)

_SAFE_ID = re.compile(r"^[A-Za-z0-9_.-]+$")
_MISSION = re.compile(r"^(?P<vehicle>.+)-(?P<n>\d+)\.waypoints$")


@dataclass(frozen=True)
class RunSummary:
    """The numbers of a run that a reader compares across runs."""

    mission_time_s: float
    sites_visited: int
    sites_total: int
    min_energy_j: dict[str, float]
    replans: int = 0
    uploads: int = 0
    retries: int = 0
    link_losses: int = 0
    exit_reason: str = "completed"
    coverage_time_s: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @staticmethod
    def of(
        recorder: ExecutedRecorder,
        executed: Plan,
        *,
        replans: int = 0,
        uploads: int = 0,
        retries: int = 0,
        link_losses: int = 0,
        exit_reason: str = "completed",
    ) -> RunSummary:
        """Sites and energies as the samples saw them (measured, not re-simulated)."""
        visits = recorder.visit_times(executed.task_sites)
        return RunSummary(
            mission_time_s=executed.mission_time_s,
            sites_visited=len(visits),
            sites_total=len(executed.task_sites),
            min_energy_j=recorder.min_energy_j(),
            replans=replans,
            uploads=uploads,
            retries=retries,
            link_losses=link_losses,
            exit_reason=exit_reason,
            coverage_time_s=executed.coverage_time_s,
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "mission_time_s": round(self.mission_time_s, 3),
            "coverage_time_s": None
            if self.coverage_time_s is None
            else round(self.coverage_time_s, 3),
            "sites_visited": self.sites_visited,
            "sites_total": self.sites_total,
            "min_energy_j": {k: round(v, 3) for k, v in self.min_energy_j.items()},
            "replans": self.replans,
            "uploads": self.uploads,
            "retries": self.retries,
            "link_losses": self.link_losses,
            "exit_reason": self.exit_reason,
            **self.extra,
        }


class RecordsDir:
    """One run's folder; created on construction, existing missions keep their numbers."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        self.missions_dir = self.path / "missions"
        self._counts: dict[str, int] = {}
        if self.missions_dir.is_dir():
            for f in self.missions_dir.iterdir():
                m = _MISSION.match(f.name)
                if m:
                    vid, n = m["vehicle"], int(m["n"])
                    self._counts[vid] = max(self._counts.get(vid, 0), n)

    @property
    def executed_path(self) -> Path:
        return self.path / "executed.json"

    @property
    def summary_path(self) -> Path:
        return self.path / "summary.json"

    @property
    def plot_path(self) -> Path:
        return self.path / "executed.png"

    @property
    def events_path(self) -> Path:
        return self.path / "events.jsonl"

    def append_event(self, event: Mapping[str, Any]) -> None:
        """One event as a JSON line of events.jsonl (a full disk loses the line, not the run)."""
        line = json.dumps({"t": round(time.time(), 3), **event}, default=str)
        try:
            with self.events_path.open("a", encoding="utf-8") as out:
                out.write(line + "\n")
        except OSError as exc:
            log.warning("could not record an event: %s", exc)

    def tlog_path(self, vehicle_id: str) -> Path:
        """Where the MAVLink layer writes `vehicle_id`'s telemetry log."""
        return self.path / f"{_safe(vehicle_id)}.tlog"

    def write_mission(self, vehicle_id: str, items: Sequence[MissionItem], home: Home) -> Path:
        """Save an uploaded mission as the vehicle's next `missions/<vehicle>-<n>.waypoints`."""
        n = self._counts.get(_safe(vehicle_id), 0) + 1
        self._counts[vehicle_id] = n  # counted before writing: a failed write skips a number
        self.missions_dir.mkdir(exist_ok=True)
        path = self.missions_dir / f"{vehicle_id}-{n}.waypoints"
        _write_atomic(path, to_wpl(items, home))
        return path

    def missions(self, vehicle_id: str) -> list[Path]:
        """The vehicle's saved missions in upload order."""
        n = self._counts.get(vehicle_id, 0)
        paths = (self.missions_dir / f"{vehicle_id}-{k}.waypoints" for k in range(1, n + 1))
        return [p for p in paths if p.exists()]

    def write_plan(self, version: int, t0_s: float, plan: Plan) -> Path:
        """Save an adopted plan as `plans/<version>-at-<t0>s.json`."""
        folder = self.path / "plans"
        folder.mkdir(exist_ok=True)
        path = folder / f"{version}-at-{round(t0_s)}s.json"
        _write_atomic(path, plan.dumps())
        return path

    def write_executed(self, plan: Plan) -> Path:
        plan.save(self.executed_path)
        return self.executed_path

    def write_summary(self, summary: RunSummary | Mapping[str, Any]) -> Path:
        data = summary.to_json() if isinstance(summary, RunSummary) else dict(summary)
        _write_atomic(self.summary_path, json.dumps(data, indent=1) + "\n")
        return self.summary_path

    def write_plot(
        self,
        plan: Plan,
        world: World,
        fleet: FleetConfig | None = None,
        *,
        report: VerificationReport | None = None,
    ) -> Path:
        """`executed.png` via `plot_plan` (with the energy panel when the fleet is given)."""
        tmp = self.path / ".executed.tmp.png"
        plot_plan(plan, world, tmp, title=f"{plan.scenario} (executed)", report=report,
                  fleet=fleet)  # fmt: skip
        os.replace(tmp, self.plot_path)
        return self.plot_path

    def finish(
        self,
        executed: Plan,
        summary: RunSummary,
        world: World,
        fleet: FleetConfig | None = None,
    ) -> None:
        """Write the run's end products: executed.json, summary.json and executed.png."""
        self.write_executed(executed)
        self.write_summary(summary)
        self.write_plot(executed, world, fleet)


def _safe(vehicle_id: str) -> str:
    if not _SAFE_ID.match(vehicle_id) or vehicle_id in (".", ".."):
        raise ValueError(f"vehicle id {vehicle_id!r} cannot name a file")
    return vehicle_id


def _write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
