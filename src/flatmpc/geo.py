"""WGS-84 geodetic coordinates and flatmpc's local frame (north, east, altitude).

flatmpc plans in a local frame: ``x`` north and ``y`` east of an :class:`Origin` (the
home position of a mission file) in metres, and the altitude above the origin. This
module converts between that frame and latitude, longitude and altitude.

The conversion is `pymap3d <https://github.com/geospace-code/pymap3d>`_'s
``geodetic2ned`` / ``ned2geodetic`` on the WGS-84 ellipsoid: a maintained library, pure
Python on NumPy (no PROJ binary to install), vectorised, and exactly the two functions
needed here. (pyproj would do the same through PROJ's C library and a pipeline string.)

Conventions
-----------
- ``north, east`` are the local tangent-plane (NED) coordinates of the point *at the
  origin's altitude*: a point's horizontal position does not depend on its altitude (a
  climb over one spot keeps one ``north, east``), as a fixed-wing flight plan means it.
- ``up`` is the altitude above the origin, ``alt − origin.alt_m`` (what an autopilot's
  "relative altitude" is), not the tangent-plane height ``−down``, which falls below it by
  ``d² / 2R`` at a distance ``d`` (8 cm at 1 km, 2 m at 5 km).
- Altitudes are metres above mean sea level, as in mission files; the ellipsoid
  conversion takes them as ellipsoidal heights. The geoid undulation (at most ~110 m)
  scales horizontal distances by ``1 + N/R`` < 2e-5: below 2 cm per km.

:func:`to_local` and :func:`to_geodetic` are inverses to well below a millimetre over
tens of kilometres (the inverse solves for the tangent-plane ``down`` that puts the
point at the origin's altitude, two Newton steps).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d

from flatmpc.errors import ScenarioError

__all__ = ["Origin", "DEFAULT_ORIGIN", "to_local", "to_geodetic"]

_NEWTON_STEPS = 3


@dataclass(frozen=True)
class Origin:
    """The geodetic position of the local frame's origin (a mission's home).

    Attributes
    ----------
    lat_deg : float
        Latitude [deg], in ``[-90, 90]``.
    lon_deg : float
        Longitude [deg], in ``[-180, 180]``.
    alt_m : float
        Altitude above mean sea level [m].
    """

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def __post_init__(self) -> None:
        for name, v, lo, hi in (("lat_deg", self.lat_deg, -90.0, 90.0),
                                ("lon_deg", self.lon_deg, -180.0, 180.0),
                                ("alt_m", self.alt_m, -math.inf, math.inf)):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                    or not math.isfinite(v):
                raise ScenarioError(f"origin.{name}: expected a finite number, got {v!r}")
            if not lo <= v <= hi:
                raise ScenarioError(f"origin.{name}: expected a value in [{lo:g}, {hi:g}], got {v!r}")
            object.__setattr__(self, name, float(v))

    @classmethod
    def from_sequence(cls, v: object, where: str = "origin") -> "Origin":
        """``[lat, lon, alt]`` (or ``[lat, lon]``, altitude 0) → :class:`Origin`; errors name
        ``where``."""
        if not isinstance(v, (list, tuple, np.ndarray)) or len(v) not in (2, 3):
            raise ScenarioError(f"{where}: expected [lat_deg, lon_deg, alt_m], got {v!r}")
        try:
            return cls(*v)
        except ScenarioError as e:
            raise ScenarioError(str(e).replace("origin.", f"{where}.", 1)) from None

    def as_dict(self) -> dict[str, float]:
        """``{"lat": ..., "lon": ..., "alt": ...}`` (degrees, metres AMSL)."""
        return {"lat": self.lat_deg, "lon": self.lon_deg, "alt": self.alt_m}

    def as_array(self) -> np.ndarray:
        """``[lat_deg, lon_deg, alt_m]``, shape ``(3,)``."""
        return np.array([self.lat_deg, self.lon_deg, self.alt_m])


#: The origin used when a scenario has none (a TOML mission in local metres) and geodata
#: are written anyway: ArduPilot's SITL default home, the field of the Canberra Model
#: Aircraft Club ("CMAC", -35.363261° N, 149.165230° E, 584 m AMSL), a real model
#: airfield that ArduPilot's and Mission Planner's simulators start from. Files written
#: with it say so (``origin_source = "default"``).
DEFAULT_ORIGIN = Origin(-35.363261, 149.165230, 584.0)


def to_local(origin: Origin, lat: np.ndarray | float, lon: np.ndarray | float,
             alt: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Geodetic ``(lat [deg], lon [deg], alt [m AMSL])`` → local ``(north, east, up)`` [m].

    Parameters
    ----------
    origin : Origin
        The local frame's origin.
    lat, lon, alt : array_like
        Broadcastable arrays (or scalars).

    Returns
    -------
    north, east, up : ndarray
        Of the broadcast shape: tangent-plane north and east at the origin's altitude,
        and ``alt − origin.alt_m``.
    """
    lat, lon, alt = np.broadcast_arrays(*(np.asarray(a, float) for a in (lat, lon, alt)))
    n, e, _ = pymap3d.geodetic2ned(lat, lon, np.full(lat.shape, origin.alt_m),
                                   origin.lat_deg, origin.lon_deg, origin.alt_m)
    return np.asarray(n, float), np.asarray(e, float), alt - origin.alt_m


def to_geodetic(origin: Origin, north: np.ndarray | float, east: np.ndarray | float,
                up: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local ``(north, east, up)`` [m] → geodetic ``(lat [deg], lon [deg], alt [m AMSL])``,
    the inverse of :func:`to_local`.

    Parameters
    ----------
    origin : Origin
        The local frame's origin.
    north, east, up : array_like
        Broadcastable arrays (or scalars).

    Returns
    -------
    lat, lon, alt : ndarray
        Of the broadcast shape.
    """
    n, e, up = np.broadcast_arrays(*(np.asarray(a, float) for a in (north, east, up)))
    # the point (n, e, down) of the tangent plane that lies at the origin's altitude: the
    # ellipsoid falls away as ~(n² + e²) / 2R; Newton on the height (d height / d down ≈ −1)
    down = (n * n + e * e) / (2.0 * 6371e3)
    for _ in range(_NEWTON_STEPS):
        lat, lon, h = pymap3d.ned2geodetic(n, e, down, origin.lat_deg, origin.lon_deg,
                                           origin.alt_m)
        down = down + (np.asarray(h, float) - origin.alt_m)
    return np.asarray(lat, float), np.asarray(lon, float), origin.alt_m + up
