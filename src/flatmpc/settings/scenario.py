"""A scenario in memory: the mission, the vehicle's limits and the settings of the planner,
the controller and the simulation, as frozen dataclasses validated on construction.

Files become scenarios in :mod:`flatmpc.formats.scenario_file` (TOML, built-in names and
mission files); a scenario built in Python is checked by the same validators.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from flatmpc.errors import ScenarioError
from flatmpc.geo import Origin
from flatmpc.settings.controller import ControllerSettings
from flatmpc.settings.limits import Limits
from flatmpc.settings.wind import Wind
from flatmpc.validate import integer, number, vector

__all__ = ["Event", "Mission", "MovingTarget", "PlannerSettings", "Scenario", "SimulationSettings"]


@dataclass(frozen=True)
class Mission:
    """Where the vehicle starts and the waypoints it must pass, in order.

    Attributes
    ----------
    start : ndarray (3,)
        Start ``(north, east, altitude)`` [m].
    waypoints : ndarray (n_wp, 3)
        Waypoints; a 2-D waypoint takes the start's altitude.
    start_heading : float or None
        Heading at the start [rad]; ``None`` lets the planner choose (toward waypoint 1).
    start_airspeed : float or None
        Airspeed at the start [m/s]; ``None`` lets the planner choose.
    labels : tuple of str
        How the mission's source names each waypoint (a mission file's ``"row 3"`` or
        ``"mission.items[2]"``), for messages; empty: ``"waypoint k"`` (0-based).
    """

    start: np.ndarray
    waypoints: np.ndarray
    start_heading: float | None = None
    start_airspeed: float | None = None
    labels: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        start = np.asarray(self.start, float)
        if start.shape not in ((2,), (3,)) or not np.all(np.isfinite(start)):
            raise ScenarioError(f"mission.start: expected finite [north, east(, altitude)], got {self.start!r}")
        if start.shape == (2,):
            start = np.append(start, 0.0)
        wps = np.asarray(self.waypoints, float)
        if wps.ndim != 2 or wps.shape[1] not in (2, 3):
            raise ScenarioError(f"mission.waypoints: expected a list of [north, east(, altitude)] points, "
                                f"got shape {wps.shape}")
        if wps.shape[0] < 1:
            raise ScenarioError("mission.waypoints: expected at least one waypoint, got an empty list")
        if wps.shape[1] == 2:
            wps = np.column_stack([wps, np.full(len(wps), np.nan)])
        wps = wps.copy()
        wps[np.isnan(wps[:, 2]), 2] = start[2]
        bad = np.argwhere(~np.isfinite(wps))
        if bad.size:
            i, j = bad[0]
            raise ScenarioError(f"mission.waypoints[{i}][{j}]: expected a finite number, got {wps[i, j]}")
        if self.start_heading is not None:
            number("mission.start_heading", self.start_heading)
        if self.start_airspeed is not None:
            number("mission.start_airspeed", self.start_airspeed, lo=0.0, lo_open=True)
        labels = tuple(self.labels)
        if labels and (len(labels) != len(wps) or not all(isinstance(x, str) for x in labels)):
            raise ScenarioError(f"mission.labels: expected {len(wps)} names (one per waypoint), "
                                f"got {len(labels)}")
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "waypoints", wps)
        object.__setattr__(self, "labels", labels)

    def point_name(self, i: int) -> str:
        """Name of the mission's point ``i`` in messages (0 is the start, ``i`` ≥ 1 the
        waypoint ``i − 1``): ``"the start"``, its label, or ``"waypoint k"``."""
        if i <= 0:
            return "the start"
        k = i - 1
        return self.labels[k] if k < len(self.labels) else f"waypoint {k}"


@dataclass(frozen=True)
class PlannerSettings:
    """Trajectory-generation settings (the ``[planner]`` table).

    Attributes
    ----------
    degree : int
        B-spline degree, >= 4 (default 5).
    cruise_speed : float or None
        Nominal speed used for the first time allocation [m/s]; ``None`` = mid-range.
    objective : str
        ``"duration"`` (shortest feasible time allocation) or ``"smoothness"`` (keep the
        cruise speed, minimise jerk only).
    margin : float
        Fraction of every limit kept in reserve while optimising (verification uses the
        full limits), in ``[0, 0.5)``.
    detours : bool
        Add loops, wide turns and helices where a leg is too short for its turn or its
        altitude change (each reported; :mod:`flatmpc.planning.detours`); ``False``
        refuses such a mission instead.
    """

    degree: int = 5
    cruise_speed: float | None = None
    objective: str = "duration"
    margin: float = 0.03
    detours: bool = True

    def __post_init__(self) -> None:
        integer("planner.degree", self.degree, lo=4)
        if self.degree > 9:
            raise ScenarioError(f"planner.degree: expected an integer in [4, 9], got {self.degree}")
        if self.cruise_speed is not None:
            number("planner.cruise_speed", self.cruise_speed, lo=0.0, lo_open=True)
        if self.objective not in ("duration", "smoothness"):
            raise ScenarioError(f"planner.objective: expected 'duration' or 'smoothness', got {self.objective!r}")
        number("planner.margin", self.margin, lo=0.0, hi=0.49)
        if not isinstance(self.detours, bool):
            raise ScenarioError(f"planner.detours: expected true or false, got {self.detours!r}")


#: The plants a scenario can fly.
PLANTS = ("3dof", "6dof", "jsbsim")


@dataclass(frozen=True)
class SimulationSettings:
    """Closed-loop simulation settings (the ``[simulation]`` table).

    Attributes
    ----------
    wind : Wind
        Steady wind (TOML: ``wind = [dx, dy]`` or ``wind_speed`` + ``wind_from_deg``).
    plant : str
        ``"3dof"``, ``"6dof"`` or ``"jsbsim"`` (a JSBSim aircraft, see ``aircraft``).
    aircraft : str
        The JSBSim aircraft of ``plant = "jsbsim"``: one of JSBSim's shipped aircraft
        (``"c172p"``) or the path of a JSBSim aircraft folder.
    gusts : str
        Turbulence preset ``"none"``, ``"light"`` or ``"moderate"`` (the 6-DOF plant's
        Dryden gusts, or JSBSim's MIL-F-8785C turbulence).
    seed : int
        Seed of every random generator of the run.
    margin_s : float
        Time simulated past the end of the reference [s] (under strong wind the
        wind-feasible timing flies the reference up to ~30 % slower than planned).
    path_start : ndarray (3,) or None
        Start of the vehicle in the path-following runs (the chapter's (−30, −800, 150)).
    path_start_heading : float or None
        Heading at ``path_start`` [rad]; ``None``: the path's heading at its closest point.
    noise_std : tuple of 6 floats or None
        Standard deviations of measurement noise on ``(x, y, Ψ, h, v_a, Φ)`` (m, rad, m/s).
    delay_steps : int
        Measurement delay in controller steps.
    nan_rate, outlier_rate : float
        Probability per step of a NaN entry / an out-of-range outlier in the measurement.
    """

    wind: Wind = Wind()
    plant: str = "3dof"
    aircraft: str = "c172p"
    gusts: str = "none"
    seed: int = 0
    margin_s: float = 120.0
    path_start: np.ndarray | None = None
    path_start_heading: float | None = None
    noise_std: tuple[float, ...] | None = None
    delay_steps: int = 0
    nan_rate: float = 0.0
    outlier_rate: float = 0.0

    def __post_init__(self) -> None:
        if self.noise_std is not None:
            ns = vector("simulation.noise_std", list(self.noise_std), 6)
            if np.any(ns < 0):
                raise ScenarioError(f"simulation.noise_std: expected values >= 0, got {ns.tolist()}")
            object.__setattr__(self, "noise_std", tuple(float(v) for v in ns))
        integer("simulation.delay_steps", self.delay_steps, lo=0)
        number("simulation.nan_rate", self.nan_rate, lo=0.0, hi=1.0)
        number("simulation.outlier_rate", self.outlier_rate, lo=0.0, hi=1.0)
        if self.plant not in PLANTS:
            raise ScenarioError(f"simulation.plant: expected one of {', '.join(PLANTS)}, got "
                                f"{self.plant!r}")
        if not isinstance(self.aircraft, str) or not self.aircraft.strip():
            raise ScenarioError(f"simulation.aircraft: expected the name of a JSBSim aircraft or "
                                f"the path of an aircraft folder, got {self.aircraft!r}")
        if self.gusts not in ("none", "light", "moderate"):
            raise ScenarioError(f"simulation.gusts: expected 'none', 'light' or 'moderate', got {self.gusts!r}")
        integer("simulation.seed", self.seed, lo=0)
        number("simulation.margin_s", self.margin_s, lo=0.0)
        if self.path_start is not None:
            object.__setattr__(self, "path_start", vector("simulation.path_start", list(self.path_start), 3))
        if self.path_start_heading is not None:
            number("simulation.path_start_heading", self.path_start_heading)


@dataclass(frozen=True)
class Event:
    """A timed change of mission (``[[events]]``): at ``at`` seconds the remaining
    waypoints are replaced by ``waypoints``.

    Attributes
    ----------
    at : float
        Time of the event [s], >= 0.
    waypoints : ndarray (n, 3)
        New waypoints (they replace what remains of the mission).
    """

    at: float
    waypoints: np.ndarray

    def __post_init__(self) -> None:
        number("events.at", self.at, lo=0.0)
        w = np.asarray(self.waypoints, float)
        if w.ndim != 2 or w.shape[0] < 1 or w.shape[1] != 3 or not np.all(np.isfinite(w)):
            raise ScenarioError(f"events.waypoints: expected a non-empty list of finite "
                                f"[north, east, altitude] points, got {self.waypoints!r}")


@dataclass(frozen=True)
class MovingTarget:
    """A waypoint that moves: piecewise-linear positions at given times.

    Attributes
    ----------
    times : ndarray (n,)
        Strictly increasing times [s]; the position is held before the first and after the last.
    positions : ndarray (n, 3)
        Positions ``(north, east, altitude)`` [m].
    replan_period : float
        Time between replanning instants [s], > 0.
    """

    times: np.ndarray
    positions: np.ndarray
    replan_period: float = 10.0

    def __post_init__(self) -> None:
        t = np.asarray(self.times, float)
        p = np.asarray(self.positions, float)
        if t.ndim != 1 or t.size < 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ScenarioError(f"moving_target.times: expected strictly increasing finite times, got {self.times!r}")
        if p.shape != (t.size, 3) or not np.all(np.isfinite(p)):
            raise ScenarioError(f"moving_target.positions: expected {t.size} finite [north, east, altitude] "
                                f"points, got shape {p.shape}")
        if not (math.isfinite(self.replan_period) and self.replan_period > 0):
            raise ScenarioError(f"moving_target.replan_period: expected > 0 s, got {self.replan_period!r}")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "positions", p)

    def at(self, t: float) -> np.ndarray:
        """Position (3,) at time ``t``."""
        return np.array([np.interp(t, self.times, self.positions[:, i]) for i in range(3)])


@dataclass(frozen=True)
class Scenario:
    """A complete scenario: mission, limits and settings.

    ``origin`` is the geodetic position of the local frame's origin (a mission file's home,
    or a TOML mission's ``origin``; ``None``: unknown). ``warnings`` are one-line notes on
    what the scenario's mission file asks for and is not flown as written.
    """

    name: str
    mission: Mission
    limits: Limits = field(default_factory=Limits)
    controller: ControllerSettings = field(default_factory=ControllerSettings)
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    simulation: SimulationSettings = field(default_factory=SimulationSettings)
    events: tuple[Event, ...] = ()
    source: str = "<api>"
    moving_target: MovingTarget | None = None
    origin: Origin | None = None
    warnings: tuple[str, ...] = ()

    def with_(self, **changes: Any) -> "Scenario":
        """A copy with some fields replaced (``dataclasses.replace``)."""
        return replace(self, **changes)
