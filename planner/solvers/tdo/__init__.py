"""Team-level discrete optimisation (TDO, paper Section VI-B): the Z3 encoding and its solver.

`encoding` is the incremental Z3 model of S_d (its UAV steps in `uav_steps`, its Boolean
connectives in `connectives`), `assignment` maps trajectories of S_d to and from it,
`search` is the horizon search (`solve_tdo`) and `solver` the `Solver` (`TdoSolver`).
"""

from planner.solvers.tdo.search import TdoCheck, TdoResult, lower_bound, solve_tdo
from planner.solvers.tdo.solver import TdoSolver

__all__ = ["TdoCheck", "TdoResult", "TdoSolver", "lower_bound", "solve_tdo"]
