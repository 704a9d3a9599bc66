"""A flat reference trajectory: a B-spline flat output and the maps to state and input.

:class:`Trajectory` is a value object built from a clamped ``scipy.interpolate.BSpline``
``z(t)`` (vector-valued, coefficients of shape ``(n_c, n_z)``) and a :class:`FlatSystem`.
Everything else (``x_ref(t)``, ``u_ref(t)``, input rates, arc length and its inverse)
is derived and vectorised over time. :meth:`Trajectory.to_dict` /
:meth:`Trajectory.from_dict` give the exact spline (knots and coefficients); writing it
to disk is the job of :mod:`flatmpc.formats.results`.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
from scipy.interpolate import BSpline, CubicHermiteSpline

from flatmpc.errors import TrajectoryFileError
from flatmpc.models.flat import FlatSystem
from flatmpc.geo import Origin
from flatmpc.models.uav3dof import UAV3DOF

__all__ = ["Trajectory", "FORMAT_VERSION"]

#: Version tag of the serialised trajectory format (2 added the altitude profile; files of
#: version 1, level by construction, are still read).
FORMAT_VERSION = 2

# samples per knot span for the arc-length / heading tables
_TABLE_PER_SPAN = 16
_TABLE_MAX_PER_SPAN = 4096  # bounds the table of absurdly long knot spans
_TABLE_DT = 0.1  # s, finest spacing needed for 1e-7 relative accuracy of t(s)


class Trajectory:
    """Flat-output B-spline reference ``z(t)``, ``t ∈ [t0, tf]``, and what follows from it.

    Parameters
    ----------
    spline : scipy.interpolate.BSpline
        Clamped spline with coefficients of shape ``(n_c, n_z)``.
    system : FlatSystem, optional
        The flat system (default: :class:`~flatmpc.models.uav3dof.UAV3DOF`).
    altitude : float
        Altitude of a level reference [m] (ignored when ``altitude_spline`` is given).
    waypoint_times : array_like, optional
        Times at which the trajectory passes its waypoints (the start included).
    waypoints : array_like, optional
        The waypoints ``(n_wp, n_z)`` or ``(n_wp, n_z + 1)`` with their altitudes (the
        start included), for metrics, reports and plots.
    altitude_spline : scipy.interpolate.BSpline, optional
        The altitude profile ``h(t)`` [m], a scalar B-spline on the flat output's knots
        (the third component of the flat output of a 3-D mission). ``None``: level at
        ``altitude``.
    origin : Origin, optional
        Geodetic position of the local frame's origin (metadata for geodata output;
        ``None``: unknown). :meth:`with_origin` gives a copy with another.
    """

    def __init__(self, spline: BSpline, system: FlatSystem | None = None, altitude: float = 0.0,
                 waypoint_times: np.ndarray | None = None,
                 waypoints: np.ndarray | None = None,
                 altitude_spline: BSpline | None = None, origin: Origin | None = None) -> None:
        self.system: FlatSystem = system if system is not None else UAV3DOF()
        if spline.c.ndim != 2 or spline.c.shape[1] != self.system.n_z:
            raise ValueError(
                f"spline coefficients: expected shape (n_c, {self.system.n_z}), got {spline.c.shape}")
        if spline.k < self.system.q + 2:
            raise ValueError(f"spline degree: expected >= {self.system.q + 2} for continuous input "
                             f"rates, got {spline.k}")
        self.spline = spline
        self.origin = origin
        if altitude_spline is not None and np.ndim(altitude_spline.c) != 1:
            raise ValueError(f"altitude spline coefficients: expected shape (n_c,), got "
                             f"{np.shape(altitude_spline.c)}")
        self.altitude_spline = altitude_spline
        self._h = ([altitude_spline] + [altitude_spline.derivative(i) for i in (1, 2)]
                   if altitude_spline is not None else None)
        self.t0 = float(spline.t[spline.k])
        self.tf = float(spline.t[-spline.k - 1])
        #: Altitude at ``t0`` [m] (the constant altitude of a level reference).
        self.altitude = float(altitude) if self._h is None else float(self._h[0](self.t0))
        self._derivs = [spline] + [spline.derivative(i) for i in range(1, spline.k + 1)]
        self.waypoint_times = (np.asarray(waypoint_times, float) if waypoint_times is not None
                               else np.array([self.t0, self.tf]))
        self.waypoints = (np.asarray(waypoints, float) if waypoints is not None
                          else self.flat(self.waypoint_times))
        self._build_tables()

    # --- tables -----------------------------------------------------------------------
    def _build_tables(self) -> None:
        knots = np.unique(self.spline.t[self.spline.k:-self.spline.k])
        tt = np.unique(np.concatenate([
            np.linspace(a, b, min(_TABLE_MAX_PER_SPAN,
                                  max(_TABLE_PER_SPAN, int(np.ceil((b - a) / _TABLE_DT)))) + 1)
            for a, b in zip(knots[:-1], knots[1:])]))
        speed = self.speed(tt)
        # arc length by 5-point Gauss-Legendre on every table interval
        gx, gw = np.polynomial.legendre.leggauss(5)
        a, b = tt[:-1], tt[1:]
        mid, half = 0.5 * (a + b), 0.5 * (b - a)
        pts = mid[:, None] + half[:, None] * gx[None, :]
        seg = half * (self.speed(pts.ravel()).reshape(pts.shape) @ gw)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        if np.any(np.diff(s) <= 0):
            # degenerate (the flat output stops somewhere, e.g. an unverified planner
            # iterate): keep t(s) defined by making s strictly increasing
            s = s + np.arange(s.size) * 1e-12 * max(1.0, float(s[-1]))
        self._t_table = tt
        self._s_table = s
        self._s_of_t = CubicHermiteSpline(tt, s, speed)
        self._t_of_s = CubicHermiteSpline(s, tt, 1.0 / np.maximum(speed, 1e-9))
        zd = self._derivs[1](tt)
        self._psi_table = np.unwrap(np.arctan2(zd[:, 1], zd[:, 0]))

    # --- basic properties -----------------------------------------------------------
    @property
    def duration(self) -> float:
        """``tf − t0`` [s]."""
        return self.tf - self.t0

    @property
    def length(self) -> float:
        """Horizontal arc length of the flat output [m]."""
        return float(self._s_table[-1])

    @property
    def degree(self) -> int:
        """Degree of the B-spline."""
        return int(self.spline.k)

    def _clip(self, t: np.ndarray | float) -> np.ndarray:
        return np.clip(np.atleast_1d(np.asarray(t, float)), self.t0, self.tf)

    # --- flat output ------------------------------------------------------------------
    def flat(self, t: np.ndarray | float, nu: int = 0) -> np.ndarray:
        """``z^(nu)(t)`` of shape ``(n_t, n_z)``; times are clipped to ``[t0, tf]``."""
        if nu > self.spline.k:
            return np.zeros((np.size(t), self.system.n_z))
        return self._derivs[nu](self._clip(t))

    def flags(self, t: np.ndarray | float, order: int | None = None) -> np.ndarray:
        """Flat flags ``(order + 1, n_t, n_z)``: z and its derivatives up to ``order`` (default q+1)."""
        order = self.system.q + 1 if order is None else order
        tc = self._clip(t)
        return np.stack([self._derivs[i](tc) if i <= self.spline.k
                         else np.zeros((tc.size, self.system.n_z)) for i in range(order + 1)])

    def speed(self, t: np.ndarray | float) -> np.ndarray:
        """Ground speed ``|ż(t)|`` of the flat output, shape ``(n_t,)``."""
        zd = self._derivs[1](self._clip(t))
        return np.hypot(zd[:, 0], zd[:, 1])

    # --- altitude -------------------------------------------------------------------------
    @property
    def is_level(self) -> bool:
        """True when the reference keeps one altitude (no altitude profile)."""
        return self._h is None

    def altitude_at(self, t: np.ndarray | float, nu: int = 0) -> np.ndarray:
        """Altitude ``h(t)`` [m] (``nu=1``: climb rate [m/s], ``nu=2``: vertical
        acceleration [m/s²]), shape ``(n_t,)``; times are clipped to ``[t0, tf]``."""
        tc = self._clip(t)
        if self._h is None:
            return np.full(tc.shape, self.altitude if nu == 0 else 0.0)
        if nu not in (0, 1, 2):
            raise ValueError(f"nu: expected 0, 1 or 2, got {nu!r}")
        return np.asarray(self._h[nu](tc), float)

    def climb_rate(self, t: np.ndarray | float) -> np.ndarray:
        """``dh/dt`` [m/s], shape ``(n_t,)``."""
        return self.altitude_at(t, 1)

    # --- state and input -----------------------------------------------------------------
    def state(self, t: np.ndarray | float) -> np.ndarray:
        """``x_ref(t)`` of shape ``(n_t, n_x)``; the heading is continuous in t for any query order."""
        tc = self._clip(t)
        x = self.system.state(self.flags(tc, self.system.q))
        for i in self.system.angle_states:
            # pin the branch of each angle to the unwrapped table, so that queries at
            # arbitrary (unsorted, sparse) times agree with a continuous heading
            ref = np.interp(tc, self._t_table, self._psi_table)
            x[:, i] = x[:, i] + 2 * np.pi * np.round((ref - x[:, i]) / (2 * np.pi))
        return x

    def input(self, t: np.ndarray | float) -> np.ndarray:
        """``u_ref(t)`` of shape ``(n_t, n_u)``."""
        return self.system.input(self.flags(self._clip(t), self.system.q))

    def input_rate(self, t: np.ndarray | float) -> np.ndarray:
        """``du_ref/dt`` of shape ``(n_t, n_u)``."""
        return self.system.input_rate(self.flags(self._clip(t), self.system.q + 1))

    def state_input(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """``(x_ref(t), u_ref(t))`` in one call."""
        return self.state(t), self.input(t)

    # --- arc length ----------------------------------------------------------------------
    def arc_length(self, t: np.ndarray | float) -> np.ndarray:
        """Arc length ``s(t)`` from ``t0`` [m], shape ``(n_t,)``."""
        return self._s_of_t(self._clip(t))

    def time_at_arc(self, s: np.ndarray | float) -> np.ndarray:
        """Inverse of :meth:`arc_length`: ``t(s)``, with ``s`` clipped to ``[0, length]``."""
        sc = np.clip(np.atleast_1d(np.asarray(s, float)), 0.0, self.length)
        return self._t_of_s(sc)

    def with_origin(self, origin: Origin | None) -> "Trajectory":
        """The same trajectory with ``origin`` as its geodetic origin (a shallow copy)."""
        new = copy.copy(self)
        new.origin = origin
        return new

    # --- (de)serialisation ---------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Exact description (knots, coefficients, degree, metadata) as plain arrays."""
        return {
            "format": "flatmpc-trajectory",
            "version": FORMAT_VERSION,
            "system": type(self.system).__name__,
            "knots": np.asarray(self.spline.t),
            "coefficients": np.asarray(self.spline.c),
            "degree": int(self.spline.k),
            "altitude": self.altitude,
            "altitude_coefficients": (np.asarray(self.altitude_spline.c, float)
                                      if self.altitude_spline is not None else np.zeros(0)),
            "waypoint_times": self.waypoint_times,
            "waypoints": self.waypoints,
            # [lat_deg, lon_deg, alt_m]; empty: no origin (files without the key are read too)
            "origin": self.origin.as_array() if self.origin is not None else np.zeros(0),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any], system: FlatSystem | None = None) -> "Trajectory":
        """Rebuild from :meth:`to_dict` output; raises :class:`TrajectoryFileError` on foreign data."""
        try:
            if str(np.asarray(data["format"])) != "flatmpc-trajectory":
                raise TrajectoryFileError(
                    f"format: expected 'flatmpc-trajectory', got {np.asarray(data['format'])!r}")
            version = int(np.asarray(data["version"]))
            if version not in (1, FORMAT_VERSION):
                raise TrajectoryFileError(
                    f"version: expected 1 or {FORMAT_VERSION}, got {version}")
            t = np.asarray(data["knots"], float)
            c = np.asarray(data["coefficients"], float)
            k = int(np.asarray(data["degree"]))
            spline = BSpline(t, c, k, extrapolate=False)
            ch = np.asarray(data["altitude_coefficients"], float) if version >= 2 else np.zeros(0)
            hs = BSpline(t, ch, k, extrapolate=False) if ch.size else None
            o = np.asarray(data.get("origin", np.zeros(0)), float).ravel()
            if o.size not in (0, 3):
                raise TrajectoryFileError(f"origin: expected [lat_deg, lon_deg, alt_m] or empty, "
                                          f"got {o.tolist()}")
            return cls(spline, system, float(np.asarray(data["altitude"])),
                       np.asarray(data["waypoint_times"], float), np.asarray(data["waypoints"], float),
                       altitude_spline=hs, origin=Origin(*map(float, o)) if o.size else None)
        except KeyError as e:
            raise TrajectoryFileError(f"trajectory data: missing field {e.args[0]!r}") from None
        except (TypeError, ValueError) as e:
            if isinstance(e, TrajectoryFileError):
                raise
            raise TrajectoryFileError(f"trajectory data: malformed ({e})") from None
