"""The operator view: a live terminal table of vehicles, planner progress and recent events.

It only reads the live state (4 redraws per wall second); `--quiet` runs without it.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass

from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from gcs_bridge.state.events import Activity, Counters, EventLog
from gcs_bridge.state.plans import PlanBoard
from gcs_bridge.state.sites import SiteTracker
from gcs_bridge.state.telemetry import FleetTelemetry
from vehicle_models.fleet import FleetConfig

__all__ = ["LiveView", "ViewSources", "render"]

REFRESH_HZ = 4.0


@dataclass(frozen=True)
class ViewSources:
    """What the view shows: read only."""

    fleet: FleetConfig
    telemetry: FleetTelemetry
    sites: SiteTracker
    activity: Activity
    plans: PlanBoard
    counters: Counters
    events: EventLog


def render(src: ViewSources) -> Group:
    """One frame: the vehicles table, the planner line and the last events."""
    tm = src.telemetry
    t = tm.now() if tm.clock.started else 0.0
    table = Table(
        title=f"{src.fleet.scenario}  mission time {t / 60:.1f} min  "
        f"sites {len(src.sites.visited)}/{len(src.sites.sites)}",
        show_edge=False,
    )
    for col in ("vehicle", "mode", "x (m)", "y (m)", "energy", "state", "leg", "link"):
        table.add_column(col)
    for v in src.fleet.vehicles:
        tel = tm.latest.get(v.id)
        if tel is None:
            table.add_row(v.id, "-", "-", "-", "-", "no telemetry", "-", "-")
            continue
        e = tel.battery.energy_j
        energy = "-" if e is None else f"{100 * e / v.battery_j:5.1f} %"
        link = Text("LOST", style="bold red") if v.id in tm.lost else Text("ok", style="green")
        table.add_row(
            v.id,
            tel.mode,
            "-" if tel.x is None else f"{tel.x:8.0f}",
            "-" if tel.y is None else f"{tel.y:8.0f}",
            energy,
            src.activity.phase(v.id),
            src.activity.leg(v.id),
            link,
        )
    c = src.counters
    planner = Text(
        f"planner: {src.plans.status}  (replans {c.replans}, adopted {c.adopted}, "
        f"uploads {c.uploads}, retries {c.retries}, link losses {c.link_losses})"
    )
    events = Text("\n".join(src.events.recent), style="dim")
    return Group(table, planner, events)


class LiveView:
    """Redraws `render(src)` until cancelled."""

    def __init__(self, src: ViewSources, console: Console) -> None:
        self.src = src
        self.console = console

    async def run(self) -> None:
        with Live(
            render(self.src), console=self.console, auto_refresh=False, transient=False
        ) as live:
            while True:
                await asyncio.sleep(1.0 / REFRESH_HZ)  # a redraw rate, not a wait for an event
                live.update(render(self.src), refresh=True)
