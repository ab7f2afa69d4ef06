"""Team-level discrete optimisation (TDO, paper Section VI-B): the Z3 encoding and its solver."""

from planner.solvers.tdo.encoding import TdoCheck, TdoResult, lower_bound, solve_tdo
from planner.solvers.tdo.solver import TdoSolver

__all__ = ["TdoCheck", "TdoResult", "TdoSolver", "lower_bound", "solve_tdo"]
