"""The solvers a chain can name, by the name the fleet file and `--solvers` use."""

from __future__ import annotations

from collections.abc import Sequence

from planner.solvers.ao import AoSolver
from planner.solvers.api import Solver
from planner.solvers.greedy import GreedySolver
from planner.solvers.retime import RetimeSolver
from planner.solvers.sortie import SortieSolver
from planner.solvers.tdo import TdoSolver

__all__ = ["SOLVERS", "UnknownSolver", "make_solvers"]


class UnknownSolver(ValueError):
    """A solver name in a chain that no solver answers to."""


SOLVERS: dict[str, type] = {
    "tdo": TdoSolver,
    "retime": RetimeSolver,
    "ao": AoSolver,
    "greedy": GreedySolver,
    "sortie": SortieSolver,
}


def make_solvers(names: Sequence[str]) -> list[Solver]:
    chain: list[Solver] = []
    for name in names:
        cls = SOLVERS.get(name)
        if cls is None:
            known = ", ".join(sorted(SOLVERS))
            raise UnknownSolver(f"unknown solver {name!r} (known: {known})")
        chain.append(cls())
    return chain
