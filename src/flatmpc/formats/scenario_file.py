"""Scenario files: TOML files (or built-in names) describing a mission, limits and settings.

A scenario file has the tables ``[mission]``, ``[limits]``, ``[controller]``,
``[planner]`` and ``[simulation]`` (all but ``[mission]`` optional) and an optional
array ``[[events]]``. Unknown keys are errors (a misspelled key must not be silently
ignored). Every error is a :class:`~flatmpc.errors.ScenarioError` whose message names
the file, the key and what was expected.

Built-in scenarios live in ``flatmpc/scenarios/*.toml``; :func:`builtin_names` lists
them and :func:`load_scenario` accepts either a path or a built-in name.

A ground station's mission file (QGroundControl ``.plan``, MAVLink WPL 110
``.waypoints`` / ``.txt``; :mod:`flatmpc.formats.missions`) is a scenario too, with the default
limits and settings; a TOML scenario can fly one with its own limits and settings through
``[mission] file = "survey.plan"`` (relative to the TOML file). The mission then carries
its geodetic origin (the file's home), and so does a TOML mission that gives ``origin =
[lat_deg, lon_deg, alt_m]`` for its local coordinates. What a mission file asks for and
flatmpc does not fly is in :attr:`Scenario.warnings`, never dropped silently.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from flatmpc.errors import ScenarioError
from flatmpc.geo import Origin
from flatmpc.planning.loiters import expand_loiters
from flatmpc.settings.profiles import profile_limits
from flatmpc.settings import (ControllerSettings, Event, Limits, Mission, MovingTarget,
                              PlannerSettings, Scenario, SimulationSettings, Wind)
from flatmpc.validate import number, points, table, vector

__all__ = ["TOML_ONLY_KEYS", "builtin_names", "load_scenario", "parse_scenario", "scenario_tables"]

# --------------------------------------------------------------------------- parsing
_MISSION_KEYS = {"start", "start_heading", "start_airspeed", "waypoints", "file", "origin",
                 "hold_s", "floor_m"}
_LIMIT_KEYS = {"profile", "airspeed", "bank", "airspeed_rate", "bank_rate", "climb_rate",
               "sink_rate", "vertical_accel"}
_SIM_KEYS = {"wind", "wind_speed", "wind_from_deg", "plant", "aircraft", "gusts", "seed", "margin_s",
             "path_start", "path_start_heading", "noise_std", "delay_steps", "nan_rate",
             "outlier_rate"}
_EVENT_KEYS = {"at", "waypoints"}
_TARGET_KEYS = {"times", "positions", "replan_period"}
_TOP_KEYS = {"name", "mission", "limits", "controller", "planner", "simulation", "events",
             "moving_target"}

#: The keys of a scenario file that are not a field of the settings dataclass of their
#: table, with their type and meaning (the fields' own are in the dataclasses' docstrings).
TOML_ONLY_KEYS: dict[str, tuple[str, str]] = {
    "mission.file": ("str", "A mission file (QGroundControl `.plan`, MAVLink `.waypoints` / "
                     "`.txt`), relative to the TOML file, instead of `start` and `waypoints`."),
    "mission.origin": ("[lat_deg, lon_deg, alt_m]", "The geodetic origin of the local frame "
                       "(north, east, up) of `start` and `waypoints`."),
    "mission.hold_s": ("float", "How long a mission file's NAV_LOITER_UNLIM is held [s] "
                       "(default one turn); only with `file`."),
    "mission.floor_m": ("float", "Warn of every waypoint below this altitude [m]."),
    "limits.profile": ("str", "A named limit set (`flatmpc.settings.profiles.PROFILES`); the "
                       "table's other keys override it key by key."),
    "limits.airspeed": ("[min, max]", "Airspeed range [m/s], `0 < min <= max` "
                        "(`Limits.airspeed_min`, `Limits.airspeed_max`)."),
    "simulation.wind_speed": ("float", "Steady wind speed [m/s], with `wind_from_deg`, "
                              "instead of `wind`."),
    "simulation.wind_from_deg": ("float", "The direction the steady wind blows from [deg], "
                                 "clockwise from north (meteorological)."),
    "events.at": ("float", "Time of a replanning event [s]."),
    "events.waypoints": ("[[x, y, h], ...]", "The waypoints flown from that time on."),
    "moving_target.times": ("[float, ...]", "Times of the target's positions [s]."),
    "moving_target.positions": ("[[x, y, h], ...]", "The target's positions at those times."),
    "moving_target.replan_period": ("float", "Period of the replanning toward the target [s] "
                                    "(default 10)."),
}


def scenario_tables() -> dict[str, tuple[frozenset[str], type | None]]:
    """The tables of a scenario file: ``name -> (keys, settings dataclass or None)``
    (what :func:`parse_scenario` accepts; a key is a field of the dataclass unless it is
    in :data:`TOML_ONLY_KEYS`)."""
    return {"mission": (frozenset(_MISSION_KEYS), Mission),
            "limits": (frozenset(_LIMIT_KEYS), Limits),
            "controller": (frozenset(f.name for f in fields(ControllerSettings)),
                           ControllerSettings),
            "planner": (frozenset(f.name for f in fields(PlannerSettings)), PlannerSettings),
            "simulation": (frozenset(_SIM_KEYS), SimulationSettings),
            "events": (frozenset(_EVENT_KEYS), None),
            "moving_target": (frozenset(_TARGET_KEYS), None)}


def _dataclass_from(cls: type, where: str, values: Mapping[str, Any]) -> Any:
    names = {f.name for f in fields(cls)}
    table(where, values, names)
    kwargs = {k: (tuple(v) if isinstance(v, list) else v) for k, v in values.items()}
    return cls(**kwargs)


def _file_mission(m: Mapping[str, Any], base_dir: Path | None) -> tuple[Mission, Any]:
    """The mission of ``[mission] file = ...`` and its :class:`~flatmpc.formats.missions.MissionFile`."""
    from flatmpc.formats.missions import read_mission_file

    for k in ("start", "waypoints"):
        if k in m:
            raise ScenarioError(f"mission.{k}: give either 'file' or 'start' and 'waypoints', not both")
    f = m["file"]
    if not isinstance(f, str) or not f:
        raise ScenarioError(f"mission.file: expected the path of a mission file, got {f!r}")
    given = Origin.from_sequence(m["origin"], "mission.origin") if "origin" in m else None
    path = Path(f) if base_dir is None or Path(f).is_absolute() else base_dir / f
    try:
        mf = read_mission_file(path, given)
    except ScenarioError as e:
        raise ScenarioError(f"mission.file: {e}") from None
    return Mission(mf.start, mf.waypoints, m.get("start_heading"), m.get("start_airspeed"),
                   mf.labels), mf


def _file_cruise_speed(mf: Any, limits: Limits) -> tuple[float | None, str | None]:
    """A mission file's commanded speed within ``limits.airspeed``, and a note if clipped."""
    v = mf.cruise_speed
    if v is None:
        return None, None
    c = min(max(v, limits.airspeed_min), limits.airspeed_max)
    if c == v:
        return v, None
    return c, (f"commanded speed {v:g} m/s outside limits.airspeed [{limits.airspeed_min:g}, "
               f"{limits.airspeed_max:g}]: cruise speed {c:g} m/s")


def parse_scenario(data: Mapping[str, Any], name: str = "scenario", source: str = "<api>",
                   base_dir: str | Path | None = None, profile: str | None = None) -> Scenario:
    """Build a :class:`Scenario` from a parsed TOML mapping (errors name ``source``).

    ``base_dir`` is where a relative ``[mission] file`` is looked for (default: the
    working directory); :func:`load_scenario` passes the TOML file's directory.
    ``profile`` (a name of :data:`~flatmpc.settings.profiles.PROFILES`) replaces the
    file's ``[limits] profile``; the file's other ``[limits]`` keys still override it.
    """
    try:
        table("top level", data, _TOP_KEYS)
        if "mission" not in data:
            raise ScenarioError("[mission]: missing table (needs 'start' and 'waypoints', or 'file')")
        m = table("mission", data["mission"], _MISSION_KEYS)
        mfile = None
        origin = None
        if "file" in m:
            mission, mfile = _file_mission(m, None if base_dir is None else Path(base_dir))
            origin = mfile.origin
        else:
            if "hold_s" in m:
                raise ScenarioError("mission.hold_s: only for a mission file (how long its "
                                    "NAV_LOITER_UNLIM is held)")
            for k in ("start", "waypoints"):
                if k not in m:
                    raise ScenarioError(f"mission.{k}: missing key")
            start = vector("mission.start", m["start"], (2, 3))
            wps = points("mission.waypoints", m["waypoints"])
            mission = Mission(start, wps, m.get("start_heading"), m.get("start_airspeed"))
            if "origin" in m:
                origin = Origin.from_sequence(m["origin"], "mission.origin")

        lt = table("limits", data.get("limits", {}), _LIMIT_KEYS)
        lk: dict[str, float] = {}
        if profile is not None or "profile" in lt:
            base = (profile_limits(profile, "--profile") if profile is not None
                    else profile_limits(lt["profile"]))
            lk = {f.name: getattr(base, f.name) for f in fields(Limits)}
        if "airspeed" in lt:
            a = vector("limits.airspeed", lt["airspeed"], 2)
            lk["airspeed_min"], lk["airspeed_max"] = float(a[0]), float(a[1])
        for k in ("bank", "airspeed_rate", "bank_rate", "climb_rate", "sink_rate", "vertical_accel"):
            if k in lt:
                lk[k] = number(f"limits.{k}", lt[k])
        limits = Limits(**lk)

        controller = _dataclass_from(ControllerSettings, "controller", data.get("controller", {}))
        planner = _dataclass_from(PlannerSettings, "planner", data.get("planner", {}))
        warnings: tuple[str, ...] = ()
        if mfile is not None:
            # the file's commanded speed, unless the scenario gives planner.cruise_speed
            speed, note = _file_cruise_speed(mfile, limits)
            if speed is not None and "cruise_speed" not in data.get("planner", {}):
                planner = replace(planner, cruise_speed=speed)
            notes = list(mfile.notes) + ([note] if note and planner.cruise_speed == speed else [])
            hold = (number("mission.hold_s", m["hold_s"], lo=0.0, lo_open=True)
                    if "hold_s" in m else None)
            mission, loiter_notes = expand_loiters(mission, mfile.loiters, limits,
                                                   planner.cruise_speed, hold)
            notes += loiter_notes
            if notes:
                warnings = (f"{Path(mfile.source).name}: {'; '.join(notes)}",)
        if "floor_m" in m:
            floor = number("mission.floor_m", m["floor_m"])
            low = [f"{mission.point_name(i + 1)} at {h:.0f} m"
                   for i, h in enumerate(mission.waypoints[:, 2]) if h < floor]
            if low:
                from flatmpc.formats.missions import short_list

                warnings += (f"waypoints below mission.floor_m = {floor:g} m: "
                             f"{short_list(low)}",)

        st = dict(table("simulation", data.get("simulation", {}), _SIM_KEYS))
        wind = Wind()
        if "wind" in st and ("wind_speed" in st or "wind_from_deg" in st):
            raise ScenarioError("simulation.wind: give either 'wind' = [dx, dy] or 'wind_speed' and "
                                "'wind_from_deg', not both")
        if "wind" in st:
            w = vector("simulation.wind", st.pop("wind"), 2)
            wind = Wind(float(w[0]), float(w[1]))
        elif "wind_speed" in st or "wind_from_deg" in st:
            sp = number("simulation.wind_speed", st.pop("wind_speed", 0.0), lo=0.0)
            fr = number("simulation.wind_from_deg", st.pop("wind_from_deg", 0.0))
            wind = Wind.from_meteo(sp, math.radians(fr))
        if "path_start" in st:
            st["path_start"] = vector("simulation.path_start", st["path_start"], 3)
        sim = SimulationSettings(wind=wind, **st)
        if wind.speed >= limits.airspeed_min:
            raise ScenarioError(
                f"simulation.wind: speed {wind.speed:.2f} m/s must be below the minimum airspeed "
                f"{limits.airspeed_min} m/s, or the vehicle cannot make headway")

        evs = data.get("events", [])
        if not isinstance(evs, list):
            raise ScenarioError(f"[[events]]: expected an array of tables, got {evs!r}")
        events = []
        for i, ev in enumerate(evs):
            e = table(f"events[{i}]", ev, _EVENT_KEYS)
            if "at" not in e or "waypoints" not in e:
                raise ScenarioError(f"events[{i}]: expected keys 'at' and 'waypoints'")
            w = points(f"events[{i}].waypoints", e["waypoints"])
            w[np.isnan(w[:, 2]), 2] = mission.start[2]
            events.append(Event(number(f"events[{i}].at", e["at"], lo=0.0), w))
        target = None
        if "moving_target" in data:
            mtab = table("moving_target", data["moving_target"], _TARGET_KEYS)
            for k in ("times", "positions"):
                if k not in mtab:
                    raise ScenarioError(f"moving_target.{k}: missing key")
            if not isinstance(mtab["times"], list):
                raise ScenarioError(f"moving_target.times: expected a list of times, got {mtab['times']!r}")
            times = np.array([number(f"moving_target.times[{i}]", v) for i, v in enumerate(mtab["times"])])
            pos = points("moving_target.positions", mtab["positions"])
            pos[np.isnan(pos[:, 2]), 2] = mission.start[2]
            target = MovingTarget(times, pos, number("moving_target.replan_period",
                                                   mtab.get("replan_period", 10.0), lo=0.0, lo_open=True))
        nm = data.get("name", name)
        if not isinstance(nm, str):
            raise ScenarioError(f"name: expected a string, got {nm!r}")
        return Scenario(nm, mission, limits, controller, planner, sim,
                        tuple(sorted(events, key=lambda e: e.at)), source, target, origin, warnings)
    except ScenarioError as e:
        raise ScenarioError(f"{source}: {e}") from None
    except TypeError as e:  # wrong value types reaching a dataclass
        raise ScenarioError(f"{source}: {e}") from None


def builtin_names() -> list[str]:
    """Names of the built-in scenarios (``paper``, ``paper-literal``, ...)."""
    root = resources.files("flatmpc") / "scenarios"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def load_scenario(spec: str | Path, profile: str | None = None) -> Scenario:
    """Load a scenario from a TOML path, a mission file or a built-in name.

    A path ending in ``.plan``, ``.waypoints`` or ``.txt`` is a mission file
    (:mod:`flatmpc.formats.missions`) flown with the default limits and settings (its
    DO_CHANGE_SPEED as the planner's cruise speed); its name is the file's stem.
    ``profile`` names the vehicle profile (:mod:`flatmpc.settings.profiles`) whose
    limits replace the default ones (a TOML scenario's own ``[limits]`` keys still
    override it key by key).

    Raises
    ------
    ScenarioError
        If the file cannot be read or parsed, or a key is missing, misspelled or invalid.
    """
    from flatmpc.formats.missions import MISSION_SUFFIXES

    spec_s = str(spec)
    path = Path(spec_s)
    if path.suffix.lower() in MISSION_SUFFIXES:
        return _from_mission_file(path, spec_s, profile)
    if not spec_s.endswith(".toml") and not path.is_file():
        # a built-in name is the built-in even where a directory of that name (e.g. an
        # output directory "paper/") sits in the working directory
        if path.is_dir() and spec_s not in builtin_names():
            raise ScenarioError(f"scenario {spec_s!r}: is a directory, not a scenario file")
        if spec_s in builtin_names():
            text = (resources.files("flatmpc") / "scenarios" / f"{spec_s}.toml").read_text()
            src = f"built-in scenario '{spec_s}'"
            return parse_scenario(_loads(text, src), spec_s, src, profile=profile)
        raise ScenarioError(f"scenario {spec_s!r}: no such file, and not a built-in scenario "
                            f"(built-ins: {', '.join(builtin_names())})")
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ScenarioError(f"{spec_s}: cannot read the scenario file ({e.strerror})") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"{spec_s}: not a UTF-8 text file") from None
    return parse_scenario(_loads(text, spec_s), path.stem, spec_s, path.parent, profile)


def _from_mission_file(path: Path, spec: str, profile: str | None = None) -> Scenario:
    from flatmpc.formats.missions import read_mission_file

    mf = read_mission_file(path)
    limits = Limits() if profile is None else profile_limits(profile, "--profile")
    speed, note = _file_cruise_speed(mf, limits)
    mission, loiter_notes = expand_loiters(Mission(mf.start, mf.waypoints, labels=mf.labels),
                                           mf.loiters, limits, speed)
    notes = list(mf.notes) + ([note] if note else []) + loiter_notes
    warnings = (f"{path.name}: {'; '.join(notes)}",) if notes else ()
    return Scenario(path.stem, mission, limits,
                    planner=PlannerSettings(cruise_speed=speed), source=spec, origin=mf.origin,
                    warnings=warnings)


def _loads(text: str, src: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{src}: not valid TOML ({e})") from None
