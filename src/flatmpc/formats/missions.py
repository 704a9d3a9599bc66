"""Mission files of ground control stations: QGroundControl ``.plan`` and MAVLink WPL 110.

:func:`read_mission_file` reads either and returns a :class:`MissionFile`: the home
position (the local frame's origin unless another is given), the start and the waypoints
in flatmpc's local frame (north, east, altitude above the origin; :mod:`flatmpc.geo`), a
cruise speed if the file commands one, and the notes on what was not flown as written.

Formats
-------
``.plan``
    QGroundControl's JSON plan: ``mission.plannedHomePosition`` ``[lat, lon, alt AMSL]``
    and ``mission.items``, each a ``SimpleItem`` (``command``, ``frame``, ``params``: the
    seven MAVLink ``MISSION_ITEM`` parameters, ``null`` for NaN) or a ``ComplexItem``; a
    survey or corridor scan is read through the mission items it stores
    (``TransectStyleComplexItem.Items``), not re-generated from its polygon.
``.waypoints`` / ``.txt``
    MAVLink's text format (Mission Planner, QGroundControl's export): a ``QGC WPL 110``
    header, then one tab-separated row per item, ``index current frame command p1 p2 p3
    p4 lat lon alt autocontinue``; row 0 is the home position.

Both are read as the autopilots' own tools read them: ``#`` comment lines and blank lines
in WPL are skipped and a non-sequential index is renumbered in file order (pymavlink);
``//`` and ``/* */`` comments in a ``.plan`` are skipped (MAVSDK); an item whose
``params[6]`` is null takes its ``Altitude`` in its ``AltitudeMode`` (QGroundControl
writes null where it could not compute the AMSL altitude of its "calculated above
terrain" mode 3, which is then taken as relative to home, like frame 10). Commands are
named by MAVLink's names, from pymavlink's definitions (:func:`command_name`).

What is flown
-------------
- NAV_WAYPOINT (16), NAV_SPLINE_WAYPOINT (82) and NAV_ARC_WAYPOINT (36, to its end
  point) are waypoints; the loiters NAV_LOITER_UNLIM (17), NAV_LOITER_TURNS (18),
  NAV_LOITER_TIME (19) and NAV_LOITER_TO_ALT (31) are read at their centre with their
  turns, time, radius and direction (:attr:`MissionFile.loiters`); a scenario flies them
  as circles (:mod:`flatmpc.planning.loiters`). NAV_LOITER_UNLIM ends the mission after
  one turn (the autopilot would hold there; warned). A navigation item at 0°, 0° is ArduPilot's "here": the point
  before it (or home), with a warning.
- NAV_VTOL_TAKEOFF (84) reads as NAV_TAKEOFF without a position (a VTOL climbs where it
  stands; ArduPilot ignores the item's latitude and longitude), NAV_VTOL_LAND (85) as
  NAV_LAND; DO_LAND_START (189) marks a place and flies nothing (no warning).
- DO_JUMP (177) is unrolled: ``param1`` is the target's sequence number (a WPL row, a
  ``.plan`` item's ``doJumpId``), ``param2`` the repeat count; a jump repeated forever
  (−1) flies its loop twice; the mission is cut at :data:`MAX_UNROLLED_ITEMS` items; each
  with a warning.
- A waypoint farther than :data:`MAX_DISTANCE_FROM_HOME_M` from home is an error naming
  its item (a mistyped or antipodal point); one below the home altitude is a warning.
- The mission **starts in flight**, as a fixed-wing mission does once it is airborne: at
  the home position, at the altitude of NAV_TAKEOFF (22) (or, without a takeoff, of the
  first waypoint), heading toward the first waypoint. A takeoff item with a position of
  its own (QGroundControl's fixed-wing climb-out point) is a waypoint at the takeoff
  altitude; one at the home position merges into the start.
- NAV_RETURN_TO_LAUNCH (20) is the home position as the final waypoint, at the altitude of
  the point before it (the autopilot's own return altitude is a parameter, not in the
  file). NAV_LAND (21) is the last point, at its position and altitude; a LAND without a
  position (0, 0) ends the mission at the point before it. Items after either are not
  flown (named in the warning).
- DO_CHANGE_SPEED (178) with an airspeed or ground speed (``param1`` 0 or 1; the ground
  speed taken as the airspeed, as in calm air) and ``param2`` > 0 sets the
  :attr:`MissionFile.cruise_speed`. The planner flies one cruise speed: with several, the
  one commanded over the longest part of the mission's path (ties: the earlier); the
  others are named in the warning.
- Every other command (camera, servo, delay, ROI, ...) is not flown and named in the
  warning.

Altitudes
---------
Relative to home: MAV_FRAME_GLOBAL_RELATIVE_ALT (3, and its ``_INT`` twin 6) as given;
MAV_FRAME_GLOBAL (0, and 5) is above mean sea level: the home's altitude is subtracted
(the home's is AMSL in both formats). Terrain-relative altitudes (MAV_FRAME_GLOBAL_TERRAIN_ALT,
10 and 11) are not supported, flatmpc has no terrain model: they are taken as relative to
home, and the warning names the items. Any other frame on a position item is an error.

Writing
-------
:func:`plan_from_trajectory` turns a planned reference into a ``.plan`` of dense waypoints
(every :data:`EXPORT_SPACING_M` along the path and at each mission waypoint, with speed
changes) for an autopilot that cannot fly a spline (``flatmpc trajectory --export-plan``).

Consecutive points less than :data:`MERGE_RADIUS_M` apart horizontally are one point (at
the later one's altitude); the warning names them. Every problem of a malformed file is a
:class:`~flatmpc.errors.ScenarioError` of one line naming the file and the item, e.g.
``survey.plan: mission.items[3]: params[4]: expected a latitude in [-90, 90], got 123.0``.
"""

from __future__ import annotations

import functools
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from flatmpc.errors import ScenarioError
from flatmpc.geo import Origin, to_local
from flatmpc.planning.loiters import Loiter

__all__ = ["MissionFile", "read_mission_file", "parse_plan", "parse_wpl", "MISSION_SUFFIXES",
           "MERGE_RADIUS_M", "COMMAND_NAMES", "command_name", "plan_from_trajectory",
           "write_plan", "EXPORT_SPACING_M", "MAX_DISTANCE_FROM_HOME_M", "MAX_UNROLLED_ITEMS"]

#: File name endings read as mission files (anything else is a TOML scenario).
MISSION_SUFFIXES = (".plan", ".waypoints", ".txt")

#: Consecutive points closer than this horizontally are merged [m]: an autopilot's
#: acceptance radius is at least this (PX4's NAV_ACC_RAD defaults to 10 m), and a
#: fixed-wing cannot fly a leg this short.
MERGE_RADIUS_M = 10.0

#: MAVLink MAV_CMD numbers → names where pymavlink's definitions cannot be read (the
#: messages take pymavlink's, :func:`command_name`).
COMMAND_NAMES = {
    16: "NAV_WAYPOINT", 17: "NAV_LOITER_UNLIM", 18: "NAV_LOITER_TURNS", 19: "NAV_LOITER_TIME",
    20: "NAV_RETURN_TO_LAUNCH", 21: "NAV_LAND", 22: "NAV_TAKEOFF", 30: "NAV_CONTINUE_AND_CHANGE_ALT",
    31: "NAV_LOITER_TO_ALT", 80: "NAV_ROI", 82: "NAV_SPLINE_WAYPOINT", 84: "NAV_VTOL_TAKEOFF",
    85: "NAV_VTOL_LAND", 92: "NAV_GUIDED_ENABLE", 93: "NAV_DELAY", 94: "NAV_PAYLOAD_PLACE",
    112: "CONDITION_DELAY", 113: "CONDITION_CHANGE_ALT", 114: "CONDITION_DISTANCE",
    115: "CONDITION_YAW", 177: "DO_JUMP", 178: "DO_CHANGE_SPEED", 179: "DO_SET_HOME",
    181: "DO_SET_RELAY", 183: "DO_SET_SERVO", 189: "DO_LAND_START", 195: "DO_SET_ROI_LOCATION",
    197: "DO_SET_ROI_NONE", 200: "DO_CONTROL_VIDEO", 201: "DO_SET_ROI", 203: "DO_DIGICAM_CONTROL",
    205: "DO_MOUNT_CONTROL", 206: "DO_SET_CAM_TRIGG_DIST", 211: "DO_GRIPPER",
    530: "SET_CAMERA_MODE", 2000: "IMAGE_START_CAPTURE", 2001: "IMAGE_STOP_CAPTURE",
    2500: "VIDEO_START_CAPTURE", 2501: "VIDEO_STOP_CAPTURE", 3000: "DO_VTOL_TRANSITION",
}

_WAYPOINTS = {16, 82, 36}          # NAV_WAYPOINT, NAV_SPLINE_WAYPOINT, NAV_ARC_WAYPOINT
_LOITERS = {17, 18, 19, 31}
_TAKEOFF, _RTL, _LAND, _SPEED = 22, 20, 21, 178
_VTOL_TAKEOFF, _VTOL_LAND, _LAND_START, _JUMP, _LOITER_UNLIM = 84, 85, 189, 177, 17
#: Items that mark a place in the mission and fly nothing themselves (no note).
_MARKERS = {_LAND_START}
#: A waypoint farther than this from home is refused [m] (an antipodal or mistyped point).
MAX_DISTANCE_FROM_HOME_M = 200_000.0
_EARTH_RADIUS_M = 6_371_008.8       # the mean radius (IUGG), for that guard
#: DO_JUMP is unrolled up to this many mission items in all (a very long loop is cut
#: there, with a warning); a jump repeated forever flies its loop once more.
MAX_UNROLLED_ITEMS = 1000
_FRAMES_AMSL = {0, 5}
_FRAMES_RELATIVE = {3, 6}
_FRAMES_TERRAIN = {10, 11}
_FRAME_NAMES = {0: "GLOBAL", 1: "LOCAL_NED", 2: "MISSION", 3: "GLOBAL_RELATIVE_ALT",
                4: "LOCAL_ENU", 5: "GLOBAL_INT", 6: "GLOBAL_RELATIVE_ALT_INT", 7: "LOCAL_OFFSET_NED",
                8: "BODY_NED", 9: "BODY_OFFSET_NED", 10: "GLOBAL_TERRAIN_ALT",
                11: "GLOBAL_TERRAIN_ALT_INT"}


@functools.lru_cache(maxsize=1)
def _mavlink_commands() -> dict[int, str]:
    """MAV_CMD number → name from pymavlink's ArduPilot dialect (which includes the common
    set), without the ``MAV_CMD_`` prefix."""
    try:
        from pymavlink.dialects.v20 import ardupilotmega
    except ImportError:                                  # pragma: no cover
        return dict(COMMAND_NAMES)
    return {int(k): e.name.removeprefix("MAV_CMD_") for k, e in ardupilotmega.enums["MAV_CMD"].items()
            if not e.name.endswith("ENUM_END")}


def command_name(c: int) -> str:
    """The MAVLink name of MAV_CMD ``c`` (``"NAV_WAYPOINT"``), or ``"MAV_CMD <c>"`` for a
    number MAVLink does not define."""
    return _mavlink_commands().get(c) or COMMAND_NAMES.get(c) or f"MAV_CMD {c}"


def _cmd(c: int) -> str:
    name = command_name(c)
    return name if name.startswith("MAV_CMD ") else f"{name} ({c})"


@dataclass(frozen=True)
class MissionFile:
    """A mission read from a ground-station file, in flatmpc's local frame.

    Attributes
    ----------
    source : str
        The file (as given), for messages.
    home : Origin
        The file's home position (latitude, longitude, altitude AMSL).
    origin : Origin
        The local frame's origin: ``home`` unless another was asked for.
    start : ndarray (3,)
        Where the mission starts, ``(north, east, altitude)`` [m] (see the module notes).
    waypoints : ndarray (n_wp, 3)
        The waypoints in order, ``(north, east, altitude)`` [m].
    labels : tuple of str
        The item each waypoint comes from (``"mission.items[3]"``, ``"row 4"``, ``"home"``).
    cruise_speed : float or None
        The commanded speed [m/s] (DO_CHANGE_SPEED), or ``None``.
    notes : tuple of str
        What was not flown as written (unsupported items, terrain frames, merged points,
        other speeds); :meth:`warning` joins them into one line.
    loiters : tuple of Loiter
        The loiter items, each at its centre among ``waypoints``
        (:func:`flatmpc.planning.loiters.expand_loiters` turns them into circles).
    """

    source: str
    home: Origin
    origin: Origin
    start: np.ndarray
    waypoints: np.ndarray
    labels: tuple[str, ...]
    cruise_speed: float | None
    notes: tuple[str, ...]
    loiters: tuple[Loiter, ...] = ()

    def warning(self) -> str | None:
        """All notes as one line ``"<file>: <note>; <note>"``, or ``None`` without notes."""
        return f"{Path(self.source).name}: {'; '.join(self.notes)}" if self.notes else None


@dataclass(frozen=True)
class _Item:
    where: str
    command: int
    frame: int
    params: tuple[float, ...]   # seven, NaN for null
    seq: int = -1               # the mission sequence number (DO_JUMP's target)
    alt_mode: int | None = None  # a .plan item's AltitudeMode
    alt: float = math.nan       # and its Altitude (for params[6] null)


# --------------------------------------------------------------------------- reading
def read_mission_file(path: str | Path, origin: Origin | None = None) -> MissionFile:
    """Read a ``.plan`` or a WPL 110 ``.waypoints`` / ``.txt`` file.

    Parameters
    ----------
    path : str or Path
        The file; its ending selects the format (:data:`MISSION_SUFFIXES`).
    origin : Origin, optional
        Origin of the local frame (default: the file's home position).

    Raises
    ------
    ScenarioError
        The file cannot be read, or is malformed (the message names the file and the item).
    """
    p = Path(path)
    src = str(path)
    if p.suffix.lower() not in MISSION_SUFFIXES:
        raise ScenarioError(f"{src}: expected a mission file ending in "
                            f"{', '.join(MISSION_SUFFIXES)}")
    try:
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ScenarioError(f"{src}: no such mission file") from None
    except OSError as e:
        raise ScenarioError(f"{src}: cannot read the mission file ({e.strerror})") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"{src}: not a UTF-8 text file") from None
    if p.suffix.lower() == ".plan":
        try:
            data = json.loads(_strip_json_comments(text))
        except json.JSONDecodeError as e:
            raise ScenarioError(f"{src}: not valid JSON ({e.msg} at line {e.lineno} "
                                f"column {e.colno})") from None
        return parse_plan(data, src, origin)
    return parse_wpl(text, src, origin)


def parse_plan(data: Any, source: str = "<plan>", origin: Origin | None = None) -> MissionFile:
    """A :class:`MissionFile` from a parsed QGroundControl ``.plan`` (JSON) mapping."""
    name = Path(source).name
    try:
        if not isinstance(data, Mapping) or data.get("fileType") != "Plan":
            got = data.get("fileType") if isinstance(data, Mapping) else type(data).__name__
            raise ScenarioError(f"fileType: expected 'Plan' (a QGroundControl plan), got {got!r}")
        mission = data.get("mission")
        if mission is None:
            raise ScenarioError("the plan has no mission (no 'mission' object): nothing to fly")
        if not isinstance(mission, Mapping):
            raise ScenarioError(f"mission: expected an object with 'items' and "
                                f"'plannedHomePosition', got {type(mission).__name__}")
        home_v = mission.get("plannedHomePosition")
        if not isinstance(home_v, list) or len(home_v) != 3:
            raise ScenarioError(f"mission.plannedHomePosition: expected [lat, lon, alt], got {home_v!r}")
        home = _home("mission.plannedHomePosition", home_v[0], home_v[1], home_v[2])
        raw = mission.get("items")
        if not isinstance(raw, list):
            raise ScenarioError(f"mission.items: expected a list of mission items, got {raw!r}")
        items: list[_Item] = []
        notes = _Notes()
        for i, it in enumerate(raw):
            where = f"mission.items[{i}]"
            if not isinstance(it, Mapping):
                raise ScenarioError(f"{where}: expected an object, got {it!r}")
            kind = it.get("type")
            if kind == "SimpleItem":
                items.append(_simple(where, it, len(items) + 1))
            elif kind == "ComplexItem":
                ts = it.get("TransectStyleComplexItem")
                sub = ts.get("Items") if isinstance(ts, Mapping) else None
                if sub is None:
                    notes.add("not flown", f"ComplexItem {it.get('complexItemType')!r} "
                                           f"(it stores no mission items)", where)
                    continue
                if not isinstance(sub, list):
                    raise ScenarioError(f"{where}.TransectStyleComplexItem.Items: expected a list "
                                        f"of mission items, got {sub!r}")
                for j, s in enumerate(sub):
                    w2 = f"{where}.TransectStyleComplexItem.Items[{j}]"
                    if not isinstance(s, Mapping) or s.get("type", "SimpleItem") != "SimpleItem":
                        raise ScenarioError(f"{w2}: expected a SimpleItem, got {s!r}"[:300])
                    items.append(_simple(w2, s, len(items) + 1))
            else:
                raise ScenarioError(f"{where}.type: expected 'SimpleItem' or 'ComplexItem', got {kind!r}")
        return _build(source, home, origin, items, notes)
    except ScenarioError as e:
        raise ScenarioError(f"{name}: {e}") from None


def parse_wpl(text: str, source: str = "<waypoints>", origin: Origin | None = None) -> MissionFile:
    """A :class:`MissionFile` from the text of a MAVLink WPL 110 file (row 0: home)."""
    name = Path(source).name
    try:
        lines = [(k + 1, ln.strip()) for k, ln in enumerate(text.splitlines())]
        lines = [(k, ln) for k, ln in lines if ln and not ln.startswith("#")]   # as pymavlink
        if not lines or lines[0][1].split() != ["QGC", "WPL", "110"]:
            first = lines[0][1][:40] if lines else ""
            raise ScenarioError(f"line 1: expected the header 'QGC WPL 110', got {first!r}")
        rows: list[tuple[str, int, int, tuple[float, ...]]] = []
        notes = _Notes()
        for k, ln in lines[1:]:
            f = ln.split()
            where = f"line {k}"
            if len(f) != 12:
                raise ScenarioError(f"{where}: expected 12 fields (index current frame command "
                                    f"p1 p2 p3 p4 lat lon alt autocontinue), got {len(f)}")
            try:
                idx, frame, command = int(f[0]), int(f[2]), int(f[3])
                vals = tuple(float(v) for v in f[4:11])
            except ValueError:
                raise ScenarioError(f"{where}: expected integers and numbers, got {ln!r}"[:300]) from None
            if idx != len(rows):        # pymavlink renumbers the items in file order
                notes.add("items renumbered in file order (as pymavlink reads them)",
                          f"{where} (index {idx}, read as row {len(rows)})")
            rows.append((f"row {len(rows)}", frame, command, vals))
        if not rows:
            raise ScenarioError("no home row (row 0) and no mission items")
        hw, _, _, hp = rows[0]
        home = _home(hw, hp[4], hp[5], hp[6])
        items = [_Item(w, c, fr, p, seq) for seq, (w, fr, c, p) in enumerate(rows[1:], start=1)]
        return _build(source, home, origin, items, notes)
    except ScenarioError as e:
        raise ScenarioError(f"{name}: {e}") from None


def _home(where: str, lat: Any, lon: Any, alt: Any) -> Origin:
    for k, v in (("lat", lat), ("lon", lon), ("alt", alt)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ScenarioError(f"{where}: expected a finite {k}, got {v!r}")
    if lat == 0 and lon == 0:
        raise ScenarioError(f"{where}: the home position is 0°, 0° (not set)")
    try:
        return Origin(float(lat), float(lon), float(alt))
    except ScenarioError as e:
        raise ScenarioError(f"{where}: {str(e).removeprefix('origin.')}") from None


def _strip_json_comments(text: str) -> str:
    """``text`` without ``//`` and ``/* */`` comments outside strings (PX4's and MAVSDK's
    plans carry them; MAVSDK's JSON reader accepts them)."""
    if "/" not in text:
        return text
    return re.sub(r'("(?:\\.|[^"\\])*")|//[^\n]*|/\*.*?\*/',
                  lambda m: m.group(1) or "", text, flags=re.S)


def _simple(where: str, it: Mapping[str, Any], seq: int = -1) -> _Item:
    cmd, frame, params = it.get("command"), it.get("frame", 2), it.get("params")
    if isinstance(cmd, bool) or not isinstance(cmd, int):
        raise ScenarioError(f"{where}.command: expected a MAV_CMD number, got {cmd!r}")
    if isinstance(frame, bool) or not isinstance(frame, int):
        raise ScenarioError(f"{where}.frame: expected a MAV_FRAME number, got {frame!r}")
    if not isinstance(params, list) or len(params) != 7:
        raise ScenarioError(f"{where}.params: expected 7 parameters, got {params!r}")
    vals = []
    for k, v in enumerate(params):
        if v is None:
            vals.append(math.nan)
        elif isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ScenarioError(f"{where}.params[{k}]: expected a number or null, got {v!r}")
        else:
            vals.append(float(v))
    jid = it.get("doJumpId")
    if isinstance(jid, int) and not isinstance(jid, bool):
        seq = jid
    mode, alt = it.get("AltitudeMode"), it.get("Altitude")
    return _Item(where, cmd, frame, tuple(vals), seq,
                 mode if isinstance(mode, int) and not isinstance(mode, bool) else None,
                 float(alt) if isinstance(alt, (int, float)) and not isinstance(alt, bool)
                 else math.nan)


# --------------------------------------------------------------------------- building
class _Notes:
    """Notes grouped by kind, then by what, each with the items it concerns, in order."""

    def __init__(self) -> None:
        self._d: dict[str, dict[str, list[str]]] = {}

    def add(self, kind: str, what: str, where: str | None = None) -> None:
        wheres = self._d.setdefault(kind, {}).setdefault(what, [])
        if where is not None:
            wheres.append(where)

    def lines(self) -> list[str]:
        return [f"{kind}: " + ", ".join(f"{what} at {short_list(w)}" if w else what
                                        for what, w in whats.items())
                for kind, whats in self._d.items()]


def short_list(wheres: Sequence[str], n: int = 6) -> str:
    """The first ``n`` of ``wheres`` joined by commas, and how many more (for warnings)."""
    return ", ".join(wheres[:n]) + (f" and {len(wheres) - n} more" if len(wheres) > n else "")


def _altitude(it: _Item, alt: float, home: Origin, notes: _Notes) -> float:
    """Altitude AMSL [m] of ``alt`` given in the frame of ``it`` (see the module notes)."""
    if not math.isfinite(alt) and it.alt_mode is not None and math.isfinite(it.alt):
        # QGroundControl leaves params[6] null where it could not compute an AMSL
        # altitude from terrain data: its own "Altitude" in the item's AltitudeMode
        if it.alt_mode == 2:
            return it.alt
        if it.alt_mode in (3, 4):
            notes.add("terrain-relative altitudes (QGroundControl's AltitudeMode 3/4, no "
                      "terrain data in the file) taken as relative to home", _cmd(it.command),
                      it.where)
            return home.alt_m + it.alt
        if it.alt_mode == 1:
            return home.alt_m + it.alt
    if not math.isfinite(alt):
        what = "null" if math.isnan(alt) else f"{alt}"
        raise ScenarioError(f"{it.where}: params[6]: expected an altitude, got {what}")
    if it.frame in _FRAMES_AMSL:
        return alt
    if it.frame in _FRAMES_TERRAIN:
        notes.add("terrain-relative altitudes (frame 10/11) taken as relative to home (no "
                  "terrain model)", _cmd(it.command), it.where)
    elif it.frame not in _FRAMES_RELATIVE:
        raise ScenarioError(
            f"{it.where}: frame {it.frame} ({_FRAME_NAMES.get(it.frame, 'unknown')}) is not "
            f"supported for {_cmd(it.command)}; expected a global frame (0, 3, 5, 6, 10 or 11)")
    return home.alt_m + alt


def _position(it: _Item, home: Origin, notes: _Notes) -> tuple[float, float, float]:
    """(lat, lon, alt AMSL) of a position item."""
    lat, lon, alt = it.params[4:7]
    if not (math.isfinite(lat) and -90 <= lat <= 90):
        raise ScenarioError(f"{it.where}: params[4]: expected a latitude in [-90, 90], got {lat}")
    if not (math.isfinite(lon) and -180 <= lon <= 180):
        raise ScenarioError(f"{it.where}: params[5]: expected a longitude in [-180, 180], got {lon}")
    return lat, lon, _altitude(it, alt, home, notes)


def _unroll(items: list[_Item], notes: _Notes) -> list[_Item]:
    """The items in the order flown, DO_JUMPs unrolled: a jump (``param1`` the target's
    sequence number, ``param2`` the repeat count) sends the mission back to its target
    that many times, then on; a jump repeated forever (−1) once (the loop flown twice,
    with a note: an autopilot would circle on until told otherwise); a repeated item is
    named with its pass. At most :data:`MAX_UNROLLED_ITEMS` items (the rest is cut, with
    a note)."""
    if not any(it.command == _JUMP for it in items):
        return items
    index = {it.seq: k for k, it in enumerate(items) if it.seq >= 0}
    left: dict[int, int] = {}
    passes: dict[int, int] = {}
    out: list[_Item] = []
    pc = 0
    while pc < len(items):
        it = items[pc]
        if it.command == _JUMP:
            target, repeat = it.params[0], it.params[1]
            if not (math.isfinite(target) and int(target) in index):
                raise ScenarioError(f"{it.where}: {_cmd(_JUMP)} to item {target:g}: no such "
                                    f"item in the mission")
            if not math.isfinite(repeat) or repeat < -1:
                raise ScenarioError(f"{it.where}: {_cmd(_JUMP)}: expected a repeat count >= 0 "
                                    f"or -1 (forever), got {repeat:g}")
            if repeat == -1 and pc not in left:
                notes.add("DO_JUMP repeated forever: its loop flown twice", _cmd(_JUMP), it.where)
            n = left.setdefault(pc, 1 if repeat == -1 else int(repeat))
            if n != 0:
                left[pc] = n - 1
                pc = index[int(target)]
                continue
            pc += 1
            continue
        k = passes[pc] = passes.get(pc, 0) + 1
        out.append(it if k == 1 else replace(it, where=f"{it.where} (pass {k})"))
        if len(out) >= MAX_UNROLLED_ITEMS:
            notes.add("mission cut", f"DO_JUMP unrolled to {MAX_UNROLLED_ITEMS} items")
            break
        pc += 1
    return out


def _has_position(it: _Item) -> bool:
    lat, lon = it.params[4:6]
    return math.isfinite(lat) and math.isfinite(lon) and not (lat == 0 and lon == 0)


def _build(source: str, home: Origin, origin: Origin | None, items: list[_Item],
           notes: _Notes) -> MissionFile:
    frame = home if origin is None else origin
    geo: list[tuple[float, float, float]] = []   # (lat, lon, alt AMSL) of the waypoints
    labels: list[str] = []
    takeoff_alt: float | None = None              # AMSL
    speeds: list[tuple[int, float, str]] = []     # (waypoints read before it, speed, where)
    loiters_read: list[Loiter] = []               # at their index among the points read
    end: str | None = None
    for it in _unroll(items, notes):
        c = it.command
        if c == _VTOL_TAKEOFF:
            # a VTOL takes off vertically where it stands: a takeoff to the item's altitude
            # (ArduPilot does not read its latitude and longitude)
            c = _TAKEOFF
            it = replace(it, command=c, params=(*it.params[:4], 0.0, 0.0, it.params[6]))
        elif c == _VTOL_LAND:
            c = _LAND
        if end is not None:
            notes.add(f"not flown after {end}", _cmd(it.command), it.where)
            continue
        if c in _WAYPOINTS or c in _LOITERS:
            if it.params[4] == 0 and it.params[5] == 0:
                # ArduPilot: a navigation item at 0°, 0° is "here", where the vehicle is
                lat, lon = (geo[-1][0], geo[-1][1]) if geo else (home.lat_deg, home.lon_deg)
                geo.append((lat, lon, _altitude(it, it.params[6], home, notes)))
                notes.add("items at 0°, 0° flown at the point before (ArduPilot's 'here')",
                          _cmd(c), it.where)
            else:
                geo.append(_position(it, home, notes))
            labels.append(it.where)
            if c in _LOITERS:
                loiters_read.append(_loiter(it, c, len(geo) - 1))
            if c == _LOITER_UNLIM:
                notes.add("held for one turn, then the mission ends", _cmd(c), it.where)
                end = _cmd(c)               # the autopilot holds there: the mission ends
        elif c in _MARKERS:
            continue
        elif c == _TAKEOFF:
            first = not geo
            if _has_position(it):
                geo.append(_position(it, home, notes))
                labels.append(it.where)
                alt = geo[-1][2]
            elif first:
                alt = _altitude(it, it.params[6], home, notes)
            else:
                notes.add("not flown", f"{_cmd(c)} after waypoints, without a position", it.where)
                continue
            if first:
                takeoff_alt = alt
        elif c == _RTL:
            if not geo:
                raise ScenarioError(f"{it.where}: {_cmd(c)} before any waypoint")
            geo.append((home.lat_deg, home.lon_deg, geo[-1][2]))
            labels.append(f"{it.where} (home)")
            end = _cmd(c)
        elif c == _LAND:
            if _has_position(it):
                geo.append(_position(it, home, notes))
                labels.append(it.where)
            else:
                notes.add("mission ends at the point before", f"{_cmd(c)} without a position",
                          it.where)
            end = _cmd(c)
        elif c == _SPEED:
            kind, v = it.params[0], it.params[1]
            if kind in (0.0, 1.0) and math.isfinite(v) and v > 0:
                speeds.append((len(geo), v, it.where))
            else:
                notes.add("not flown", f"{_cmd(c)} (speed type {kind:g}, speed {v:g})", it.where)
        else:
            notes.add("not flown", _cmd(c), it.where)
    if not geo:
        raise ScenarioError("mission.items: no waypoint to fly (expected NAV_WAYPOINT, a loiter, "
                            "NAV_TAKEOFF with a position, or NAV_LAND)")
    g = np.array(geo, float)
    far = _distance_from(home, g[:, 0], g[:, 1])
    k = int(np.argmax(far))
    if far[k] > MAX_DISTANCE_FROM_HOME_M:
        raise ScenarioError(f"{labels[k]}: the waypoint at {g[k, 0]:.6f}°, {g[k, 1]:.6f}° is "
                            f"{far[k] / 1e3:.0f} km from home; expected every waypoint within "
                            f"{MAX_DISTANCE_FROM_HOME_M / 1e3:.0f} km")
    for j in np.flatnonzero(g[:, 2] < home.alt_m):
        notes.add("waypoints below the home altitude", f"{labels[j]} at "
                  f"{g[j, 2] - home.alt_m:.0f} m")
    n, e, up = to_local(frame, g[:, 0], g[:, 1], g[:, 2])
    hn, he, _ = to_local(frame, home.lat_deg, home.lon_deg, home.alt_m)
    start_alt = (takeoff_alt if takeoff_alt is not None else g[0, 2]) - frame.alt_m
    start = np.array([float(hn), float(he), start_alt]) + 0.0   # no -0.0 at the home
    pts, kept, first_leg = _merge(start, np.column_stack([n, e, up]), labels, notes)
    loiters = _kept_loiters(loiters_read, labels, kept, notes)
    if len(pts) == 0:
        raise ScenarioError(f"mission.items: every waypoint is within {MERGE_RADIUS_M:g} m of the "
                            f"home position: nothing to fly")
    cruise = _cruise_speed(start, pts, first_leg, speeds, notes)
    return MissionFile(source, home, frame, start, pts, tuple(kept), cruise, tuple(notes.lines()),
                       loiters)


def _loiter(it: _Item, c: int, index: int) -> Loiter:
    """The loiter of item ``it`` (command ``c``) at point ``index``: MAVLink's LOITER_TURNS
    (param1 turns, param3 radius), LOITER_TIME (param1 s, param3 radius), LOITER_TO_ALT
    (param2 radius), LOITER_UNLIM (param3 radius); a negative radius turns
    counter-clockwise, 0 is the vehicle's default (clockwise)."""
    p = it.params
    r = p[1] if c == 31 else p[2]
    r = r if math.isfinite(r) else 0.0
    kind = {18: "turns", 19: "time", 31: "to_altitude", 17: "unlimited"}[c]
    amount = p[0] if kind in ("turns", "time") and math.isfinite(p[0]) else 0.0
    return Loiter(index, kind, float(amount), abs(float(r)), -1 if r < 0 else 1)


def _kept_loiters(loiters: list[Loiter], labels: list[str], kept: list[str],
                  notes: _Notes) -> tuple[Loiter, ...]:
    """The loiters of the points that survive the merge, by their index among them."""
    out = []
    index = {lab: k for k, lab in enumerate(kept)}
    for lo in loiters:
        k = index.get(labels[lo.waypoint])
        if k is None:
            notes.add("loiters not flown (merged into the point before)", labels[lo.waypoint])
            continue
        out.append(replace(lo, waypoint=k))
    return tuple(out)


def _distance_from(home: Origin, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    """Great-circle distance [m] of points from ``home`` (pymap3d's haversine angle on the
    mean Earth radius: a guard, not a survey)."""
    from pymap3d.haversine import anglesep

    ang_deg = anglesep(home.lon_deg, home.lat_deg, np.asarray(lon, float),
                       np.asarray(lat, float), deg=True)
    return _EARTH_RADIUS_M * np.radians(np.asarray(ang_deg, float))


def _merge(start: np.ndarray, pts: np.ndarray, labels: list[str],
           notes: _Notes) -> tuple[np.ndarray, list[str], np.ndarray]:
    """Merge points within :data:`MERGE_RADIUS_M` of the point before them (``start`` takes
    the altitude of a point merged into it). Returns the kept points, their labels, and
    for every point read the first leg flown after it (leg ``k`` ends at kept point ``k``)."""
    out: list[np.ndarray] = []
    lab: list[str] = []
    first_leg = np.empty(len(pts) + 1, int)
    prev, prev_label = start, "the start"
    for i, p in enumerate(pts):
        if math.hypot(*(p[:2] - prev[:2])) < MERGE_RADIUS_M:
            notes.add(f"merged points less than {MERGE_RADIUS_M:g} m from the point before "
                      "(the later altitude kept)", f"{labels[i]} into {prev_label}")
            if out:
                out[-1] = np.array([out[-1][0], out[-1][1], p[2]])
            else:
                start[2] = p[2]
            first_leg[i] = len(out)          # the point is passed: what follows is the next leg
            continue
        first_leg[i] = len(out)
        out.append(p.copy())
        lab.append(labels[i])
        prev, prev_label = p, labels[i]
    first_leg[len(pts)] = len(out)
    return np.array(out).reshape(-1, 3), lab, first_leg


def _cruise_speed(start: np.ndarray, pts: np.ndarray, first_leg: np.ndarray,
                  speeds: list[tuple[int, float, str]], notes: _Notes) -> float | None:
    """The speed commanded over the longest part of the path (see the module notes): a
    DO_CHANGE_SPEED read after ``n`` points is in force from the leg toward point ``n``."""
    if not speeds:
        return None
    legs = np.hypot(*np.diff(np.vstack([start, pts])[:, :2], axis=0).T)
    bounds = [int(first_leg[n]) for n, _, _ in speeds] + [len(legs)]
    share = [float(legs[bounds[k]:bounds[k + 1]].sum()) for k in range(len(speeds))]
    best = max(range(len(speeds)), key=lambda k: (share[k], -k))
    v = speeds[best][1]
    for _, s, w in speeds:
        if s != v:
            notes.add(f"one cruise speed flown ({v:g} m/s, commanded over the longest part "
                      f"of the path)", f"{_cmd(_SPEED)} {s:g} m/s", w)
    return float(v)


# --------------------------------------------------------------------------- writing
#: Spacing of the waypoints of an exported reference [m].
EXPORT_SPACING_M = 50.0
#: An exported plan commands a new speed where the reference's airspeed has moved this far
#: from the last one commanded [m/s].
EXPORT_SPEED_STEP = 0.5


def plan_from_trajectory(traj: Any, origin: Origin, spacing_m: float = EXPORT_SPACING_M) -> dict[str, Any]:
    """A QGroundControl plan (a JSON-able dict) flying ``traj`` as dense waypoints.

    For an autopilot that cannot fly a spline: NAV_WAYPOINT items (MAV_FRAME_GLOBAL_RELATIVE_ALT,
    the altitude above ``origin``, which is the plan's home) at most ``spacing_m`` apart
    along the reference and at every mission waypoint, and a DO_CHANGE_SPEED (airspeed)
    at the start and wherever the reference's airspeed has changed by
    :data:`EXPORT_SPEED_STEP` since the last one.

    Parameters
    ----------
    traj : Trajectory
        The reference.
    origin : Origin
        The geodetic origin of its local frame.
    spacing_m : float
        Largest distance between consecutive waypoints along the path [m], > 0.
    """
    if not (isinstance(spacing_m, (int, float)) and math.isfinite(spacing_m) and spacing_m > 0):
        raise ScenarioError(f"spacing_m: expected a distance > 0 m, got {spacing_m!r}")
    from flatmpc.geo import to_geodetic

    # each leg between mission waypoints in equal parts of at most spacing_m of arc length
    s_wp = traj.arc_length(np.asarray(traj.waypoint_times, float))
    s = np.concatenate([np.linspace(a, b, max(1, int(math.ceil((b - a) / spacing_m))) + 1)[:-1]
                        for a, b in zip(s_wp[:-1], s_wp[1:])] + [s_wp[-1:]])
    t = traj.time_at_arc(s)
    t[np.searchsorted(s, s_wp)] = traj.waypoint_times          # the waypoints exactly
    z = traj.flat(t)
    h = traj.altitude_at(t)
    va = traj.input(t)[:, 0]
    lat, lon, _ = to_geodetic(origin, z[:, 0], z[:, 1], h)
    items: list[dict[str, Any]] = []
    last_v: float | None = None

    def add(command: int, frame: int, params: list[Any]) -> None:
        items.append({"type": "SimpleItem", "autoContinue": True, "command": command,
                      "doJumpId": len(items) + 1, "frame": frame, "params": params})

    for k in range(len(t)):
        v = round(float(va[k]), 1)
        if last_v is None or abs(v - last_v) >= EXPORT_SPEED_STEP:
            add(_SPEED, 2, [0, v, -1, 0, 0, 0, 0])
            last_v = v
        add(16, 3, [0, 0, 0, None, round(float(lat[k]), 9), round(float(lon[k]), 9),
                    round(float(h[k]), 3)])
    return {"fileType": "Plan", "groundStation": "flatmpc", "version": 1,
            "geoFence": {"circles": [], "polygons": [], "version": 2},
            "rallyPoints": {"points": [], "version": 2},
            "mission": {"version": 2, "firmwareType": 0, "vehicleType": 1,
                        "cruiseSpeed": round(float(np.mean(va)), 2), "hoverSpeed": 5,
                        "plannedHomePosition": [origin.lat_deg, origin.lon_deg, origin.alt_m],
                        "items": items}}


def write_plan(path: str | Path, plan: Mapping[str, Any]) -> None:
    """Write a plan dict (:func:`plan_from_trajectory`) as a ``.plan`` file, atomically."""
    from flatmpc.formats.results import atomic_write_text

    atomic_write_text(path, json.dumps(plan, indent=1) + "\n")
