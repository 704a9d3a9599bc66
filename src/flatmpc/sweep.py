"""Campaigns: one closed-loop flight per combination of mode, wind, gusts, seed and start.

A :class:`SweepSpec` names the scenario and the values of every swept parameter;
:func:`expand_runs` turns it into :class:`Run` objects, each with a stable
:attr:`Run.run_id`; :func:`run_sweep` flies them in parallel (a local process pool, or
a Dask distributed cluster) and appends one row per finished run to ``DIR/runs.csv``.
The numerical core: no printing, no plotting (see :mod:`flatmpc.commands.sweep` and
:mod:`flatmpc.report`).

Grid syntax (``--wind-speed``, ``--wind-from``)
    A comma list of items; an item is a number ``v`` or a range ``start:stop:step``
    (``step > 0``), the values ``start, start + step, ...`` up to ``stop``, which is
    included when it lands on the grid (within ``1e-9 * step``): ``0:10:2`` is
    ``0, 2, 4, 6, 8, 10``; ``0:9:2`` is ``0, 2, 4, 6, 8``; ``0:10:5,7`` is ``0, 5, 7, 10``.
    Values are sorted and duplicates dropped. Wind directions are meteorological (the
    direction the wind blows FROM, degrees clockwise from north) and taken modulo 360,
    so ``0:360:45`` is the 8 directions ``0, 45, ..., 315``.

What varies and what collapses
    A wind speed of 0 is flown once, with direction 0 (the direction of no wind means
    nothing). Seeds drive the only random element, the Dryden gusts: ``gusts = "none"``
    is flown once with the scenario's seed; ``"light"`` / ``"moderate"`` with ``seeds``
    seeds ``s0, s0 + 1, ...`` (``s0`` the scenario's ``simulation.seed``). The 3-DOF
    plant has no turbulence model: it accepts only ``gusts = "none"``.

Starts (``--starts``)
    ``ref``: on the reference start, crabbed into the wind (heading and airspeed of the
    wind-aware flat maps; the default). ``grid``: ``ref`` plus the four starts of
    :data:`GRID_OFFSETS`, displaced 25 m ahead, behind, left and right of the reference
    start in the frame of its initial heading, at its altitude, flying parallel to the
    reference (the reference's initial heading and airspeed). ``FILE``: a CSV file with
    a header ``x,y[,z][,heading_deg][,name]`` (m north, east, altitude; degrees from
    north toward east; a missing altitude is the reference's, a missing heading points
    the vehicle at the reference start) or a TOML file of ``[[start]]`` tables with the
    keys ``position = [x, y(, z)]`` and optional ``heading_deg`` and ``name``.

Runs table (``DIR/runs.csv``)
    One row per run, the columns :data:`COLUMNS`: the run's parameters
    (:data:`PARAM_COLUMNS`), ``status`` (``"ok"`` or ``"failed"``), ``error`` (the
    exception of a failed run, one line), the metrics of :mod:`flatmpc.metrics`
    (``waypoint_miss_m`` as a JSON list), ``run_wall_s`` and ``run_cpu_s`` (wall and CPU
    time of building the controller and flying; CPU below wall means the core was
    shared). Floats are written exactly (``repr``), an empty field is a missing value,
    booleans are ``true``/``false``; one physical line per row. Every row is written
    with one ``write``, then flushed and ``fsync``-ed, so an interrupted sweep leaves at
    most one torn last line: :class:`RunTable` drops it on opening, and a sweep started
    again skips the run ids already in the table.

Back ends
    ``workers = 0``: this process. Default: a :class:`concurrent.futures.ProcessPoolExecutor`
    of all cores (``forkserver`` start method: a script calling :func:`run_sweep` needs
    the usual ``if __name__ == "__main__":`` guard). With a Dask scheduler address or
    ``distributed.Client``: the scenario and the reference are scattered to every worker
    once and each run is one ``client.submit`` task; the workers must import the same
    flatmpc. Every back end flies a run the same way, with BLAS limited to one thread,
    so the metrics are identical (only the wall-time columns :data:`TIMING_COLUMNS` differ).

Run id
    The first 16 hex digits of the SHA-256 of the run's parameters as canonical JSON
    (floats rounded to 1e-9), including a digest of everything in the scenario a run
    does not set itself (:func:`scenario_digest`): the same run always has the same id,
    in any process and on any machine, and a changed scenario never reuses old rows
    (a flatmpc version whose scenarios gain a setting gives new ids too: rows are reused
    only for the same effective scenario). Rows of other ids stay in the table; the
    report uses only the rows of the sweep it reports.

Quick sweeps (``--duration``)
    :func:`truncate_reference` cuts the reference to its first ``duration_s`` seconds;
    the cut point becomes the last waypoint, so completion and waypoint misses keep their
    meaning for the shortened mission.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import io as _io
import json
import math
import os
import time
import tomllib
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import IO, Any

import numpy as np

from .errors import ScenarioError, SimulationError
from .metrics import Metrics
from .runner import run_case as _run_case  # the one place a case is flown
from .scenario import Scenario
from .trajectory import Trajectory
from .wind import Wind

__all__ = [
    "GUST_PRESETS", "GRID_OFFSETS", "PARAM_COLUMNS", "METRIC_COLUMNS", "COLUMNS",
    "TIMING_COLUMNS", "Start", "Run", "SweepSpec", "SweepProgress", "SweepOutcome",
    "RunTable", "parse_grid", "parse_directions", "parse_names", "parse_starts",
    "grid_starts", "load_starts", "scenario_digest", "truncate_reference",
    "plan_reference", "expand_runs", "fly", "execute", "run_sweep", "read_runs",
    "select_rows", "default_workers",
]

#: Dryden gust presets of the 6-DOF plant.
GUST_PRESETS = ("none", "light", "moderate")

#: Starts of ``--starts grid`` besides ``ref``: (name, along [m], right [m]) in the frame
#: of the reference's initial heading (along: forward; right: to starboard).
GRID_OFFSETS = (("ahead", 25.0, 0.0), ("behind", -25.0, 0.0),
                ("left", 0.0, -25.0), ("right", 0.0, 25.0))

#: Parameter columns of the runs table (``start_*`` empty for ``ref``; ``duration_s``
#: empty for the whole reference).
PARAM_COLUMNS = ("run_id", "scenario", "scenario_digest", "mode", "plant", "wind_speed_mps",
                 "wind_from_deg", "gusts", "seed", "start", "start_x_m", "start_y_m",
                 "start_z_m", "start_heading_deg", "duration_s")

#: Metric columns, the fields of :class:`flatmpc.metrics.Metrics`.
METRIC_COLUMNS = tuple(f.name for f in fields(Metrics))

#: Every column of the runs table, in order.
COLUMNS = PARAM_COLUMNS + ("status", "error") + METRIC_COLUMNS + ("run_wall_s", "run_cpu_s")

#: Columns that measure wall time (they differ between two runs of the same parameters).
TIMING_COLUMNS = ("solve_ms_median", "solve_ms_p99", "wall_s", "run_wall_s", "run_cpu_s")

_ROUND = 9                     # decimals of the floats hashed into a run id
_MAX_VALUES = 100_000          # largest grid one option may expand to
_MAX_ERROR_CHARS = 500

_TYPES: dict[str, str] = {
    "run_id": "str", "scenario": "str", "scenario_digest": "str", "mode": "str",
    "plant": "str", "wind_speed_mps": "float", "wind_from_deg": "float", "gusts": "str",
    "seed": "int", "start": "str", "start_x_m": "float", "start_y_m": "float",
    "start_z_m": "float", "start_heading_deg": "float", "duration_s": "float",
    "status": "str", "error": "str", "run_wall_s": "float", "run_cpu_s": "float",
}
for _f in fields(Metrics):
    _TYPES[_f.name] = {"bool": "bool", "str": "str", "int": "int", "float": "float"}.get(
        str(_f.type), "json")


# --------------------------------------------------------------------------- parsing
def _number(option: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not math.isfinite(v):
        raise ScenarioError(f"{option}: expected a number or start:stop:step, got {text!r}")
    return v


def parse_grid(text: str, option: str = "grid") -> tuple[float, ...]:
    """Values of a grid spec: comma list of numbers and ``start:stop:step`` ranges.

    See the module docstring for the syntax. Returns sorted, distinct values.

    Raises
    ------
    ScenarioError
        Naming ``option`` and the offending text, if an item is not a number or a
        well-formed range, or the grid is empty or larger than 100 000 values.
    """
    if not isinstance(text, str) or not text.strip():
        raise ScenarioError(f"{option}: expected numbers or start:stop:step, got {text!r}")
    vals: list[float] = []
    for item in text.split(","):
        item = item.strip()
        if ":" not in item:
            vals.append(_number(option, item))
            continue
        parts = item.split(":")
        if len(parts) != 3:
            raise ScenarioError(f"{option}: expected a range start:stop:step, got {item!r}")
        a, b, s = (_number(option, p) for p in parts)
        if s <= 0:
            raise ScenarioError(f"{option}: expected a step > 0 in {item!r}, got {s:g}")
        if b < a:
            raise ScenarioError(f"{option}: expected stop >= start in {item!r}")
        n = math.floor((b - a) / s + 1e-9) + 1
        if n + len(vals) > _MAX_VALUES:
            raise ScenarioError(f"{option}: {item!r} expands to {n} values, more than {_MAX_VALUES}")
        # a + i*s rounded to 12 significant digits: 0:1:0.1 gives 0.3, not 0.30000000000000004
        vals.extend(float(f"{a + i * s:.12g}") for i in range(n))
    return tuple(sorted(set(vals)))


def parse_directions(text: str, option: str = "--wind-from") -> tuple[float, ...]:
    """Wind-from directions [deg]: :func:`parse_grid`, then modulo 360 (sorted, distinct)."""
    return tuple(sorted({float(f"{v % 360.0:.12g}") % 360.0 for v in parse_grid(text, option)}))


def parse_names(text: str, option: str, allowed: Sequence[str]) -> tuple[str, ...]:
    """A comma list of names, each one of ``allowed`` (order kept, duplicates dropped)."""
    names = [s.strip() for s in str(text).split(",") if s.strip()]
    if not names:
        raise ScenarioError(f"{option}: expected a comma list of {', '.join(allowed)}, got {text!r}")
    for n in names:
        if n not in allowed:
            raise ScenarioError(f"{option}: expected a comma list of {', '.join(allowed)}, got {n!r}")
    return tuple(dict.fromkeys(names))


# --------------------------------------------------------------------------- starts
@dataclass(frozen=True)
class Start:
    """Initial condition of a run.

    Attributes
    ----------
    name : str
        Label in the runs table; ``"ref"`` is the reference start, crabbed into the wind.
    position : tuple of 3 floats or None
        ``(x, y, h)`` [m north, east, altitude]; ``None`` for ``ref`` and for grid starts.
    offset : tuple of 2 floats or None
        Grid starts: ``(along, right)`` [m] from the reference start in the frame of its
        initial heading (their heading is the reference's).
    heading_deg : float or None
        Heading [deg, from north toward east]; ``None``: toward the reference start.
    """

    name: str
    position: tuple[float, float, float] | None = None
    offset: tuple[float, float] | None = None
    heading_deg: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or "\n" in self.name:
            raise ScenarioError(f"start.name: expected a non-empty one-line string, got {self.name!r}")
        if self.name == "ref" and (self.position is not None or self.offset is not None):
            raise ScenarioError("start.name: 'ref' is reserved for the reference start")
        if self.position is not None and self.offset is not None:
            raise ScenarioError(f"start {self.name!r}: give a position or an offset, not both")
        if self.position is not None:
            p = tuple(float(v) for v in self.position)
            if len(p) != 3 or not all(math.isfinite(v) for v in p):
                raise ScenarioError(f"start {self.name!r}: position: expected 3 finite numbers, "
                                    f"got {self.position!r}")
            object.__setattr__(self, "position", p)
        if self.offset is not None:
            o = tuple(float(v) for v in self.offset)
            if len(o) != 2 or not all(math.isfinite(v) for v in o):
                raise ScenarioError(f"start {self.name!r}: offset: expected 2 finite numbers, "
                                    f"got {self.offset!r}")
            object.__setattr__(self, "offset", o)
        if self.heading_deg is not None:
            h = self.heading_deg
            if isinstance(h, bool) or not isinstance(h, (int, float)) or not math.isfinite(h):
                raise ScenarioError(f"start {self.name!r}: heading_deg: expected a finite number, got {h!r}")
            object.__setattr__(self, "heading_deg", float(h))

    def resolve(self, trajectory: Trajectory) -> tuple[tuple[float, float, float] | None, float | None]:
        """Absolute ``(position, heading_deg)`` against ``trajectory`` (``(None, None)`` for ref)."""
        if self.name == "ref" and self.position is None and self.offset is None:
            return None, None
        p0 = trajectory.flat(trajectory.t0)[0]
        psi0 = float(trajectory.state(np.array([trajectory.t0]))[0, 2])
        if self.offset is not None:
            a, r = self.offset
            pos = (float(p0[0] + a * math.cos(psi0) - r * math.sin(psi0)),
                   float(p0[1] + a * math.sin(psi0) + r * math.cos(psi0)), trajectory.altitude)
            h = math.degrees(psi0) if self.heading_deg is None else self.heading_deg
        else:
            pos = self.position  # type: ignore[assignment]
            h = (math.degrees(math.atan2(p0[1] - pos[1], p0[0] - pos[0]))
                 if self.heading_deg is None else self.heading_deg)
        return pos, float(h) % 360.0


def grid_starts() -> tuple[Start, ...]:
    """``ref`` and the starts of :data:`GRID_OFFSETS`."""
    return (Start("ref"),) + tuple(Start(n, offset=(a, r)) for n, a, r in GRID_OFFSETS)


def load_starts(path: str | os.PathLike[str], altitude: float) -> tuple[Start, ...]:
    """Starts from a CSV or TOML file (formats in the module docstring).

    Parameters
    ----------
    path : path
        ``.toml`` is read as TOML, anything else as CSV.
    altitude : float
        Altitude of a start given without one [m] (the reference's).

    Raises
    ------
    ScenarioError
        Naming ``--starts``, the file, the row and the problem.
    """
    p = Path(path)
    where = f"--starts: {p}"
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ScenarioError(f"{where}: cannot read the file ({e.strerror})") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"{where}: not a UTF-8 text file") from None
    out: list[Start] = []
    if p.suffix.lower() == ".toml":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ScenarioError(f"{where}: not valid TOML ({e})") from None
        tables = data.get("start")
        extra = set(data) - {"start"}
        if extra or not isinstance(tables, list) or not tables:
            raise ScenarioError(f"{where}: expected one or more [[start]] tables only")
        for i, t in enumerate(tables):
            if not isinstance(t, dict) or set(t) - {"position", "heading_deg", "name"} or "position" not in t:
                raise ScenarioError(f"{where}: start[{i}]: expected keys 'position' and optional "
                                    f"'heading_deg', 'name', got {t!r}")
            pos = t["position"]
            if (not isinstance(pos, list) or len(pos) not in (2, 3)
                    or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in pos)):
                raise ScenarioError(f"{where}: start[{i}].position: expected [x, y(, z)] in m, got {pos!r}")
            pos = list(pos) + ([altitude] if len(pos) == 2 else [])
            try:
                out.append(Start(str(t.get("name", f"start{i}")), tuple(pos),
                                 heading_deg=t.get("heading_deg")))
            except ScenarioError as e:
                raise ScenarioError(f"{where}: start[{i}]: {e}") from None
    else:
        rows = list(csv.reader(_io.StringIO(text)))
        rows = [r for r in rows if any(c.strip() for c in r)]
        if not rows:
            raise ScenarioError(f"{where}: empty file; expected a header x,y[,z][,heading_deg][,name]")
        head = [c.strip() for c in rows[0]]
        if (not {"x", "y"} <= set(head) or set(head) - {"x", "y", "z", "heading_deg", "name"}
                or len(set(head)) != len(head)):
            raise ScenarioError(f"{where}: header: expected x,y[,z][,heading_deg][,name], got {rows[0]!r}")
        for i, r in enumerate(rows[1:], start=2):
            if len(r) != len(head):
                raise ScenarioError(f"{where}: line {i}: expected {len(head)} fields, got {len(r)}")
            d = dict(zip(head, (c.strip() for c in r)))
            try:
                x, y = float(d["x"]), float(d["y"])
                z = float(d["z"]) if d.get("z") else altitude
                h = float(d["heading_deg"]) if d.get("heading_deg") else None
            except ValueError:
                raise ScenarioError(f"{where}: line {i}: expected numbers, got {r!r}") from None
            try:
                out.append(Start(d.get("name") or f"start{i - 1}", (x, y, z), heading_deg=h))
            except ScenarioError as e:
                raise ScenarioError(f"{where}: line {i}: {e}") from None
        if not out:
            raise ScenarioError(f"{where}: no starts (only a header)")
    names = [s.name for s in out]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise ScenarioError(f"{where}: start names must be distinct, repeated: {', '.join(sorted(dup))}")
    return tuple(out)


def parse_starts(text: str, altitude: float) -> tuple[Start, ...]:
    """``--starts``: ``ref``, ``grid`` or a CSV/TOML file (see the module docstring)."""
    if text == "ref":
        return (Start("ref"),)
    if text == "grid":
        return grid_starts()
    if not Path(text).exists():
        raise ScenarioError(f"--starts: expected 'ref', 'grid' or a CSV/TOML file, got {text!r} "
                            f"(no such file)")
    return load_starts(text, altitude)


# --------------------------------------------------------------------------- spec and runs
def _plain(o: Any) -> Any:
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
    text = json.dumps(_plain(obj), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:n]


#: Simulation settings a sweep sets per run (left out of the scenario digest).
_SWEPT = ("wind", "plant", "gusts", "seed", "path_start_heading")


def scenario_digest(scenario: Scenario) -> str:
    """Digest of what a sweep keeps fixed: every field of the scenario but its ``source``
    and the simulation settings each run sets (wind, plant, gusts, seed, start heading);
    16 hex digits."""
    d = {f.name: getattr(scenario, f.name) for f in fields(scenario) if f.name != "source"}
    sim = scenario.simulation
    d["simulation"] = {f.name: getattr(sim, f.name) for f in fields(sim) if f.name not in _SWEPT}
    return _digest(d)


@dataclass(frozen=True)
class Run:
    """One closed-loop flight of a sweep (resolved parameters; see :data:`PARAM_COLUMNS`)."""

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
        """Stable id: 16 hex digits of the SHA-256 of the parameters (module docstring)."""
        return _digest({f.name: getattr(self, f.name) for f in fields(self)})

    def params(self) -> dict[str, Any]:
        """The parameter columns of the runs table."""
        return {"run_id": self.run_id, **{f.name: getattr(self, f.name) for f in fields(self)}}

    @property
    def wind(self) -> Wind:
        """The steady wind of the run."""
        return Wind.from_meteo(self.wind_speed_mps, math.radians(self.wind_from_deg))

    @property
    def start_position(self) -> np.ndarray | None:
        """Start ``(x, y, h)`` for :func:`~flatmpc.commands.simulate.run_case` (``None``: ref)."""
        if self.start_x_m is None:
            return None
        return np.array([self.start_x_m, self.start_y_m, self.start_z_m], float)

    def label(self) -> str:
        """Short description, e.g. ``"tracking, 3dof, 6.0 m/s from 090°, gusts light #3, start ref"``."""
        g = "no gusts" if self.gusts == "none" else f"gusts {self.gusts} #{self.seed}"
        return f"{self.mode}, {self.plant}, {self.wind.label()}, {g}, start {self.start}"


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep varies (validated here; see the module docstring for the semantics).

    Attributes
    ----------
    scenario : Scenario
        The base scenario (mission, limits, controller and planner settings).
    modes : tuple of str
        Control modes, each a name of :data:`flatmpc.modes.MODE_NAMES` (a name not yet
        implemented gives failed rows, not an error).
    plant : str
        ``"3dof"`` or ``"6dof"``.
    wind_speeds : tuple of float
        Steady wind speeds [m/s], each >= 0 and below the minimum airspeed.
    wind_from_deg : tuple of float
        Directions the wind blows from [deg, meteorological], in ``[0, 360)``.
    gusts : tuple of str
        Gust presets, from :data:`GUST_PRESETS` (only ``"none"`` on the 3-DOF plant).
    seeds : int
        Number of gust realisations per gusty case, >= 1.
    starts : tuple of Start
        Initial conditions (distinct names).
    duration_s : float or None
        Fly only the first ``duration_s`` seconds of the reference (see
        :func:`truncate_reference`); ``None``: the whole reference.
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
        from .modes import MODE_NAMES

        if not isinstance(self.scenario, Scenario):
            raise ScenarioError(f"scenario: expected a Scenario, got {type(self.scenario).__name__}")
        for name, allowed, opt in (("modes", MODE_NAMES, "--modes"), ("gusts", GUST_PRESETS, "--gusts")):
            v = tuple(getattr(self, name))
            if not v or any(m not in allowed for m in v) or len(set(v)) != len(v):
                raise ScenarioError(f"{opt}: expected distinct names from {', '.join(allowed)}, got {list(v)}")
            object.__setattr__(self, name, v)
        if self.plant not in ("3dof", "6dof"):
            raise ScenarioError(f"--plant: expected '3dof' or '6dof', got {self.plant!r}")
        vmin = self.scenario.limits.airspeed_min
        ws = tuple(float(v) for v in self.wind_speeds)
        if not ws or any(not math.isfinite(v) or v < 0 for v in ws):
            raise ScenarioError(f"--wind-speed: expected speeds >= 0 m/s, got {list(ws)}")
        if max(ws) >= vmin:
            raise ScenarioError(f"--wind-speed: {max(ws):g} m/s must be below the minimum airspeed "
                                f"{vmin:g} m/s, or the vehicle cannot make headway")
        object.__setattr__(self, "wind_speeds", tuple(sorted(set(ws))))
        wd = tuple(float(v) for v in self.wind_from_deg)
        if not wd or any(not math.isfinite(v) or not 0 <= v < 360 for v in wd):
            raise ScenarioError(f"--wind-from: expected directions in [0, 360) deg, got {list(wd)}")
        object.__setattr__(self, "wind_from_deg", tuple(sorted(set(wd))))
        if self.plant == "3dof" and self.gusts != ("none",):
            raise ScenarioError(f"--gusts: the 3dof plant has no turbulence model; use --plant 6dof "
                                f"or --gusts none, got {','.join(self.gusts)}")
        if isinstance(self.seeds, bool) or not isinstance(self.seeds, (int, np.integer)) or self.seeds < 1:
            raise ScenarioError(f"--seeds: expected an integer >= 1, got {self.seeds!r}")
        st = tuple(self.starts)
        if not st or not all(isinstance(s, Start) for s in st):
            raise ScenarioError(f"--starts: expected one or more starts, got {self.starts!r}")
        names = [s.name for s in st]
        if len(set(names)) != len(names):
            raise ScenarioError(f"--starts: start names must be distinct, got {names}")
        object.__setattr__(self, "starts", st)
        if self.duration_s is not None:
            d = self.duration_s
            if isinstance(d, bool) or not isinstance(d, (int, float)) or not math.isfinite(d) or d <= 0:
                raise ScenarioError(f"--duration: expected a time > 0 s, got {d!r}")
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
    metrics (completion, waypoint misses) keep their meaning. A duration at or beyond the
    end returns ``trajectory`` itself.
    """
    if not math.isfinite(duration_s) or duration_s <= 0:
        raise ScenarioError(f"--duration: expected a time > 0 s, got {duration_s!r}")
    tc = trajectory.t0 + float(duration_s)
    if tc >= trajectory.tf - 1e-9:
        return trajectory
    s = trajectory.spline
    k = int(s.k)
    near = np.abs(s.t - tc) <= 1e-9
    if near.any():
        tc = float(s.t[near][0])
    m = int(np.sum(s.t == tc))
    s2 = s.insert_knot(tc, k + 1 - m) if m < k + 1 else s
    knots = s2.t[: int(np.searchsorted(s2.t, tc, side="right"))]
    spline = type(s)(knots, s2.c[: knots.size - k - 1], k, extrapolate=False)
    wt = np.asarray(trajectory.waypoint_times, float)
    keep = wt < tc - 1e-6
    wps = np.asarray(trajectory.waypoints, float)
    end = spline(tc)
    wps_new = np.vstack([wps[keep], np.asarray(end, float).reshape(1, -1)[:, : wps.shape[1]]])
    return Trajectory(spline, trajectory.system, trajectory.altitude,
                      np.append(wt[keep], tc), wps_new)


def plan_reference(spec: SweepSpec) -> Trajectory:
    """Plan the scenario's reference once, then cut it to ``spec.duration_s`` if given."""
    from .planner import plan

    sc = spec.scenario
    traj = plan(sc.mission, sc.limits, sc.planner).trajectory
    return traj if spec.duration_s is None else truncate_reference(traj, spec.duration_s)


def expand_runs(spec: SweepSpec, trajectory: Trajectory) -> list[Run]:
    """Every run of ``spec``, starts resolved against ``trajectory`` (modes vary fastest,
    so a sweep cut short has compared the modes on the same conditions)."""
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


# --------------------------------------------------------------------------- one run
def fly(run: Run, scenario: Scenario, trajectory: Trajectory) -> tuple[Any, Metrics]:
    """Fly ``run`` on ``scenario`` along ``trajectory``; returns ``(SimResult, Metrics)``."""
    sim = dataclasses.replace(
        scenario.simulation, wind=run.wind, plant=run.plant, gusts=run.gusts, seed=run.seed,
        path_start_heading=(None if run.start_heading_deg is None
                            else math.radians(run.start_heading_deg)))
    return _run_case(scenario.with_(simulation=sim), trajectory, run.mode, run.start_position)


_TRAJ_CACHE: dict[str, Trajectory] = {}


def _trajectory(data: dict[str, Any]) -> Trajectory:
    key = _digest({"k": np.asarray(data["knots"]), "c": np.asarray(data["coefficients"]),
                   "w": np.asarray(data["waypoint_times"])}, 32)
    traj = _TRAJ_CACHE.get(key)
    if traj is None:
        _TRAJ_CACHE.clear()
        # own, writeable, contiguous copies: Dask may hand over read-only buffers, which
        # SciPy's B-spline routines reject
        own = {k: (np.array(v, copy=True, order="C") if isinstance(v, np.ndarray) else v)
               for k, v in data.items()}
        traj = _TRAJ_CACHE[key] = Trajectory.from_dict(own)
    return traj


def _one_line(e: BaseException) -> str:
    msg = " ".join(f"{type(e).__name__}: {e}".split())
    return msg if len(msg) <= _MAX_ERROR_CHARS else msg[: _MAX_ERROR_CHARS - 3] + "..."


def execute(run: Run, scenario: Scenario, trajectory: dict[str, Any] | Trajectory) -> dict[str, Any]:
    """Fly one run and return its row of the runs table; never raises for a failed run.

    ``trajectory`` is a :class:`Trajectory` or its :meth:`~Trajectory.to_dict` (as
    shipped to workers; rebuilt once per process). BLAS is limited to one thread. An
    exception of the run (``Exception``, not ``KeyboardInterrupt``) gives a row with
    ``status = "failed"``, the message in ``error`` and empty metrics.
    """
    from threadpoolctl import threadpool_limits

    t0, c0 = time.perf_counter(), time.thread_time()
    row: dict[str, Any] = {c: None for c in COLUMNS}
    row.update(run.params())
    try:
        traj = trajectory if isinstance(trajectory, Trajectory) else _trajectory(trajectory)
        with threadpool_limits(limits=1, user_api="blas"):
            _, met = fly(run, scenario, traj)
        row.update(met.to_dict())
        row["status"], row["error"] = "ok", ""
    except Exception as e:  # noqa: BLE001 - a failed run is a result, not a crash
        row["status"], row["error"] = "failed", _one_line(e)
    row["run_wall_s"] = time.perf_counter() - t0
    row["run_cpu_s"] = time.thread_time() - c0
    return row


# --------------------------------------------------------------------------- the table
def _fmt(col: str, v: Any) -> str:
    if v is None:
        return ""
    kind = _TYPES[col]
    if kind == "float":
        return repr(float(v))
    if kind == "int":
        return str(int(v))
    if kind == "bool":
        return "true" if v else "false"
    if kind == "json":
        return json.dumps(v, separators=(",", ":"))
    return " ".join(str(v).split()) if col == "error" else str(v)


def _parse(col: str, s: str) -> Any:
    kind = _TYPES.get(col, "str")
    if kind == "str":
        return s if s or col == "error" else None
    if s == "":
        return None
    if kind == "float":
        return float(s)
    if kind == "int":
        return int(s)
    if kind == "bool":
        if s not in ("true", "false"):
            raise ValueError(f"{col}: expected true or false, got {s!r}")
        return s == "true"
    return json.loads(s)


class RunTable:
    """``runs.csv`` opened for appending: reads what is there, drops a torn tail, appends.

    Opening takes an exclusive lock (``fcntl.flock``), so two sweeps cannot write the
    same table; it reads the existing rows (:attr:`rows`), and rewrites the file
    atomically without the rows that cannot be trusted: a torn last line (the file does
    not end with a newline), a line that does not parse, or, with ``drop_failed``, the
    failed runs (to retry them). :meth:`append` writes one complete line, flushes and
    ``fsync``-s.

    Parameters
    ----------
    path : path
        The CSV file (created with its header if missing).
    drop_failed : bool
        Remove failed rows on opening (their runs are then flown again).

    Raises
    ------
    ScenarioError
        If the file's header is not :data:`COLUMNS` (written by another version), or
        another sweep holds the file.
    """

    def __init__(self, path: str | os.PathLike[str], *, drop_failed: bool = False) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.dropped = 0
        self._f: IO[str] = open(self.path, "a+", encoding="utf-8", newline="")
        try:
            self._lock()
            self.rows = self._load(drop_failed)
        except BaseException:
            self._f.close()
            raise

    def _lock(self) -> None:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            return
        try:
            fcntl.flock(self._f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise ScenarioError(f"--out: {self.path} is being written by another sweep") from None

    def _load(self, drop_failed: bool) -> list[dict[str, Any]]:
        self._f.seek(0)
        text = self._f.read()
        lines = text.split("\n")
        torn = lines.pop()          # "" when the file ends with a newline
        header = ",".join(COLUMNS)
        rows: list[dict[str, Any]] = []
        keep: list[str] = []
        bad = 1 if torn else 0
        if lines:
            if lines[0] != header:
                raise ScenarioError(
                    f"--out: {self.path} has other columns than this version of flatmpc writes; "
                    f"use another --out directory")
            for line in lines[1:]:
                try:
                    vals = next(csv.reader([line]))
                    if len(vals) != len(COLUMNS):
                        raise ValueError("field count")
                    row = {c: _parse(c, v) for c, v in zip(COLUMNS, vals)}
                    if row["status"] not in ("ok", "failed") or len(row["run_id"]) != 16:
                        raise ValueError("status or run id")
                except (ValueError, StopIteration, csv.Error):
                    bad += 1
                    continue
                if drop_failed and row["status"] == "failed":
                    bad += 1
                    continue
                rows.append(row)
                keep.append(line)
        elif torn:
            bad = 1   # a torn header: start afresh
        if bad or not lines:
            self._rewrite([header] + keep)
        self.dropped = bad
        return rows

    def _rewrite(self, lines: list[str]) -> None:
        from .io import atomic_write

        with atomic_write(self.path, "w") as f:
            f.write("".join(line + "\n" for line in lines))
        # the lock is on the old inode: reopen the new file and lock it
        self._f.close()
        self._f = open(self.path, "a", encoding="utf-8", newline="")
        self._lock()

    @property
    def done(self) -> set[str]:
        """Run ids in the table."""
        return {r["run_id"] for r in self.rows}

    def append(self, row: dict[str, Any]) -> None:
        """Write ``row`` as one line, flush and ``fsync``."""
        buf = _io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow([_fmt(c, row.get(c)) for c in COLUMNS])
        self._f.write(buf.getvalue())
        self._f.flush()
        os.fsync(self._f.fileno())
        self.rows.append(row)

    def close(self) -> None:
        """Close the file (releases the lock)."""
        self._f.close()

    def __enter__(self) -> RunTable:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_runs(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Rows of a runs table (typed values; a torn last line is ignored, the file untouched).

    Raises
    ------
    ScenarioError
        If the file is missing or its header is not :data:`COLUMNS`.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ScenarioError(f"{p}: cannot read the runs table ({e.strerror})") from None
    lines = text.split("\n")[:-1]
    if not lines or lines[0] != ",".join(COLUMNS):
        raise ScenarioError(f"{p}: not a flatmpc runs table of this version (header differs)")
    out = []
    for line in lines[1:]:
        try:
            vals = next(csv.reader([line]))
            if len(vals) == len(COLUMNS):
                out.append({c: _parse(c, v) for c, v in zip(COLUMNS, vals)})
        except (ValueError, StopIteration, csv.Error):
            continue
    return out


# --------------------------------------------------------------------------- back ends
_WORKER_PAYLOAD: tuple[Scenario, dict[str, Any]] | None = None


def _init_worker(payload: tuple[Scenario, dict[str, Any]]) -> None:
    global _WORKER_PAYLOAD
    _WORKER_PAYLOAD = payload


def _pool_task(run: Run) -> dict[str, Any]:
    if _WORKER_PAYLOAD is None:  # pragma: no cover - initializer always ran
        raise SimulationError("worker started without its scenario and reference")
    return execute(run, *_WORKER_PAYLOAD)


def _dask_task(run: Run, payload: tuple[Scenario, dict[str, Any]]) -> dict[str, Any]:
    return execute(run, *payload)


Outcome = dict[str, Any] | BaseException


def _serial(runs: Sequence[Run], payload: tuple[Scenario, dict[str, Any]]) -> Iterator[tuple[Run, Outcome]]:
    scenario, data = payload
    traj = Trajectory.from_dict(data)
    for r in runs:
        yield r, execute(r, scenario, traj)


def _local_pool(runs: Sequence[Run], payload: tuple[Scenario, dict[str, Any]],
                workers: int) -> Iterator[tuple[Run, Outcome]]:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    # forkserver: workers fork from a clean server process that imported flatmpc once
    # (fork from a threaded parent, e.g. one holding a Dask client, can deadlock)
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload([__name__, _run_case.__module__, "flatmpc.mpc", "flatmpc.metrics"])
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                             initargs=(payload,))
    try:
        futs = {ex.submit(_pool_task, r): r for r in runs}
        for f in as_completed(futs):
            try:
                yield futs[f], f.result()
            except BrokenProcessPool as e:
                raise SimulationError(f"a worker process died ({e}); the finished runs are saved, "
                                      f"start the sweep again to fly the others") from None
            except Exception as e:  # noqa: BLE001 - e.g. a run that cannot be pickled
                yield futs[f], e
    finally:
        ex.shutdown(wait=False, cancel_futures=True)


def _dask(runs: Sequence[Run], payload: tuple[Scenario, dict[str, Any]],
          scheduler: Any, info: dict[str, Any]) -> Iterator[tuple[Run, Outcome]]:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ScenarioError("--scheduler: Dask distributed is not installed "
                            "(pip install 'flatmpc[cluster]')") from None
    own = not isinstance(scheduler, Client)
    if own:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as e:
            raise ScenarioError(f"--scheduler: cannot connect to {scheduler!r} ({e})") from None
    else:
        client = scheduler
    futs: list[Any] = []
    try:
        info["workers"] = len(client.scheduler_info().get("workers", {}))
        data = client.scatter(payload, broadcast=True, hash=False)
        futs = [client.submit(_dask_task, r, data, pure=False) for r in runs]
        by_key = {f.key: r for f, r in zip(futs, runs)}
        for f in as_completed(futs):
            r = by_key[f.key]
            if f.status == "finished":
                yield r, f.result()
            else:
                yield r, f.exception()
            f.release()
    finally:
        if futs:
            client.cancel([f for f in futs if not f.done()])
        if own:
            client.close()


# --------------------------------------------------------------------------- the sweep
@dataclass(frozen=True)
class SweepProgress:
    """State of a running sweep, passed to the progress callback after every run.

    Attributes
    ----------
    total : int
        Runs of the sweep.
    done : int
        Runs in the table (including those done before this start).
    failed : int
        Failed runs among ``done``.
    lost : int
        Runs whose worker raised an infrastructure error (not recorded, retried on restart).
    skipped : int
        Runs found done when the sweep started.
    elapsed_s : float
        Wall time since this start [s].
    eta_s : float or None
        Estimated time left [s] (from this start's rate); ``None`` before the first run.
    """

    total: int
    done: int
    failed: int
    lost: int
    skipped: int
    elapsed_s: float
    eta_s: float | None


@dataclass(frozen=True)
class SweepOutcome:
    """Summary of :func:`run_sweep`.

    Attributes
    ----------
    path : Path
        The runs table.
    total, skipped, ran, failed, lost : int
        Runs of the sweep; found done; flown now; failed (of all in the table); lost
        (worker errors, not recorded).
    wall_s : float
        Wall time of this start [s].
    backend : str
        ``"serial"``, ``"pool"`` or ``"dask"``.
    workers : int
        Local worker processes (0 for serial, the cluster's worker count for Dask).
    lost_errors : tuple of str
        The first few infrastructure errors.
    """

    path: Path
    total: int
    skipped: int
    ran: int
    failed: int
    lost: int
    wall_s: float
    backend: str
    workers: int
    lost_errors: tuple[str, ...] = ()


def default_workers() -> int:
    """All cores available to this process."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def run_sweep(spec: SweepSpec, out_dir: str | os.PathLike[str], *,
              trajectory: Trajectory | None = None, workers: int | None = None,
              scheduler: Any = None, retry_failed: bool = False,
              progress: Callable[[SweepProgress], None] | None = None) -> SweepOutcome:
    """Fly every run of ``spec`` not yet in ``out_dir/runs.csv``, appending rows as runs finish.

    Parameters
    ----------
    spec : SweepSpec
    out_dir : path
        Directory of the runs table (created if missing).
    trajectory : Trajectory, optional
        The reference (already cut to ``spec.duration_s``); default
        :func:`plan_reference`. Planned once, shipped to the workers as
        :meth:`Trajectory.to_dict`.
    workers : int, optional
        Local worker processes (default all cores); 0 flies the runs in this process.
    scheduler : str or distributed.Client, optional
        Submit the runs to this Dask scheduler address (or client) instead of the local
        pool; the scenario and reference are scattered to every worker once.
    retry_failed : bool
        Fly again the runs recorded as failed.
    progress : callable, optional
        Called with a :class:`SweepProgress` at the start and after every run.

    Returns
    -------
    SweepOutcome

    Raises
    ------
    ScenarioError
        Bad ``workers``, an unreachable scheduler, or a runs table from another version.
    SimulationError
        If a local worker process dies (the finished runs are kept).
    """
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 0):
        raise ScenarioError(f"--workers: expected an integer >= 0, got {workers!r}")
    t_start = time.perf_counter()
    traj = plan_reference(spec) if trajectory is None else trajectory
    if spec.duration_s is not None and traj.duration > spec.duration_s + 1e-6:
        raise ScenarioError(f"trajectory: {traj.duration:.1f} s long but the sweep flies "
                            f"{spec.duration_s:g} s; pass truncate_reference(trajectory, "
                            f"{spec.duration_s:g})")
    runs = expand_runs(spec, traj)
    ids = {r.run_id for r in runs}
    payload = (spec.scenario, traj.to_dict())
    table = RunTable(Path(out_dir) / "runs.csv", drop_failed=retry_failed)
    with table:
        done_ids = table.done & ids
        failed = sum(1 for r in table.rows if r["run_id"] in ids and r["status"] == "failed")
        todo = [r for r in runs if r.run_id not in done_ids]
        skipped = len(runs) - len(todo)
        n_done, lost, lost_errors = skipped, 0, []

        def report() -> None:
            if progress is None:
                return
            el = time.perf_counter() - t_start
            now = n_done - skipped + lost
            eta = None if now == 0 else el / now * (len(todo) - now)
            progress(SweepProgress(len(runs), n_done, failed, lost, skipped, el, eta))

        report()
        info: dict[str, Any] = {}
        if scheduler is not None:
            backend, nw = "dask", 0
            source = _dask(todo, payload, scheduler, info)
        elif workers == 0 or not todo:
            backend, nw = "serial", 0
            source = _serial(todo, payload)
        else:
            backend, nw = "pool", min(workers or default_workers(), len(todo))
            source = _local_pool(todo, payload, nw)
        with contextlib.closing(source):
            for run, out in source:
                if isinstance(out, BaseException):
                    lost += 1
                    if len(lost_errors) < 5:
                        lost_errors.append(f"{run.run_id}: {_one_line(out)}")
                else:
                    table.append(out)
                    n_done += 1
                    failed += out["status"] == "failed"
                report()
        nw = info.get("workers", nw)
    return SweepOutcome(table.path, len(runs), skipped, n_done - skipped, failed, lost,
                        time.perf_counter() - t_start, backend, nw, tuple(lost_errors))


def select_rows(rows: Iterable[dict[str, Any]], runs: Iterable[Run]) -> list[dict[str, Any]]:
    """The rows of ``runs`` (last row per run id), in the order of ``runs``."""
    by_id = {r["run_id"]: r for r in rows}
    return [by_id[r.run_id] for r in runs if r.run_id in by_id]
