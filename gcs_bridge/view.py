"""The operator view: a live terminal table of vehicles, planner progress and recent events.

It only reads the `Hub` (4 redraws per wall second); `--quiet` runs without it.
"""

from __future__ import annotations

import asyncio

from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from gcs_bridge.hub import Hub

__all__ = ["LiveView", "render"]

REFRESH_HZ = 4.0


def render(hub: Hub) -> Group:
    """One frame: the vehicles table, the planner line and the last events."""
    t = hub.now() if hub.clock.started else 0.0
    table = Table(
        title=f"{hub.fleet.scenario}  mission time {t / 60:.1f} min  "
        f"sites {len(hub.sites.visited)}/{len(hub.sites.sites)}",
        show_edge=False,
    )
    for col in ("vehicle", "mode", "x (m)", "y (m)", "energy", "state", "leg", "link"):
        table.add_column(col)
    for v in hub.fleet.vehicles:
        tel = hub.latest.get(v.id)
        view = hub.views[v.id]
        if tel is None:
            table.add_row(v.id, "-", "-", "-", "-", "no telemetry", "-", "-")
            continue
        e = tel.battery.energy_j
        energy = "-" if e is None else f"{100 * e / v.battery_j:5.1f} %"
        link = Text("LOST", style="bold red") if v.id in hub.lost else Text("ok", style="green")
        table.add_row(
            v.id,
            tel.mode,
            "-" if tel.x is None else f"{tel.x:8.0f}",
            "-" if tel.y is None else f"{tel.y:8.0f}",
            energy,
            view.phase,
            view.leg,
            link,
        )
    c = hub.counters
    planner = Text(
        f"planner: {hub.planner_status}  (replans {c.replans}, adopted {c.adopted}, "
        f"uploads {c.uploads}, retries {c.retries}, link losses {c.link_losses})"
    )
    events = Text("\n".join(hub.events), style="dim")
    return Group(table, planner, events)


class LiveView:
    """Redraws `render(hub)` until cancelled."""

    def __init__(self, hub: Hub, console: Console) -> None:
        self.hub = hub
        self.console = console

    async def run(self) -> None:
        with Live(
            render(self.hub), console=self.console, auto_refresh=False, transient=False
        ) as live:
            while True:
                await asyncio.sleep(1.0 / REFRESH_HZ)  # a redraw rate, not a wait for an event
                live.update(render(self.hub), refresh=True)
