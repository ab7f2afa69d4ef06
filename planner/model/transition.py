"""Transition systems after the paper's definitions (Section III).

A state of the multi-vehicle system is x = [x_1, ..., x_J, gamma] with
x_j = [p_x, p_y, e, f] (Eq. infinite_system); a transition (x, l, x') is
labelled by its duration l; the output map H keeps the positions
(Definition "Multi-vehicle System"). A task site assignment Xi is a set of
output classes; a specification M is the set of trajectories that contain a
state of every key state class and a transition of every key transition
class. The partial order (Definition "Partial Ordering") ranks states with
equal outputs by higher energy and earlier time; the multi-vehicle system is
monotone with respect to it (Corollary 1), and so is every sampled system
(Theorem 2).

These are the types the solvers, the verifier and the bridge share.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Literal, Protocol

__all__ = [
    "KeyClasses",
    "OutputClass",
    "StatusFlag",
    "SystemState",
    "TaskSiteAssignment",
    "Trajectory",
    "Transition",
    "TransitionSystem",
    "VehicleState",
    "dominates",
    "is_monotone_at",
    "output",
]

Output = tuple[tuple[float, float], ...]  # H(x): every vehicle's position


class StatusFlag(IntEnum):
    """Table I: the status flag f_j (UGV: how many UAVs docked; UAV: docked or not).

    The paper's UGV carries two pads; for more pads the UGV's flag is simply
    the number of UAVs docked, which `VehicleState.flag` reports as an int.
    """

    UGV_EMPTY = 0
    UGV_ONE_DOCKED = 1
    UGV_TWO_DOCKED = 2
    UAV_FREE = 3
    UAV_DOCKED = 4


PhysicalMode = Literal["move", "hover", "landed", "wait", "dock", "end"]


@dataclass(frozen=True, slots=True)
class VehicleState:
    """x_j = [p_x, p_y, e, f] of one vehicle, with what f abbreviates spelled out."""

    id: str
    type: Literal["uav", "ugv"]
    x: float
    y: float
    energy_j: float
    host: str | None = None  # UAV: the depot or UGV it is docked on
    docked: int = 0  # UGV: how many UAVs are docked on it
    airborne: bool = False  # UAV: in the air (moving or hovering)

    @property
    def flag(self) -> int:
        if self.type == "ugv":
            return self.docked
        return int(StatusFlag.UAV_DOCKED if self.host is not None else StatusFlag.UAV_FREE)

    @property
    def position(self) -> tuple[float, float]:
        return (self.x, self.y)


@dataclass(frozen=True, slots=True)
class SystemState:
    """x = [x_1, ..., x_J, gamma]."""

    vehicles: tuple[VehicleState, ...]
    t: float

    def vehicle(self, vehicle_id: str) -> VehicleState:
        for v in self.vehicles:
            if v.id == vehicle_id:
                return v
        raise KeyError(vehicle_id)


def output(state: SystemState) -> Output:
    """The output map H: the spatial coordinates of every agent."""
    return tuple(v.position for v in state.vehicles)


@dataclass(frozen=True, slots=True)
class Transition:
    """t = (x, l, x'): the system evolves from x to x' in l seconds."""

    source: SystemState
    duration: float
    target: SystemState

    def __post_init__(self) -> None:
        if not self.duration > 0:
            raise ValueError("a transition's duration label must be positive")


class TransitionSystem(Protocol):
    """S = (X, T, L, Y, H); a sampled system decides membership of its own T_d."""

    def allows(self, transition: Transition) -> bool: ...


@dataclass(frozen=True, slots=True)
class Trajectory:
    """tau = x_0 l_0 x_1 ... l_{N-1} x_N."""

    states: tuple[SystemState, ...]

    @staticmethod
    def of(states: Iterable[SystemState]) -> Trajectory:
        return Trajectory(tuple(states))

    @property
    def transitions(self) -> tuple[Transition, ...]:
        return tuple(
            Transition(a, b.t - a.t, b) for a, b in zip(self.states, self.states[1:], strict=False)
        )

    @property
    def length(self) -> int:
        return len(self.states) - 1

    def is_execution_of(self, system: TransitionSystem) -> bool:
        """Definition 2: every consecutive pair is a transition of the system."""
        return all(system.allows(t) for t in self.transitions)


def dominates(better: SystemState, worse: SystemState, tol: float = 1e-9) -> bool:
    """x' >= x (Definition 8): same outputs, every energy at least as high, time no later."""
    if len(better.vehicles) != len(worse.vehicles):
        return False
    for a, b in zip(better.vehicles, worse.vehicles, strict=True):
        if a.id != b.id or math.dist(a.position, b.position) > tol:
            return False
        if a.energy_j < b.energy_j - tol:
            return False
    return better.t <= worse.t + tol


def is_monotone_at(
    system: TransitionSystem, transition: Transition, better_source: SystemState
) -> bool:
    """Definition 4 at one point: if x2 >= x1 and (x1, l, x1') in T then (x2, l, x1') in T."""
    if not dominates(better_source, transition.source):
        return True
    shifted = Transition(better_source, transition.duration, transition.target)
    return system.allows(shifted)


@dataclass(frozen=True, slots=True)
class OutputClass:
    """Y_i: every output in which some vehicle is within `radius_m` of a task site."""

    site_id: str
    x: float
    y: float
    radius_m: float

    def contains(self, y: Output) -> bool:
        return any(math.dist(p, (self.x, self.y)) <= self.radius_m for p in y)


@dataclass(frozen=True, slots=True)
class TaskSiteAssignment:
    """Xi = {Y_1, ..., Y_N}: satisfied when the output behaviour meets every class."""

    classes: tuple[OutputClass, ...]

    @staticmethod
    def of_sites(sites: Iterable[tuple[str, float, float]], radius_m: float) -> TaskSiteAssignment:
        return TaskSiteAssignment(tuple(OutputClass(i, x, y, radius_m) for i, x, y in sites))

    def without(self, visited: Iterable[str]) -> TaskSiteAssignment:
        gone = set(visited)
        return TaskSiteAssignment(tuple(c for c in self.classes if c.site_id not in gone))

    def key_classes(self, sampled_outputs: Sequence[tuple[float, float]]) -> KeyClasses:
        """Split Xi for a sampled system whose vehicles can stand on `sampled_outputs`.

        A class with a sampled point inside forms a key state class (Definition
        "Key State Classes"); the others must be met between samples and form key
        transition classes.
        """
        state_cls, trans_cls = [], []
        for c in self.classes:
            if any(math.dist(p, (c.x, c.y)) <= c.radius_m for p in sampled_outputs):
                state_cls.append(c)
            else:
                trans_cls.append(c)
        return KeyClasses(tuple(state_cls), tuple(trans_cls))


@dataclass(frozen=True, slots=True)
class KeyClasses:
    """The key state classes and key transition classes of Xi in one sampled system."""

    state_classes: tuple[OutputClass, ...]
    transition_classes: tuple[OutputClass, ...]

    def satisfied_by(
        self,
        trajectory: Trajectory,
        passes_through: Callable[[Transition, OutputClass], bool],
    ) -> bool:
        """Definition "Specification": tau is in M.

        `passes_through(t, Y)` says whether an implementation of the single
        transition t meets Y strictly between its samples.
        """
        for cls in self.state_classes:
            if not any(cls.contains(output(x)) for x in trajectory.states):
                return False
        for cls in self.transition_classes:
            if not any(passes_through(t, cls) for t in trajectory.transitions):
                return False
        return True
