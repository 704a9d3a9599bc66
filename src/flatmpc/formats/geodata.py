"""Geodata out: the reference and the flown track as GeoJSON and KML, for maps.

Local positions (north, east, altitude above the origin) are placed on the WGS-84
ellipsoid by :func:`flatmpc.geo.to_geodetic` at the trajectory's origin (a mission file's
home, a TOML mission's ``origin``), or at :data:`flatmpc.geo.DEFAULT_ORIGIN` when the
scenario has none; every file says which (``origin_source``: ``"scenario"`` or
``"default"``).

Files
-----
``reference.geojson``
    A FeatureCollection: the reference as a LineString, the start and the waypoints as
    Points (``index`` 0, 1, ... as in the metrics' ``waypoint_miss_m``).
``flight.geojson``
    The same, plus the flown track as a LineString whose properties are the metrics
    (non-finite values as ``null``); each waypoint Point carries its ``miss_m``.
``flight.kml``
    Both tracks and the waypoints for Google Earth (:mod:`simplekml`), altitudes absolute.

Coordinates are ``[lon, lat, alt]`` (GeoJSON's order, RFC 7946), degrees and metres
above mean sea level, to 1e-9° (0.1 mm). The reference is sampled at
:data:`TRACK_RATE_HZ` and at its waypoint times; the flown track at the same rate plus,
around every waypoint, the two recorded positions of the segment that passes closest to
it, so that the track's miss of each waypoint is the metrics' ``waypoint_miss_m``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import Any

import geojson
import numpy as np
import simplekml

from flatmpc.geo import DEFAULT_ORIGIN, Origin, to_geodetic
from flatmpc.formats.results import atomic_write_text
from flatmpc.sim.loop import SimResult
from flatmpc.planning.trajectory import Trajectory

__all__ = ["TRACK_RATE_HZ", "reference_geojson", "flight_geojson", "flight_kml",
           "write_reference_geojson", "write_flight_geodata", "origin_of"]

#: Samples per second of the tracks written.
TRACK_RATE_HZ = 10.0
_PRECISION = 9    # decimals of the coordinates


def origin_of(traj: Trajectory) -> tuple[Origin, str]:
    """The trajectory's origin and ``"scenario"``, or the default origin and ``"default"``."""
    return (traj.origin, "scenario") if traj.origin is not None else (DEFAULT_ORIGIN, "default")


def _lonlatalt(origin: Origin, neu: np.ndarray) -> list[list[float]]:
    lat, lon, alt = to_geodetic(origin, neu[:, 0], neu[:, 1], neu[:, 2])
    return np.round(np.column_stack([lon, lat, alt]), _PRECISION).tolist()


def _origin_properties(origin: Origin, source: str) -> dict[str, Any]:
    note = ("the scenario's origin (a mission file's home or a TOML mission's origin)"
            if source == "scenario" else
            "no origin in the scenario: the local frame is placed at flatmpc's default origin, "
            "ArduPilot's SITL home CMAC (Canberra Model Aircraft Club)")
    return {"origin": origin.as_dict(), "origin_source": source, "origin_note": note,
            "coordinates": "[lon deg, lat deg, alt m AMSL], WGS-84",
            "frame": "local north/east from the origin, altitude above it (flatmpc.geo)"}


def _reference_neu(traj: Trajectory) -> np.ndarray:
    n = max(2, int(math.ceil(traj.duration * TRACK_RATE_HZ)) + 1)
    t = np.union1d(np.linspace(traj.t0, traj.tf, n), traj.waypoint_times)
    return np.column_stack([traj.flat(t)[:, :2], traj.altitude_at(t)])


def _waypoints(traj: Trajectory) -> np.ndarray:
    w = np.asarray(traj.waypoints, float)
    if w.shape[1] < 3:
        w = np.column_stack([w, np.full(len(w), traj.altitude)])
    return w[:, :3]


def _point_features(traj: Trajectory, origin: Origin,
                    miss: list[float] | None = None) -> list[geojson.Feature]:
    w = _waypoints(traj)
    coords = _lonlatalt(origin, w)
    feats = [geojson.Feature(geometry=geojson.Point(coords[0], precision=_PRECISION),
                             properties={"kind": "start", "name": "start",
                                         "local_m": np.round(w[0], 3).tolist()})]
    for i, c in enumerate(coords[1:]):
        props: dict[str, Any] = {"kind": "waypoint", "index": i, "name": f"WP {i}",
                                 "local_m": np.round(w[i + 1], 3).tolist()}
        if miss is not None and i < len(miss):
            props["miss_m"] = _finite_or_none(miss[i])
        feats.append(geojson.Feature(geometry=geojson.Point(c, precision=_PRECISION),
                                     properties=props))
    return feats


def _line(coords: list[list[float]], props: dict[str, Any]) -> geojson.Feature:
    return geojson.Feature(geometry=geojson.LineString(coords, precision=_PRECISION),
                           properties=props)


def reference_geojson(traj: Trajectory, properties: Mapping[str, Any] | None = None
                      ) -> geojson.FeatureCollection:
    """The reference and its waypoints as a FeatureCollection (see the module notes);
    ``properties`` are added to the collection's ``properties``."""
    origin, src = origin_of(traj)
    line = _line(_lonlatalt(origin, _reference_neu(traj)),
                 {"kind": "reference", "name": "reference", "duration_s": traj.duration,
                  "length_m": traj.length})
    return geojson.FeatureCollection([line, *_point_features(traj, origin)],
                                     properties={**_origin_properties(origin, src),
                                                 **(properties or {})})


def _flown_indices(neu: np.ndarray, t: np.ndarray, waypoints: np.ndarray, level: bool) -> np.ndarray:
    """Indices of the recorded steps written: every 1/TRACK_RATE_HZ s, the last one, and
    the two ends of the segment closest to each waypoint."""
    n = len(t)
    if n == 0:
        return np.zeros(0, int)
    slot = np.floor((t - t[0]) * TRACK_RATE_HZ + 1e-9).astype(int)
    keep = [np.flatnonzero(np.diff(slot, prepend=-1) > 0), [n - 1]]
    if n >= 2:
        d = 2 if level else 3
        a, b = neu[:-1, :d], neu[1:, :d]
        ab = b - a
        den = np.maximum(np.sum(ab * ab, axis=1), 1e-300)
        for w in waypoints[:, :d]:
            lam = np.clip(np.sum((w - a) * ab, axis=1) / den, 0.0, 1.0)
            k = int(np.argmin(np.sum((a + lam[:, None] * ab - w) ** 2, axis=1)))
            keep.append([k, k + 1])
    return np.unique(np.concatenate([np.asarray(k, int) for k in keep]))


def _finite_or_none(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, list):
        return [_finite_or_none(x) for x in v]
    if isinstance(v, dict):
        return {k: _finite_or_none(x) for k, x in v.items()}
    return v


def _flown_neu(result: SimResult, traj: Trajectory) -> np.ndarray:
    neu = result.y[:, [0, 1, 3]]
    ok = np.all(np.isfinite(neu), axis=1)
    neu, t = neu[ok], result.t[ok]
    idx = _flown_indices(neu, t, _waypoints(traj)[1:], traj.is_level)
    return neu[idx]


def flight_geojson(result: SimResult, traj: Trajectory, metrics: Mapping[str, Any],
                   properties: Mapping[str, Any] | None = None) -> geojson.FeatureCollection:
    """The reference, the flown track (the metrics as its properties) and the waypoints
    (each with its ``miss_m``) as a FeatureCollection."""
    origin, src = origin_of(traj)
    ref = reference_geojson(traj)
    m = _finite_or_none(dict(metrics))
    flown = _line(_lonlatalt(origin, _flown_neu(result, traj)),
                  {"kind": "flight", "name": "flown", **m})
    points = _point_features(traj, origin, list(metrics.get("waypoint_miss_m", [])) or None)
    return geojson.FeatureCollection([ref["features"][0], flown, *points],
                                     properties={**_origin_properties(origin, src),
                                                 **(properties or {}), "metrics": m})


def flight_kml(result: SimResult, traj: Trajectory, name: str = "flatmpc flight") -> str:
    """The reference, the flown track and the waypoints as KML text (for Google Earth)."""
    origin, src = origin_of(traj)
    kml = simplekml.Kml(name=name)
    kml.document.description = _origin_properties(origin, src)["origin_note"]
    for label, neu, color in (("reference", _reference_neu(traj), simplekml.Color.blue),
                              ("flown", _flown_neu(result, traj), simplekml.Color.red)):
        ls = kml.newlinestring(name=label, coords=[tuple(c) for c in _lonlatalt(origin, neu)])
        ls.altitudemode = simplekml.AltitudeMode.absolute
        ls.style.linestyle.color = color
        ls.style.linestyle.width = 3
    w = _waypoints(traj)
    for i, c in enumerate(_lonlatalt(origin, w)):
        p = kml.newpoint(name="start" if i == 0 else f"WP {i - 1}", coords=[tuple(c)])
        p.altitudemode = simplekml.AltitudeMode.absolute
    return kml.kml()


def _dump(collection: geojson.FeatureCollection) -> str:
    return geojson.dumps(collection, allow_nan=False) + "\n"


def write_reference_geojson(path: str | os.PathLike[str], traj: Trajectory,
                            properties: Mapping[str, Any] | None = None) -> None:
    """Write ``reference.geojson`` (:func:`reference_geojson`) atomically."""
    atomic_write_text(path, _dump(reference_geojson(traj, properties)))


def write_flight_geodata(out_dir: str | os.PathLike[str], result: SimResult, traj: Trajectory,
                         metrics: Mapping[str, Any], properties: Mapping[str, Any] | None = None,
                         name: str = "flatmpc flight") -> list[str]:
    """Write ``reference.geojson``, ``flight.geojson`` and ``flight.kml`` into ``out_dir``;
    returns the file names."""
    out = os.fspath(out_dir)
    write_reference_geojson(os.path.join(out, "reference.geojson"), traj, properties)
    atomic_write_text(os.path.join(out, "flight.geojson"),
                      _dump(flight_geojson(result, traj, metrics, properties)))
    atomic_write_text(os.path.join(out, "flight.kml"), flight_kml(result, traj, name))
    return ["reference.geojson", "flight.geojson", "flight.kml"]
