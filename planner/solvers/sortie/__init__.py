"""The sortie search: team plans as routes and sorties, decoded in continuous time.

`model` holds the candidate (one ordered site list per vehicle, UAV lists cut
into sorties by recharge breaks) and the decoded result, `meet` where a UAV
can meet a UGV, `decoder` turns a candidate into timelines (the UGVs' itself,
each UAV's with `uav`, which launches sorties by `launch` and lands them at
`havens`), `planfile` into a plan file, and `search` is the large-neighbourhood
search registered as the solver `sortie`.
"""

from planner.solvers.sortie.decoder import Decoder
from planner.solvers.sortie.model import BREAK, Decoded, Routes
from planner.solvers.sortie.search import SortieSolver, routes_of_plan

__all__ = ["BREAK", "Decoded", "Decoder", "Routes", "SortieSolver", "routes_of_plan"]
