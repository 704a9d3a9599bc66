"""What a sweep flies: the :class:`SweepSpec`, its :class:`Run` objects and their ids.

What varies and what collapses
    A wind speed of 0 is flown once, with direction 0 (the direction of no wind means
    nothing). Seeds drive the only random element, the Dryden gusts: ``gusts = "none"``
    is flown once with the scenario's seed; ``"light"`` / ``"moderate"`` with ``seeds``
    seeds ``s0, s0 + 1, ...`` (``s0`` the scenario's ``simulation.seed``). The 3-DOF
    plant has no turbulence model: it accepts only ``gusts = "none"``.

Run id
    The first 16 hex digits of the SHA-256 of the run's parameters as canonical JSON
    (floats rounded to 1e-9), including a digest of everything in the scenario a run
    does not set itself (:func:`scenario_digest`): the same run always has the same id,
    in any process and on any machine, and a changed scenario never reuses old rows
    (a flatmpc version whose scenarios gain a setting gives new ids too: rows are reused
    only for the same effective scenario). Rows of other ids stay in the table; the
    report uses only the rows of the sweep it reports.

Quick sweeps (``duration_s``)
    :func:`truncate_reference` cuts the reference to its first ``duration_s`` seconds;
    the cut point becomes the last waypoint, so completion and waypoint misses keep their
    meaning for the shortened mission.

Every error is a :class:`~flatmpc.errors.SweepError` whose ``field`` is the
:class:`SweepSpec` field at fault.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from flatmpc.errors import SweepError
from flatmpc.settings.scenario import PLANTS, Scenario
from flatmpc.planning.trajectory import Trajectory
from flatmpc.settings.wind import Wind
from flatmpc.sweep.grid import GUST_PRESETS
from flatmpc.sweep.starts import Start

__all__ = ["Run", "SweepSpec", "scenario_digest", "truncate_reference", "plan_reference",
           "expand_runs"]

_ROUND = 9                     # decimals of the floats hashed into a run id

#: Simulation settings a sweep sets per run (left out of the scenario digest).
_SWEPT = ("wind", "plant", "gusts", "seed", "path_start_heading")


def _plain(o: Any) -> Any:
    """``o`` as plain JSON values (dataclasses as dicts, floats rounded to ``_ROUND``)."""
    if dataclasses.is_dataclass(o) and not isinstance(o, type):
        return {f.name: _plain(getattr(o, f.name)) for f in fields(o)}
    if isinstance(o, np.ndarray):
        return [_plain(v) for v in o.tolist()]
    if isinstance(o, (list, tuple)):
        return [_plain(v) for v in o]
    if isinstance(o, dict):
        return {str(k): _plain(v) for k, v in o.items()}
    if isinstance(o, (float, np.floating)):
        v = float(o)
        return round(v, _ROUND) if math.isfinite(v) else repr(v)
    if isinstance(o, (np.integer, np.bool_)):
        return o.item()
    return o


def _digest(obj: Any, n: int = 16) -> str:
    """First ``n`` hex digits of the SHA-256 of ``obj`` as canonical JSON."""
    text = json.dumps(_plain(obj), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:n]


def scenario_digest(scenario: Scenario) -> str:
    """Digest of what a sweep keeps fixed in ``scenario``.

    Every field of the scenario but its ``source``, its ``origin``, ``warnings`` and the
    mission's ``labels`` (metadata: the flight in the local frame is the same) and the
    simulation settings each run sets (wind, plant, gusts, seed, start heading).

    Parameters
    ----------
    scenario : Scenario

    Returns
    -------
    str
        16 hex digits.
    """
    d = {f.name: getattr(scenario, f.name) for f in fields(scenario)
         if f.name not in ("source", "origin", "warnings")}
    m = scenario.mission
    d["mission"] = {f.name: getattr(m, f.name) for f in fields(m) if f.name != "labels"}
    sim = scenario.simulation
    d["simulation"] = {f.name: getattr(sim, f.name) for f in fields(sim) if f.name not in _SWEPT}
    return _digest(d)


@dataclass(frozen=True)
class Run:
    """One closed-loop flight of a sweep.

    Its fields are the resolved parameters, the parameter columns of the runs table
    (:data:`flatmpc.sweep.PARAM_COLUMNS` without ``run_id``); ``start_*`` are ``None``
    for the ``ref`` start and ``duration_s`` is ``None`` for the whole reference.
    """

    scenario: str
    scenario_digest: str
    mode: str
    plant: str
    wind_speed_mps: float
    wind_from_deg: float
    gusts: str
    seed: int
    start: str
    start_x_m: float | None
    start_y_m: float | None
    start_z_m: float | None
    start_heading_deg: float | None
    duration_s: float | None

    @property
    def run_id(self) -> str:
        """Stable id: 16 hex digits of the SHA-256 of the parameters (:mod:`~flatmpc.sweep.spec`)."""
        return _digest({f.name: getattr(self, f.name) for f in fields(self)})

    def params(self) -> dict[str, Any]:
        """The parameter columns of the runs table, ``run_id`` first."""
        return {"run_id": self.run_id, **{f.name: getattr(self, f.name) for f in fields(self)}}

    @property
    def wind(self) -> Wind:
        """The steady wind of the run."""
        return Wind.from_meteo(self.wind_speed_mps, math.radians(self.wind_from_deg))

    @property
    def start_position(self) -> np.ndarray | None:
        """Start ``(x, y, h)`` [m], shape ``(3,)``, for :func:`~flatmpc.sim.runner.run_case`.

        ``None`` for the ``ref`` start.
        """
        if self.start_x_m is None:
            return None
        return np.array([self.start_x_m, self.start_y_m, self.start_z_m], float)

    def label(self) -> str:
        """Short description, e.g. ``"tracking, 3dof, 6.0 m/s from 090°, gusts light #3, start ref"``."""
        g = "no gusts" if self.gusts == "none" else f"gusts {self.gusts} #{self.seed}"
        return f"{self.mode}, {self.plant}, {self.wind.label()}, {g}, start {self.start}"


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep varies (validated here; semantics in :mod:`flatmpc.sweep.spec`).

    Attributes
    ----------
    scenario : Scenario
        The base scenario (mission, limits, controller and planner settings).
    modes : tuple of str
        Control modes, each a name of :data:`flatmpc.control.modes.MODE_NAMES` (a name not yet
        implemented gives failed rows, not an error).
    plant : str
        ``"3dof"``, ``"6dof"`` or ``"jsbsim"`` (the aircraft is the scenario's
        ``simulation.aircraft``).
    wind_speeds : tuple of float
        Steady wind speeds [m/s], each >= 0 and below the minimum airspeed.
    wind_from_deg : tuple of float
        Directions the wind blows from [deg, meteorological], in ``[0, 360)``.
    gusts : tuple of str
        Gust presets, from :data:`~flatmpc.sweep.GUST_PRESETS` (only ``"none"`` on the
        3-DOF plant).
    seeds : int
        Number of gust realisations per gusty case, >= 1.
    starts : tuple of Start
        Initial conditions (distinct names).
    duration_s : float or None
        Fly only the first ``duration_s`` seconds of the reference (see
        :func:`truncate_reference`); ``None``: the whole reference.

    Raises
    ------
    SweepError
        With ``field`` the name of the attribute at fault.
    """

    scenario: Scenario
    modes: tuple[str, ...] = ("tracking",)
    plant: str = "3dof"
    wind_speeds: tuple[float, ...] = (0.0,)
    wind_from_deg: tuple[float, ...] = (0.0,)
    gusts: tuple[str, ...] = ("none",)
    seeds: int = 1
    starts: tuple[Start, ...] = (Start("ref"),)
    duration_s: float | None = None

    def __post_init__(self) -> None:
        from flatmpc.control.modes import MODE_NAMES

        if not isinstance(self.scenario, Scenario):
            raise SweepError("scenario", f"expected a Scenario, got {type(self.scenario).__name__}")
        for name, allowed in (("modes", MODE_NAMES), ("gusts", GUST_PRESETS)):
            v = tuple(getattr(self, name))
            if not v or any(m not in allowed for m in v) or len(set(v)) != len(v):
                raise SweepError(name, f"expected distinct names from {', '.join(allowed)}, "
                                       f"got {list(v)}")
            object.__setattr__(self, name, v)
        if self.plant not in PLANTS:
            raise SweepError("plant", f"expected one of {', '.join(PLANTS)}, got {self.plant!r}")
        vmin = self.scenario.limits.airspeed_min
        ws = tuple(float(v) for v in self.wind_speeds)
        if not ws or any(not math.isfinite(v) or v < 0 for v in ws):
            raise SweepError("wind_speeds", f"expected speeds >= 0 m/s, got {list(ws)}")
        if max(ws) >= vmin:
            raise SweepError("wind_speeds", f"{max(ws):g} m/s must be below the minimum airspeed "
                                            f"{vmin:g} m/s, or the vehicle cannot make headway")
        object.__setattr__(self, "wind_speeds", tuple(sorted(set(ws))))
        wd = tuple(float(v) for v in self.wind_from_deg)
        if not wd or any(not math.isfinite(v) or not 0 <= v < 360 for v in wd):
            raise SweepError("wind_from_deg", f"expected directions in [0, 360) deg, "
                                              f"got {list(wd)}")
        object.__setattr__(self, "wind_from_deg", tuple(sorted(set(wd))))
        if self.plant == "3dof" and self.gusts != ("none",):
            raise SweepError("gusts", f"the 3dof plant has no turbulence model: expected only "
                                      f"'none', or the 6dof or jsbsim plant, got {','.join(self.gusts)}")
        if isinstance(self.seeds, bool) or not isinstance(self.seeds, (int, np.integer)) or self.seeds < 1:
            raise SweepError("seeds", f"expected an integer >= 1, got {self.seeds!r}")
        st = tuple(self.starts)
        if not st or not all(isinstance(s, Start) for s in st):
            raise SweepError("starts", f"expected one or more starts, got {self.starts!r}")
        names = [s.name for s in st]
        if len(set(names)) != len(names):
            raise SweepError("starts", f"start names must be distinct, got {names}")
        object.__setattr__(self, "starts", st)
        if self.duration_s is not None:
            d = self.duration_s
            if isinstance(d, bool) or not isinstance(d, (int, float)) or not math.isfinite(d) or d <= 0:
                raise SweepError("duration_s", f"expected a time > 0 s, got {d!r}")
            object.__setattr__(self, "duration_s", float(d))

    @property
    def winds(self) -> list[tuple[float, float]]:
        """``(speed, from_deg)`` pairs flown (speed 0 once, from 0)."""
        return [(s, d) for s in self.wind_speeds for d in ((0.0,) if s == 0 else self.wind_from_deg)]

    @property
    def gust_seeds(self) -> list[tuple[str, int]]:
        """``(preset, seed)`` pairs flown (``"none"`` once, with the scenario's seed)."""
        s0 = self.scenario.simulation.seed
        return [(g, s0 + i) for g in self.gusts for i in (range(1) if g == "none" else range(self.seeds))]

    @property
    def n_runs(self) -> int:
        """Number of runs of the sweep."""
        return len(self.modes) * len(self.winds) * len(self.gust_seeds) * len(self.starts)

    def describe(self) -> dict[str, Any]:
        """Plain JSON-able description (for ``DIR/sweep.json``)."""
        return {"scenario": self.scenario.name, "scenario_source": self.scenario.source,
                "scenario_digest": scenario_digest(self.scenario), "modes": list(self.modes),
                "plant": self.plant, "wind_speeds_mps": list(self.wind_speeds),
                "wind_from_deg": list(self.wind_from_deg), "gusts": list(self.gusts),
                "seeds": self.seeds, "starts": [_plain(s) for s in self.starts],
                "duration_s": self.duration_s, "runs": self.n_runs}


def truncate_reference(trajectory: Trajectory, duration_s: float) -> Trajectory:
    """The first ``duration_s`` seconds of ``trajectory``, exactly (a quick sweep's mission).

    The spline is cut at ``t_c = t0 + duration_s`` by inserting the knot ``t_c`` to full
    multiplicity ``k + 1`` (the pieces before it are unchanged, to rounding); the waypoints
    passed before ``t_c`` are kept and the cut point becomes the last waypoint, so the
    metrics (completion, waypoint misses) keep their meaning.

    Parameters
    ----------
    trajectory : Trajectory
        The whole reference.
    duration_s : float
        Length to keep [s], > 0.

    Returns
    -------
    Trajectory
        The cut reference; ``trajectory`` itself if ``duration_s`` reaches its end.

    Raises
    ------
    SweepError
        With ``field = "duration_s"``, if ``duration_s`` is not a time > 0.
    """
    if not math.isfinite(duration_s) or duration_s <= 0:
        raise SweepError("duration_s", f"expected a time > 0 s, got {duration_s!r}")
    tc = trajectory.t0 + float(duration_s)
    if tc >= trajectory.tf - 1e-9:
        return trajectory
    def cut(s):   # the part of a clamped spline before tc, clamped at tc
        k = int(s.k)
        t_c = tc
        near = np.abs(s.t - t_c) <= 1e-9
        if near.any():
            t_c = float(s.t[near][0])
        m = int(np.sum(s.t == t_c))
        s2 = s.insert_knot(t_c, k + 1 - m) if m < k + 1 else s
        knots = s2.t[: int(np.searchsorted(s2.t, t_c, side="right"))]
        return type(s)(knots, s2.c[: knots.size - k - 1], k, extrapolate=False)

    spline = cut(trajectory.spline)
    hs = cut(trajectory.altitude_spline) if trajectory.altitude_spline is not None else None
    wt = np.asarray(trajectory.waypoint_times, float)
    keep = wt < tc - 1e-6
    wps = np.asarray(trajectory.waypoints, float)
    end = np.append(spline(tc), trajectory.altitude_at(tc))[: wps.shape[1]]
    wps_new = np.vstack([wps[keep], end.reshape(1, -1)])
    return Trajectory(spline, trajectory.system, trajectory.altitude,
                      np.append(wt[keep], tc), wps_new, altitude_spline=hs)


def plan_reference(spec: SweepSpec) -> Trajectory:
    """Plan the scenario's reference once, then cut it to ``spec.duration_s`` if given.

    Parameters
    ----------
    spec : SweepSpec

    Returns
    -------
    Trajectory
    """
    from flatmpc.planning.planner import plan

    sc = spec.scenario
    traj = plan(sc.mission, sc.limits, sc.planner).trajectory
    return traj if spec.duration_s is None else truncate_reference(traj, spec.duration_s)


def expand_runs(spec: SweepSpec, trajectory: Trajectory) -> list[Run]:
    """Every run of ``spec``, its starts resolved against ``trajectory``.

    Modes vary fastest, so a sweep cut short has compared the modes on the same
    conditions.

    Parameters
    ----------
    spec : SweepSpec
    trajectory : Trajectory
        The reference (already cut to ``spec.duration_s``).

    Returns
    -------
    list of Run
        ``spec.n_runs`` runs.
    """
    digest = scenario_digest(spec.scenario)
    starts = []
    for s in spec.starts:
        pos, h = s.resolve(trajectory)
        if pos is None:
            starts.append((s.name, None, None, None, None))
        else:
            starts.append((s.name, *(round(float(v), 6) for v in pos), round(float(h), 6)))
    return [Run(spec.scenario.name, digest, m, spec.plant, float(ws), float(wd), g, int(seed),
                *st, spec.duration_s)
            for st in starts for ws, wd in spec.winds for g, seed in spec.gust_seeds
            for m in spec.modes]
