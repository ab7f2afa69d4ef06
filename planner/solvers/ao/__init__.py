"""Agent-level optimisation (AO): paper, Section "Agent-level Optimization (AO)".

AO re-plans one UAV at a time while every other vehicle keeps the incumbent's
timeline, as a vehicle-routing problem in Z3 over discrete spatial nodes with
continuous (Real) time and energy:

* N^v, the sites to visit: the task sites that no other *UAV* visits in the
  incumbent. A site only this UAV visits is required; a site that a UGV also
  visits is optional with the UGV's first-visit time c_s: the team may stop
  the UGVs at the mission end T (their prefix up to T is kept), so a site the
  UGV reaches after T must be covered by this UAV (``covered or T >= c_s``).
  This is how AO can shorten a mission that a UGV ends: the UAV takes over the
  UGV's last sites. Sites another UAV visits are covered whatever this one does.
* N^d, the depots (charging or not), each with a few copies so that the route
  can charge there more than once; N^g, the UGV rendezvous nodes: the UGV's
  position at each of its breakpoint times gamma^g (and at the incumbent's dock
  instants), active exactly then (``rho = N^g_q => gamma = gamma^g_q``);
  Y~, the incumbent UAV's own breakpoint positions (one node per visit), so
  that the incumbent's order is a feasible point (Theorem 3).
* The route rho(0), rho(1), ... is a path of successor arcs from the start
  node (rho(k+1) = next(rho(k))): the same sequence as the paper's rho(k) for
  k <= K = number of nodes, with N^2 transition constraints instead of K N^2.
* A flight arc i -> j of length d is flown as pieces at speeds v_s (distances
  D_s >= 0, sum D_s = d): time sum D_s / v_s and energy sum D_s Pe_a(v_s) / v_s,
  linear in D_s and exact for the plan that flies those pieces (phi_gamma,
  psi_eta of the paper at the chosen speed). A ride arc q -> q' between two
  rendezvous of one UGV is docked: it lasts gamma_q' - gamma_q and charges.
* Slack at a node (the paper's gamma_j, eta_j, here continuous): a hover
  (Pe_a(0) per second), a landing off-pad (if the scenario allows it) or a
  dock at a depot, with the landing / take-off time and energy of the rules.
* Energy >= reserve (+ a small margin for the plan file's millisecond
  rounding) after every drain; the end is a dock at a depot or on a UGV.

Conservative on purpose (Theorem 1 must hold for the re-simulated plan):
charging is counted at the constant 310.8 W of Eq. (aircharge) and only up to
the knee (a charge ends at or below the knee, or is zero), while the real
dock keeps charging along the tail until take-off; a charge on a UGV excludes
the landing and take-off windows and the time the UGV drives faster than the
charging limit; a charge at a depot starts at a multiple of gamma_d (the
paper's depot-timing constraint, on by default); the UGV is billed for the
*most* a ride could deliver. The model's energy is therefore a lower bound
of the continuous model's (the system is monotone, Corollary 1).

AO requires f(new) <= f(incumbent) and pushes for strict improvement by
bisection on the objective bound, per UAV in a process pool; it verifies
every candidate with the continuous-model check and returns the incumbent
itself when nothing better passes.
"""

from planner.solvers.ao.assemble import assemble, route_breakpoints
from planner.solvers.ao.data import AoNeedsIncumbent, AoRoute, AoTask, Arc, Node, Visit
from planner.solvers.ao.model import AoModel, build_model
from planner.solvers.ao.search import solve_task
from planner.solvers.ao.solver import AoSolver
from planner.solvers.ao.tasks import ao_tasks, finish_time

__all__ = [
    "AoModel",
    "AoNeedsIncumbent",
    "AoRoute",
    "AoSolver",
    "AoTask",
    "Arc",
    "Node",
    "Visit",
    "ao_tasks",
    "assemble",
    "build_model",
    "finish_time",
    "route_breakpoints",
    "solve_task",
]
