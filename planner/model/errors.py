"""Errors that mean outcomes of planning."""

from __future__ import annotations

__all__ = ["InfeasibleError", "PlanningError", "SolverTimeout", "VerificationFailed"]


class PlanningError(Exception):
    """Base class: no plan came out of a solver."""


class InfeasibleError(PlanningError):
    """The solver proved that no plan exists in its sampled system (Z3: unsat)."""


class SolverTimeout(PlanningError):
    """The solver ran out of its compute budget before it found a plan (Z3: unknown)."""


class VerificationFailed(PlanningError):
    """A candidate plan failed the continuous-model check and was discarded."""
