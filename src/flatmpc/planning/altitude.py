"""The altitude profile of a 3-D mission: ``h(t)``, a scalar B-spline on the planner's knots.

:func:`vertical_spec` reads a mission's altitudes (``None`` for a level mission) and
refuses a climb its leg cannot hold at the slowest airspeed; :func:`altitude_profile`
plans the minimum-jerk profile through the waypoints' altitudes at their times within the
climb, sink and vertical-acceleration limits (one convex QP, OSQP with solution polishing).
The planner (:mod:`flatmpc.planning.planner`) calls both and keeps every segment at least as long
as :meth:`VerticalSpec.min_durations`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp
from scipy.interpolate import BSpline

from flatmpc.errors import InfeasibleTrajectoryError, ScenarioError
from flatmpc.settings.limits import Limits
from flatmpc.settings.scenario import Mission
from flatmpc.planning.spline import basis_matrix, derivative_gram

__all__ = ["VerticalSpec", "vertical_spec", "altitude_profile"]

_CLIMB_DETOUR = 1.5             # a climb may need a path up to this times its leg's chord


@dataclass(frozen=True)
class VerticalSpec:
    """The vertical data of a mission that changes altitude.

    Attributes
    ----------
    altitudes : ndarray (n_wp,)
        Altitudes of the start and the waypoints [m].
    climb0, accel0 : float
        Climb rate [m/s] and vertical acceleration [m/s²] at the start (0 unless
        replanning in a climb).
    limits : Limits
        The climb, sink and vertical-acceleration limits.
    stretch : float
        Factor on :meth:`min_durations` (the planner raises it when a profile did not fit).
    """

    altitudes: np.ndarray
    climb0: float
    accel0: float
    limits: Limits
    stretch: float = 1.0

    def min_durations(self, margin: float) -> np.ndarray:
        """Shortest duration of each segment for its altitude change at the climb or sink
        limit (kept ``margin`` in reserve), times :attr:`stretch` [s]."""
        dh = np.diff(self.altitudes)
        rate = np.where(dh > 0, self.limits.climb_rate, self.limits.sink_rate) * (1 - margin)
        return self.stretch * 1.1 * np.abs(dh) / rate


def altitude_profile(knots: np.ndarray, degree: int, times: np.ndarray, tg: np.ndarray,
                     vertical: VerticalSpec, limits: Limits, margin: float,
                     constrained: bool = True) -> BSpline | None:
    """Minimum-jerk altitude ``h(t)`` on ``knots`` through the waypoint altitudes at
    ``times``, continuing the start's climb rate and vertical acceleration and ending
    level, with ``−sink ≤ ḣ ≤ climb`` and ``|ḧ| ≤ vertical_accel`` (each ``margin`` in
    reserve) on the collocation grid ``tg``: one convex QP, solved by OSQP with solution
    polishing (exact on the active constraints). ``None`` if it is infeasible. With
    ``constrained=False`` only the equalities hold (always solvable)."""
    n_c = len(knots) - degree - 1
    t0, tf = times[0], times[-1]
    E = sp.vstack([sp.csr_matrix(basis_matrix(knots, degree, times, 0)),
                   sp.csr_matrix(basis_matrix(knots, degree, [t0, tf], 1)),
                   sp.csr_matrix(basis_matrix(knots, degree, [t0, tf], 2))])
    e = np.concatenate([vertical.altitudes, [vertical.climb0, 0.0, vertical.accel0, 0.0]])
    D1 = sp.csr_matrix(basis_matrix(knots, degree, tg, 1))
    D2 = sp.csr_matrix(basis_matrix(knots, degree, tg, 2))
    m = (1.0 - margin) if constrained else 1e6
    A = sp.vstack([E, D1, D2], format="csc")
    lo = np.concatenate([e, np.full(tg.size, -limits.sink_rate * m),
                         np.full(tg.size, -limits.vertical_accel * m)])
    hi = np.concatenate([e, np.full(tg.size, limits.climb_rate * m),
                         np.full(tg.size, limits.vertical_accel * m)])
    H = derivative_gram(knots, degree, 3)
    H = sp.csc_matrix(H / max(float(np.abs(H).max()), 1e-300) + 1e-9 * np.eye(n_c))
    solver = osqp.OSQP()
    solver.setup(sp.triu(H, format="csc"), np.zeros(n_c), A, lo, hi, verbose=False, polishing=True,
                 eps_abs=1e-10, eps_rel=1e-10, max_iter=20000)
    res = solver.solve(raise_error=False)
    if res.info.status_val not in (1, 2) or res.x is None or not np.all(np.isfinite(res.x)):
        return None
    return BSpline(knots, np.asarray(res.x, float), degree, extrapolate=False)


def vertical_spec(mission: Mission, limits: Limits, chord: np.ndarray,
              start_climb: tuple[float, float] | None) -> VerticalSpec | None:
    """The altitude data of a mission that changes altitude (``None`` for a level one),
    after checking that every climb fits its leg at the slowest airspeed."""
    alts = np.concatenate([[float(mission.start[2])], mission.waypoints[:, 2]])
    climb0, accel0 = (0.0, 0.0) if start_climb is None else (float(start_climb[0]),
                                                              float(start_climb[1]))
    if not (math.isfinite(climb0) and math.isfinite(accel0)):
        raise ScenarioError(f"start_climb: expected finite (dh/dt, d2h/dt2), got {start_climb!r}")
    if np.all(alts == alts[0]) and climb0 == 0.0 and accel0 == 0.0:
        return None
    if not (-limits.sink_rate * 1.001 <= climb0 <= limits.climb_rate * 1.001):
        raise ScenarioError(f"start_climb: climb rate {climb0:.3f} m/s is outside "
                            f"[-limits.sink_rate, limits.climb_rate] = [{-limits.sink_rate}, "
                            f"{limits.climb_rate}]")
    v = VerticalSpec(alts, climb0, accel0, limits)
    need = v.min_durations(0.0) / 1.1 * limits.airspeed_min
    for i in np.flatnonzero(need > _CLIMB_DETOUR * chord):
        dh = alts[i + 1] - alts[i]
        name, rate = ("climb_rate", limits.climb_rate) if dh > 0 else ("sink_rate", limits.sink_rate)
        raise InfeasibleTrajectoryError(
            f"the {'climb' if dh > 0 else 'descent'} of {abs(dh):.0f} m from "
            f"{mission.point_name(i)} to {mission.point_name(i + 1)} "
            f"needs at least {abs(dh) / rate:.0f} s at limits.{name} = {rate:g} m/s, a path of "
            f"{need[i]:.0f} m at the slowest airspeed {limits.airspeed_min:g} m/s, but the two are "
            f"only {chord[i]:.0f} m apart (the planner makes no loops to gain or lose altitude; "
            f"add waypoints on the way)", constraint=name, waypoint=i + 1,
            excess=abs(dh) / (_CLIMB_DETOUR * chord[i] / limits.airspeed_min) - rate)
    return v
