"""Starts of a sweep: the initial conditions its runs are flown from.

Starts (:func:`parse_starts`)
    ``ref``: on the reference start, crabbed into the wind (heading and airspeed of the
    wind-aware flat maps; the default). ``grid``: ``ref`` plus the four starts of
    :data:`GRID_OFFSETS`, displaced 25 m ahead, behind, left and right of the reference
    start in the frame of its initial heading, at its altitude, flying parallel to the
    reference (the reference's initial heading and airspeed). A file (:func:`load_starts`):
    a CSV file with a header ``x,y[,z][,heading_deg][,name]`` (m north, east, altitude;
    degrees from north toward east; a missing altitude is the reference's, a missing
    heading points the vehicle at the reference start) or a TOML file of ``[[start]]``
    tables with the keys ``position = [x, y(, z)]`` and optional ``heading_deg`` and
    ``name``.

Every error is a :class:`~flatmpc.errors.SweepError` with ``field = "starts"``.
"""

from __future__ import annotations

import csv
import io as _io
import math
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flatmpc.errors import SweepError
from flatmpc.planning.trajectory import Trajectory

__all__ = ["GRID_OFFSETS", "Start", "grid_starts", "load_starts", "parse_starts"]

#: Starts of the ``grid`` set besides ``ref``: (name, along [m], right [m]) in the frame
#: of the reference's initial heading (along: forward; right: to starboard).
GRID_OFFSETS = (("ahead", 25.0, 0.0), ("behind", -25.0, 0.0),
                ("left", 0.0, -25.0), ("right", 0.0, 25.0))

_FIELD = "starts"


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

    Raises
    ------
    SweepError
        With ``field = "starts"``, naming the start and the attribute at fault.
    """

    name: str
    position: tuple[float, float, float] | None = None
    offset: tuple[float, float] | None = None
    heading_deg: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or "\n" in self.name:
            raise SweepError(_FIELD, f"start name: expected a non-empty one-line string, "
                                     f"got {self.name!r}")
        if self.name == "ref" and (self.position is not None or self.offset is not None):
            raise SweepError(_FIELD, "start name: 'ref' is reserved for the reference start")
        where = f"start {self.name!r}"
        if self.position is not None and self.offset is not None:
            raise SweepError(_FIELD, f"{where}: give a position or an offset, not both")
        for attr, n in (("position", 3), ("offset", 2)):
            v = getattr(self, attr)
            if v is None:
                continue
            t = tuple(float(x) for x in v)
            if len(t) != n or not all(math.isfinite(x) for x in t):
                raise SweepError(_FIELD, f"{where}: {attr}: expected {n} finite numbers, got {v!r}")
            object.__setattr__(self, attr, t)
        if self.heading_deg is not None:
            h = self.heading_deg
            if isinstance(h, bool) or not isinstance(h, (int, float)) or not math.isfinite(h):
                raise SweepError(_FIELD, f"{where}: heading_deg: expected a finite number, "
                                         f"got {h!r}")
            object.__setattr__(self, "heading_deg", float(h))

    def resolve(self, trajectory: Trajectory) -> tuple[tuple[float, float, float] | None, float | None]:
        """Absolute start against ``trajectory``.

        Parameters
        ----------
        trajectory : Trajectory
            The reference.

        Returns
        -------
        position : tuple of 3 floats or None
            ``(x, y, h)`` [m]; ``None`` for ``ref``.
        heading_deg : float or None
            Heading in ``[0, 360)`` [deg]; ``None`` for ``ref``.
        """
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
    """``ref`` and the starts of :data:`GRID_OFFSETS`.

    Returns
    -------
    tuple of Start
        ``ref``, ``ahead``, ``behind``, ``left``, ``right``.
    """
    return (Start("ref"),) + tuple(Start(n, offset=(a, r)) for n, a, r in GRID_OFFSETS)


def _load_toml(text: str, where: str, altitude: float) -> list[Start]:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SweepError(_FIELD, f"{where}: not valid TOML ({e})") from None
    tables = data.get("start")
    extra = set(data) - {"start"}
    if extra or not isinstance(tables, list) or not tables:
        raise SweepError(_FIELD, f"{where}: expected one or more [[start]] tables only")
    out: list[Start] = []
    for i, t in enumerate(tables):
        if not isinstance(t, dict) or set(t) - {"position", "heading_deg", "name"} or "position" not in t:
            raise SweepError(_FIELD, f"{where}: start[{i}]: expected keys 'position' and optional "
                                     f"'heading_deg', 'name', got {t!r}")
        pos = t["position"]
        if (not isinstance(pos, list) or len(pos) not in (2, 3)
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in pos)):
            raise SweepError(_FIELD, f"{where}: start[{i}].position: expected [x, y(, z)] in m, "
                                     f"got {pos!r}")
        pos = list(pos) + ([altitude] if len(pos) == 2 else [])
        try:
            out.append(Start(str(t.get("name", f"start{i}")), tuple(pos),
                             heading_deg=t.get("heading_deg")))
        except SweepError as e:
            raise SweepError(_FIELD, f"{where}: start[{i}]: {e.detail}") from None
    return out


def _load_csv(text: str, where: str, altitude: float) -> list[Start]:
    rows = list(csv.reader(_io.StringIO(text)))
    rows = [r for r in rows if any(c.strip() for c in r)]
    if not rows:
        raise SweepError(_FIELD, f"{where}: empty file; expected a header "
                                 f"x,y[,z][,heading_deg][,name]")
    head = [c.strip() for c in rows[0]]
    if (not {"x", "y"} <= set(head) or set(head) - {"x", "y", "z", "heading_deg", "name"}
            or len(set(head)) != len(head)):
        raise SweepError(_FIELD, f"{where}: header: expected x,y[,z][,heading_deg][,name], "
                                 f"got {rows[0]!r}")
    out: list[Start] = []
    for i, r in enumerate(rows[1:], start=2):
        if len(r) != len(head):
            raise SweepError(_FIELD, f"{where}: line {i}: expected {len(head)} fields, "
                                     f"got {len(r)}")
        d = dict(zip(head, (c.strip() for c in r)))
        try:
            x, y = float(d["x"]), float(d["y"])
            z = float(d["z"]) if d.get("z") else altitude
            h = float(d["heading_deg"]) if d.get("heading_deg") else None
        except ValueError:
            raise SweepError(_FIELD, f"{where}: line {i}: expected numbers, got {r!r}") from None
        try:
            out.append(Start(d.get("name") or f"start{i - 1}", (x, y, z), heading_deg=h))
        except SweepError as e:
            raise SweepError(_FIELD, f"{where}: line {i}: {e.detail}") from None
    if not out:
        raise SweepError(_FIELD, f"{where}: no starts (only a header)")
    return out


def load_starts(path: str | os.PathLike[str], altitude: float) -> tuple[Start, ...]:
    """Starts from a CSV or TOML file (formats in :mod:`flatmpc.sweep.starts`).

    Parameters
    ----------
    path : path
        ``.toml`` is read as TOML, anything else as CSV.
    altitude : float
        Altitude of a start given without one [m] (the reference's).

    Returns
    -------
    tuple of Start
        In the order of the file.

    Raises
    ------
    SweepError
        With ``field = "starts"``, naming the file, the row and the problem.
    """
    p = Path(path)
    where = str(p)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise SweepError(_FIELD, f"{where}: cannot read the file ({e.strerror})") from None
    except UnicodeDecodeError:
        raise SweepError(_FIELD, f"{where}: not a UTF-8 text file") from None
    if p.suffix.lower() == ".toml":
        out = _load_toml(text, where, altitude)
    else:
        out = _load_csv(text, where, altitude)
    names = [s.name for s in out]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise SweepError(_FIELD, f"{where}: start names must be distinct, "
                                 f"repeated: {', '.join(sorted(dup))}")
    return tuple(out)


def parse_starts(text: str, altitude: float) -> tuple[Start, ...]:
    """The starts named by ``text``: ``ref``, ``grid`` or a CSV/TOML file.

    Parameters
    ----------
    text : str
        ``"ref"``, ``"grid"`` or the path of a start file (see :mod:`flatmpc.sweep.starts`).
    altitude : float
        Altitude of a file's start given without one [m] (the reference's).

    Returns
    -------
    tuple of Start

    Raises
    ------
    SweepError
        With ``field = "starts"``, if ``text`` is neither ``ref``, ``grid`` nor an
        existing file, or the file is malformed.
    """
    if text == "ref":
        return (Start("ref"),)
    if text == "grid":
        return grid_starts()
    if not Path(text).exists():
        raise SweepError(_FIELD, f"expected 'ref', 'grid' or a CSV/TOML file, got {text!r} "
                                 f"(no such file)")
    return load_starts(text, altitude)
