"""Typed errors raised by flatmpc.

Every error that user input can trigger derives from :class:`FlatMPCError` and from
the built-in class that fits (``ValueError`` for bad input, ``RuntimeError`` for a run
that cannot go on), so callers can catch either. Messages name the field, the value and
what was expected.
"""

from __future__ import annotations

__all__ = [
    "FlatMPCError",
    "ScenarioError",
    "InfeasibleTrajectoryError",
    "TrajectoryFileError",
    "ResultFileError",
    "SolverError",
    "SimulationError",
]


class FlatMPCError(Exception):
    """Base class of every error flatmpc raises on purpose."""


class ScenarioError(FlatMPCError, ValueError):
    """A scenario, option or API argument is malformed (names the field and value)."""


class InfeasibleTrajectoryError(FlatMPCError, ValueError):
    """No trajectory meets the limits; says which constraint, where, and by how much.

    Attributes
    ----------
    constraint : str
        Name of the violated limit (``"bank"``, ``"bank_rate"``, ...).
    waypoint : int or None
        Index of the waypoint nearest the worst violation (0 is the start).
    excess : float
        Largest exceedance of the limit, in the limit's unit.
    """

    def __init__(self, message: str, *, constraint: str = "", waypoint: int | None = None,
                 excess: float = float("nan")) -> None:
        super().__init__(message)
        self.constraint = constraint
        self.waypoint = waypoint
        self.excess = excess


class TrajectoryFileError(FlatMPCError, ValueError):
    """A saved trajectory file is truncated, foreign or of another version."""


class ResultFileError(FlatMPCError, ValueError):
    """A saved simulation result file is truncated, foreign or of another version."""


class SolverError(FlatMPCError, RuntimeError):
    """A numerical solver could not be set up (run-time failures are counted, not raised)."""


class SimulationError(FlatMPCError, RuntimeError):
    """A simulation cannot start (bad plant/controller combination, ...)."""
