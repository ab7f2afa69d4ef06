"""The continuous model, the authority on feasibility: zeta(t), flight costs, the check.

`simulate` integrates a plan's timelines with the vehicles' power and charging
curves; `verify` is Theorem 1 made executable: a plan is feasible only if its
re-simulation satisfies every rule.
"""

from planner.continuous.flight import FlightOption, flight_energy
from planner.continuous.implementation import Simulation, simulate
from planner.continuous.segments import Segment
from planner.continuous.verify import VerificationReport, Violation, ViolationKind, verify

__all__ = [
    "FlightOption",
    "Segment",
    "Simulation",
    "VerificationReport",
    "Violation",
    "ViolationKind",
    "flight_energy",
    "simulate",
    "verify",
]
