"""Plan figures: the map with every vehicle's route, and energy against time.

Drawn with matplotlib's object-oriented API on an Agg canvas: no pyplot, no
window, no global backend switch, so plotting is safe inside the bridge's
event loop workers and on headless CI.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import FuncFormatter

from planner.continuous.implementation import simulate
from planner.continuous.segments import AIRBORNE_MODES, segments_of
from planner.continuous.verify import VerificationReport
from planner.model.plan import Plan, VehiclePlan
from planner.model.problem import PlanningModel
from planner.model.world import World
from vehicle_models.fleet import FleetConfig

__all__ = ["plot_energy", "plot_plan"]

DPI = 120
_KM = FuncFormatter(lambda v, _pos: f"{v / 1000:g}")
_PALETTE = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
            "tab:pink", "tab:olive", "tab:cyan")  # fmt: skip
_ROAD, _DEPOT, _VISITED, _MISSED, _SITE = "0.6", "0.15", "tab:green", "tab:red", "0.35"


def plot_plan(
    plan: Plan,
    world: World,
    path: str | Path,
    *,
    title: str | None = None,
    report: VerificationReport | None = None,
    grid: Sequence[tuple[float, float]] | None = None,
    fleet: FleetConfig | None = None,
) -> None:
    """Save the plan's map (and, given the fleet, its energy panel) as a PNG."""
    fig = _figure((15.0, 7.0) if fleet is not None else (8.5, 7.5))
    if fleet is not None:
        ax_map, ax_energy = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.15, 1.0]})
        draw_energy(ax_energy, plan, fleet, world)
    else:
        ax_map = fig.subplots()
    draw_map(ax_map, plan, world, report=report, grid=grid)
    fig.suptitle(_title(plan, title, report))
    fig.savefig(path, dpi=DPI)


def plot_energy(
    plan: Plan, fleet: FleetConfig, world: World, path: str | Path, *, title: str | None = None
) -> None:
    """Save each vehicle's re-simulated energy, in % of capacity, against time as a PNG."""
    fig = _figure((9.0, 5.0))
    draw_energy(fig.subplots(), plan, fleet, world)
    fig.suptitle(_title(plan, title, None))
    fig.savefig(path, dpi=DPI)


def _figure(size: tuple[float, float]) -> Figure:
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _title(plan: Plan, title: str | None, report: VerificationReport | None) -> str:
    text = f"{title or plan.scenario}: mission {plan.mission_time_s / 60:.1f} min"
    if plan.coverage_time_s is not None:
        text += f", coverage {plan.coverage_time_s / 60:.1f} min"
    if report is not None:
        text += "  [feasible]" if report.ok else f"  [{len(report.violations)} violations]"
    return text


def colours(plan: Plan) -> dict[str, str]:
    return {v.id: _PALETTE[i % len(_PALETTE)] for i, v in enumerate(plan.vehicles)}


# The map ---------------------------------------------------------------------


def draw_map(
    ax: Axes,
    plan: Plan,
    world: World,
    *,
    report: VerificationReport | None = None,
    grid: Sequence[tuple[float, float]] | None = None,
) -> None:
    x0, y0, x1, y1 = world.bounds
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.xaxis.set_major_formatter(_KM)
    ax.yaxis.set_major_formatter(_KM)
    ax.set_xlabel("x east (km)")
    ax.set_ylabel("y north (km)")
    if grid:
        gx, gy = [p[0] for p in grid], [p[1] for p in grid]
        ax.scatter(gx, gy, marker="+", s=14, c="0.75", lw=0.8, zorder=1)
    _draw_world(ax, plan, world, report)
    colour = colours(plan)
    for v in plan.vehicles:
        _draw_route(ax, v, colour[v.id])
    _legend(ax, plan, colour, report is not None)


def _draw_world(ax: Axes, plan: Plan, world: World, report: VerificationReport | None) -> None:
    for _, pts in world.roads.polylines:
        ax.plot(*zip(*pts, strict=True), c=_ROAD, lw=2.5, solid_capstyle="round", zorder=2)
    for d in world.depots:
        ax.scatter([d.x], [d.y], marker="s", s=90, c="white", edgecolors=_DEPOT, zorder=6)
        ax.annotate(d.id, (d.x, d.y), xytext=(6, 6), textcoords="offset points", weight="bold")
    sites = plan.task_sites or world.task_sites
    if report is None:
        fill = [_SITE] * len(sites)
    else:
        fill = [_VISITED if s.id in report.visit_times else _MISSED for s in sites]
    if sites:
        ax.scatter([s.x for s in sites], [s.y for s in sites], s=12, c=fill, zorder=5)


def _draw_route(ax: Axes, v: VehiclePlan, colour: str) -> None:
    """A UGV's drive (thick) or a UAV's flights; a docked UAV's ride is the UGV's line."""
    segs = segments_of(v)
    width, style = (3.5, "-") if v.type == "ugv" else (1.3, "--")
    for s in segs:
        if s.mode == "move":  # hover, wait and docks are stationary; a ride is the UGV's line
            ax.plot([s.p0[0], s.p1[0]], [s.p0[1], s.p1[1]], c=colour, lw=width, ls=style, zorder=3)
    for i, s in enumerate(segs):
        if s.mode != "dock":
            continue
        _event(ax, s.p0, "v", colour, f"{s.host} {s.t0 / 60:.0f}'")
        if i + 1 < len(segs) and segs[i + 1].mode in AIRBORNE_MODES:
            _event(ax, s.p1, "^", colour, f"{s.t1 / 60:.0f}'")


def _event(ax: Axes, p: tuple[float, float], marker: str, colour: str, label: str) -> None:
    ax.scatter([p[0]], [p[1]], marker=marker, s=46, c=colour, edgecolors="k", lw=0.5, zorder=7)
    offset = (-4, -12) if marker == "v" else (-4, 6)
    ax.annotate(label, p, xytext=offset, textcoords="offset points", fontsize=6.5, color=colour)


def _legend(ax: Axes, plan: Plan, colour: dict[str, str], verified: bool) -> None:
    handles = [
        Line2D([], [], c=colour[v.id], lw=3.5 if v.type == "ugv" else 1.3,
               ls="-" if v.type == "ugv" else "--", label=f"{v.id} ({v.type})")
        for v in plan.vehicles
    ]  # fmt: skip
    handles += [
        Line2D([], [], c=_ROAD, lw=2.5, label="road"),
        Line2D([], [], marker="s", ls="", mfc="white", mec=_DEPOT, label="depot"),
        Line2D([], [], marker="v", ls="", c="0.4", label="dock (min)"),
        Line2D([], [], marker="^", ls="", c="0.4", label="take-off (min)"),
    ]
    if verified:
        handles += [
            Line2D([], [], marker="o", ls="", c=_VISITED, ms=4, label="site visited"),
            Line2D([], [], marker="o", ls="", c=_MISSED, ms=4, label="site missed"),
        ]
    else:
        handles.append(Line2D([], [], marker="o", ls="", c=_SITE, ms=4, label="task site"))
    ax.legend(handles=handles, loc="best", fontsize=7.5, framealpha=0.85)


# Energy ----------------------------------------------------------------------


def draw_energy(ax: Axes, plan: Plan, fleet: FleetConfig, world: World) -> None:
    """Energy in % of capacity, re-simulated with the fleet's power curves."""
    sim = simulate(plan, PlanningModel.from_fleet(fleet, world))
    capacity = {vid: s.capacity_j for vid, s in (sim.uav_specs | sim.ugv_specs).items()}
    colour = colours(plan)
    lowest = 0.0
    for vid in sim.vehicles:
        trace = sim.energy_trace(vid)
        ts = [t / 60 for t, _ in trace]
        pct = [100.0 * e / capacity[vid] for _, e in trace]
        width = 2.5 if vid in sim.ugv_specs else 1.4
        ax.plot(ts, pct, c=colour[vid], lw=width, label=vid)
        lowest = min(lowest, *pct)
        reserve = 100.0 * fleet.reserve_j(fleet.vehicle(vid)) / capacity[vid]
        if reserve > 0:
            ax.axhline(reserve, c=colour[vid], lw=0.8, ls=":")
    ax.set_xlabel("time (min)")
    ax.set_ylabel("energy (% of capacity)")
    ax.set_ylim(lowest - 2.0, 105.0)  # an over-drawn battery shows below 0 %
    ax.set_xlim(left=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
