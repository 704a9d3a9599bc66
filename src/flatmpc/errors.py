"""Typed errors raised by flatmpc.

Every error that user input can trigger derives from :class:`FlatMPCError` and from
the built-in class that fits (``ValueError`` for bad input, ``RuntimeError`` for a run
that cannot go on), so callers can catch either. Messages name the field, the value and
what was expected.
"""

from __future__ import annotations

__all__ = [
    "CodegenError",
    "FlatMPCWarning",
    "IdentificationWarning",
    "DetourWarning",
    "FlatMPCError",
    "ScenarioError",
    "SweepError",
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


class SweepError(ScenarioError):
    """A sweep setting is malformed, or its runs table cannot be used.

    The message is ``"<name>: <detail>"``, ``name`` defaulting to ``field``. A front end
    that names the settings otherwise (the CLI's ``--wind-speed`` for ``wind_speeds``)
    re-raises it with its own ``name``.

    Parameters
    ----------
    field : str
        The setting at fault, as the library names it: a field of
        :class:`flatmpc.sweep.SweepSpec` (``"plant"``, ``"wind_speeds"``, ...), a
        parameter of :func:`flatmpc.sweep.run_sweep` (``"workers"``, ``"scheduler"``,
        ``"trajectory"``) or ``"runs_table"``.
    detail : str
        What was expected and what was given.
    name : str, optional
        How the message names the setting (default ``field``).

    Attributes
    ----------
    field, detail, name : str
        As given (``name`` resolved).
    """

    def __init__(self, field: str, detail: str, name: str | None = None) -> None:
        self.field = field
        self.detail = detail
        self.name = field if name is None else name
        super().__init__(f"{self.name}: {detail}")

    def __reduce__(self) -> tuple[type[SweepError], tuple[str, str, str]]:
        # pickled with every argument (the default would pass only the message)
        return type(self), (self.field, self.detail, self.name)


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
    cruise_speed : float
        Cruise speed of the attempt that came closest [m/s] (nan where none was made).
    """

    def __init__(self, message: str, *, constraint: str = "", waypoint: int | None = None,
                 excess: float = float("nan"), cruise_speed: float = float("nan")) -> None:
        super().__init__(message)
        self.constraint = constraint
        self.waypoint = waypoint
        self.excess = excess
        self.cruise_speed = cruise_speed


class TrajectoryFileError(FlatMPCError, ValueError):
    """A saved trajectory file is truncated, foreign or of another version."""


class ResultFileError(FlatMPCError, ValueError):
    """A saved simulation result file is truncated, foreign or of another version."""


class SolverError(FlatMPCError, RuntimeError):
    """A numerical solver could not be set up (run-time failures are counted, not raised)."""


class SimulationError(FlatMPCError, RuntimeError):
    """A simulation cannot start (bad plant/controller combination, ...)."""


class CodegenError(FlatMPCError, RuntimeError):
    """The C export cannot be built or loaded (no CMake or compiler, a failed build, a
    project without its library, a project generated for another reference)."""


class FlatMPCWarning(UserWarning):
    """Base class of the warnings flatmpc issues."""


class IdentificationWarning(FlatMPCWarning):
    """A controller flies without what identification would have told it of the vehicle
    (settings left ``"identify"`` with no plant identified), or flies another vehicle than
    the one it was identified on."""


class DetourWarning(FlatMPCWarning):
    """The planner added a detour (a loop, a wide turn or a helix) to a leg too short for
    what it asks; the message names the leg, the detour and why."""
