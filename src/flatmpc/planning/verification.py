"""Verification of a planned reference: every limit on a fine grid, every waypoint passed.

:func:`verify` evaluates the reference's inputs, input rates and (for a reference that
changes altitude) climb rate and vertical acceleration on a grid of
:data:`DEFAULT_POINTS_PER_SPAN` points per knot span (10× the planner's collocation grid)
plus every waypoint time, refines every local maximum of the grid by a golden-section
search between its two neighbours (so a peak between grid points is not missed), and
reports the worst value and the excess of each limit in :data:`CONSTRAINTS`. The planner
accepts a trajectory only if its report is ``ok``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flatmpc.settings.limits import Limits
from flatmpc.planning.trajectory import Trajectory

__all__ = ["verify", "VerificationReport", "CONSTRAINTS", "WAYPOINT_TOL_M", "UNITS",
           "DEFAULT_POINTS_PER_SPAN"]

#: Names of the verified limits, in report order (each is the :class:`Limits` field holding it);
#: the last three are checked on references that change altitude.
CONSTRAINTS = ("airspeed_min", "airspeed_max", "bank", "airspeed_rate", "bank_rate",
               "climb_rate", "sink_rate", "vertical_accel")
#: A verified trajectory passes every waypoint within this distance [m].
WAYPOINT_TOL_M = 1e-6
#: Unit of each limit, for messages.
UNITS = {"airspeed_min": "m/s", "airspeed_max": "m/s", "bank": "rad", "airspeed_rate": "m/s^2",
          "bank_rate": "rad/s", "climb_rate": "m/s", "sink_rate": "m/s", "vertical_accel": "m/s^2"}

#: Points per knot span of the verification grid (the planner collocates at 6).
DEFAULT_POINTS_PER_SPAN = 60
_VERIFY_TOL = 1e-9            # relative tolerance of the verification
_GOLDEN_ITERATIONS = 30       # shrinks the bracket (two grid intervals) by 0.618**30 ~ 5e-7
_INV_PHI = (np.sqrt(5.0) - 1.0) / 2.0


@dataclass(frozen=True)
class VerificationReport:
    """Worst values of the limited quantities on the verification grid.

    Attributes
    ----------
    airspeed_min, airspeed_max : float
        Extreme airspeeds [m/s].
    bank_max_abs : float
        Largest ``|Φ|`` [rad].
    airspeed_rate_max_abs : float
        Largest ``|dv_a/dt|`` [m/s²].
    bank_rate_max_abs : float
        Largest ``|dΦ/dt|`` [rad/s].
    waypoint_error_max_m : float
        Largest distance between a waypoint and the trajectory at its time [m] (3-D when
        the reference has an altitude profile).
    excess : dict
        Per limit in :data:`CONSTRAINTS`, the largest exceedance (0 if met), in the
        limit's unit.
    worst_time : dict
        Per limit, the time of its largest exceedance (or of its worst value).
    grid_points : int
        Number of verification points.
    altitude_min, altitude_max : float
        Extreme altitudes of the reference [m].
    climb_rate_max_abs : float
        Largest ``|dh/dt|`` [m/s] (0 for a level reference).
    vertical_accel_max_abs : float
        Largest ``|d²h/dt²|`` [m/s²].
    """

    airspeed_min: float
    airspeed_max: float
    bank_max_abs: float
    airspeed_rate_max_abs: float
    bank_rate_max_abs: float
    waypoint_error_max_m: float
    excess: dict[str, float]
    worst_time: dict[str, float]
    grid_points: int
    altitude_min: float = 0.0
    altitude_max: float = 0.0
    climb_rate_max_abs: float = 0.0
    vertical_accel_max_abs: float = 0.0

    @property
    def max_violation(self) -> float:
        """Largest exceedance of any limit (0 if every limit is met)."""
        return max(self.excess.values())

    def worst(self, limits: Limits) -> tuple[str, float]:
        """The limit exceeded most relative to its value, and that relative excess (0 if
        every limit is met)."""
        name = max(self.excess, key=lambda k: self.excess[k] / getattr(limits, k))
        return name, self.excess[name] / getattr(limits, name)

    @property
    def ok(self) -> bool:
        """True if every limit is met on the verification grid and every waypoint is
        passed within :data:`WAYPOINT_TOL_M`."""
        return self.max_violation == 0.0 and self.waypoint_error_max_m <= WAYPOINT_TOL_M


def verify(traj: Trajectory, limits: Limits, points_per_span: int | None = None) -> VerificationReport:
    """Check every limit of ``limits`` on a fine grid of ``traj``.

    The grid has ``points_per_span`` points per knot span (default: 10× the planner's
    collocation density) plus every waypoint time; each local maximum of a limited quantity
    on it is refined between its neighbouring grid points, so the report holds the
    trajectory's extremes (to about 1e-9 relative), not only the grid's.
    """
    k = traj.degree
    n = points_per_span or DEFAULT_POINTS_PER_SPAN
    spans = np.unique(traj.spline.t[k:-k])
    tt = np.unique(np.concatenate([np.linspace(a, b, n + 1) for a, b in zip(spans[:-1], spans[1:])]
                                  + [traj.waypoint_times]))
    vals = _limit_values(traj, limits, tt)
    names = list(vals)
    # every local maximum of the grid, refined between its neighbours: the report is the
    # trajectory's extreme, not the grid's
    t_star, v_star = _refine_maxima(
        lambda t: np.vstack(list(_limit_values(traj, limits, t).values())),
        tt, np.vstack(list(vals.values())))
    excess, worst_t, worst_v = {}, {}, {}
    for r, name in enumerate(names):
        i = int(np.argmax(v_star[r]))
        worst_v[name] = e = float(v_star[r, i])
        excess[name] = e if e > _VERIFY_TOL * getattr(limits, name) else 0.0
        worst_t[name] = float(t_star[r, i])
    for name in CONSTRAINTS:
        excess.setdefault(name, 0.0)
        worst_t.setdefault(name, float(traj.t0))
    d = traj.flat(traj.waypoint_times) - traj.waypoints[:, :2]
    if traj.waypoints.shape[1] > 2 and not traj.is_level:
        d = np.column_stack([d, traj.altitude_at(traj.waypoint_times) - traj.waypoints[:, 2]])
    wp_err = float(np.max(np.linalg.norm(d, axis=1)))
    h = traj.altitude_at(tt)
    if traj.is_level:
        climb_abs = accel_abs = 0.0
    else:
        climb_abs = max(worst_v["climb_rate"] + limits.climb_rate,
                        worst_v["sink_rate"] + limits.sink_rate)
        accel_abs = worst_v["vertical_accel"] + limits.vertical_accel
    return VerificationReport(
        airspeed_min=limits.airspeed_min - worst_v["airspeed_min"],
        airspeed_max=worst_v["airspeed_max"] + limits.airspeed_max,
        bank_max_abs=worst_v["bank"] + limits.bank,
        airspeed_rate_max_abs=worst_v["airspeed_rate"] + limits.airspeed_rate,
        bank_rate_max_abs=worst_v["bank_rate"] + limits.bank_rate, waypoint_error_max_m=wp_err,
        excess=excess, worst_time=worst_t, grid_points=int(tt.size),
        altitude_min=float(h.min()), altitude_max=float(h.max()),
        climb_rate_max_abs=float(climb_abs), vertical_accel_max_abs=float(accel_abs))


def _limit_values(traj: Trajectory, limits: Limits, t: np.ndarray) -> dict[str, np.ndarray]:
    """Each limited quantity minus its limit at the times ``t`` (positive: violated)."""
    q = traj.system.q
    fl = traj.flags(t, q + 1)          # one evaluation of the spline for inputs and rates
    u = traj.system.input(fl[:q + 1])
    du = traj.system.input_rate(fl)
    vals = {
        "airspeed_min": limits.airspeed_min - u[:, 0],
        "airspeed_max": u[:, 0] - limits.airspeed_max,
        "bank": np.abs(u[:, 1]) - limits.bank,
        "airspeed_rate": np.abs(du[:, 0]) - limits.airspeed_rate,
        "bank_rate": np.abs(du[:, 1]) - limits.bank_rate,
    }
    if not traj.is_level:
        hd = traj.altitude_at(t, 1)
        vals["climb_rate"] = hd - limits.climb_rate
        vals["sink_rate"] = -hd - limits.sink_rate
        vals["vertical_accel"] = np.abs(traj.altitude_at(t, 2)) - limits.vertical_accel
    return vals


def _refine_maxima(f, tt: np.ndarray, V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Times and values of the maxima of the quantities ``V`` (one per row) sampled at the
    grid ``tt``: each interior local maximum of a row is replaced by the maximum a
    golden-section search finds on its two neighbouring grid intervals, where larger.

    ``f(t)`` evaluates every quantity at the times ``t`` (rows as in ``V``); all maxima of
    all rows are searched at once, one call of ``f`` per iteration.
    """
    q, j = np.nonzero((V[:, 1:-1] > V[:, :-2]) & (V[:, 1:-1] >= V[:, 2:]))
    T, Vout = np.broadcast_to(tt, V.shape).copy(), V.copy()
    if q.size == 0:
        return T, Vout
    i = j + 1
    cols = np.arange(q.size)

    def g(t):
        return f(t)[q, cols]

    a, b = tt[i - 1], tt[i + 1]
    c, d = b - _INV_PHI * (b - a), a + _INV_PHI * (b - a)
    fc, fd = g(c), g(d)
    for _ in range(_GOLDEN_ITERATIONS):
        left = fc >= fd                     # the maximum lies in [a, d], else in [c, b]
        a, b = np.where(left, a, c), np.where(left, d, b)
        c, d = np.where(left, b - _INV_PHI * (b - a), d), np.where(left, c, a + _INV_PHI * (b - a))
        f_new = g(np.where(left, c, d))
        fc, fd = np.where(left, f_new, fd), np.where(left, fc, f_new)
    t_ref, v_ref = np.where(fc >= fd, c, d), np.maximum(fc, fd)
    better = v_ref > V[q, i]
    T[q[better], i[better]] = t_ref[better]
    Vout[q[better], i[better]] = v_ref[better]
    return T, Vout
