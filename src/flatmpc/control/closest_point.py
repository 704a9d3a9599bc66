"""Closest-point re-timing of the virtual time τ: eq. (8.20) and the re-timing policy.

Path following replaces the absolute time of the reference by a virtual time τ chosen
on line: (8.20) picks the time of the point of the reference closest to the vehicle,

    τ_c(k) = argmin_{τ ∈ [τ(k−1), t_f]} ||z(τ) − p(k)||²,

searched forward only, so the vehicle can only advance along the path.

:class:`ClosestPoint` solves (8.20) in O(window) work per step:

1. a table of reference positions and velocities at a fixed step ``table_dt`` is built
   once in the constructor;
2. each :meth:`ClosestPoint.update` scans only the table entries inside the look-ahead
   window ``[τ_prev, min(τ_prev + window_s, t_f)]`` (vectorised, no global scan);
3. the best entry is refined by a safeguarded Newton iteration on
   ``g(τ) = (z(τ) − p)·ż(τ) = ½ d/dτ ||z(τ) − p||²`` inside the two table intervals
   around it, using the exact spline derivatives (the B-spline's pieces in local power
   form, built once, equal to ``trajectory.flat(t, nu)`` to rounding).

The window bounds how far τ may move in one step. It is what keeps a path that crosses
itself (a figure-eight) from making τ jump to a later pass: choose ``window_s`` shorter
than the virtual time between two passes through the same place and longer than the
largest advance of τ between two updates (``Te·(V + W)/V_ref``, a few ``Te``).
The window bounds one step, not the rate: where the distance decreases all along the
window (a vehicle far off the path, or far ahead of τ), τ goes to the window's end and
the next step continues from there — a descent, up to ``window_s`` per step, to the
first local minimum ahead. Near the path that minimum is the current pass; a vehicle
hundreds of metres off a self-crossing path can still slide to a later pass if the
distance keeps decreasing all the way to it.

The first search, :meth:`ClosestPoint.reset`, is *global* over
``[t_start, t_start + initial_window_s]`` (the whole reference by default): a vehicle
that starts far from the reference (the chapter's (−30, −800) of Fig. 8.9) joins the
path at its closest point, wherever that is. A near-tie (within 1 m or 25 %) goes to the
earliest pass: a closed mission (a survey that returns home) ends where it starts, and
a vehicle near home would otherwise join at the end and skip the whole mission (the
Zurich survey from 15 m east of home: 15 m from the start, 12.4 m from the return leg).

:class:`Retimer` combines (8.20) with the virtual-time update ``τ ← τ + α·Te`` of
(8.34) under a :class:`RetimingPolicy`: re-time every step (the chapter's (8.21)), or only
when the vehicle is farther than a threshold from its current reference point, as the
chapter's Sect. 8.5 discusses ("whenever the real trajectory steers too far away from the
reference, we have to recalculate the best time").
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from flatmpc.errors import ScenarioError
from flatmpc.planning.trajectory import Trajectory
from flatmpc.validate import positive

__all__ = ["ClosestPoint", "RetimingPolicy", "Retimer"]


class _Jet:
    """``(z, ż, z̈)`` of a trajectory's flat output at one scalar time, shape ``(3, n_z)``.

    The clamped B-spline is rewritten once as local Taylor polynomials on its knot
    intervals (coefficients ``z^(m)(x_i)/m!`` from the spline's own derivatives), so one
    evaluation is a bisection on the breakpoints and a ``(3, k+1) @ (k+1, n_z)`` product.
    Times are clipped to ``[t0, tf]``.
    """

    def __init__(self, trajectory: Trajectory) -> None:
        k = trajectory.degree
        br = np.unique(trajectory.spline.t[k:-k])
        self.t0, self.tf = float(br[0]), float(br[-1])
        # (n_int, k+1, n_z): Taylor coefficients of every polynomial piece at its left end
        self.coef = np.stack([trajectory.flat(br[:-1], m) / math.factorial(m)
                              for m in range(k + 1)], axis=1)
        self.breaks = br[:-1].tolist()
        m = np.arange(k + 1)
        self.expo = np.maximum(np.stack([m, m - 1, m - 2]), 0).astype(float)
        self.mult = np.stack([np.ones(k + 1), m, m * (m - 1)]).astype(float)

    def __call__(self, t: float) -> np.ndarray:
        t = min(max(t, self.t0), self.tf)
        i = bisect.bisect_right(self.breaks, t) - 1
        i = 0 if i < 0 else i
        h = t - self.breaks[i]
        return (self.mult * h ** self.expo) @ self.coef[i]


class ClosestPoint:
    """Forward-only closest point on a reference, eq. (8.20), in O(window) per step.

    Parameters
    ----------
    trajectory : Trajectory
        The reference; only its flat output ``z(τ) = (x, y)`` is used.
    window_s : float
        Look-ahead window [s of virtual time]: :meth:`update` searches
        ``τ ∈ [τ_prev, min(τ_prev + window_s, t_f)]``. It must be shorter than the time
        between two passes of the path near the same place (self-crossings) and longer
        than the advance of τ between two updates.
    table_dt : float
        Step of the pre-sampled table [s]; at most ``window_s``. The refinement is
        exact, the step only sets the cost of the coarse scan and the bracket
        (±1 table interval) inside which the distance must be unimodal.
    initial_window_s : float or None
        Span of the global first search of :meth:`reset` [s]; ``None`` = the whole
        reference.
    tol : float
        Convergence tolerance of the Newton refinement on τ [s].
    max_iter : int
        Largest number of refinement iterations per call.

    Attributes
    ----------
    t0, tf : float
        Time span of the reference [s].
    times : ndarray (n_tab,)
        Times of the table.
    distance : float
        Distance [m] from the last queried position to the point found (``nan`` after a
        non-finite position).

    Notes
    -----
    Cost per :meth:`update`: one vectorised pass over ``window_s / table_dt`` table
    entries, then typically 2–3 Newton iterations, each one evaluation of
    ``(z, ż, z̈)``; a few tens of µs, independent of the length of the reference.
    """

    #: The global first search (:meth:`reset`) takes the earliest pass whose distance is
    #: within ``max(TIE_M, TIE_FRACTION · d_min)`` of the closest one ``d_min`` [m, -].
    TIE_M = 1.0
    TIE_FRACTION = 0.25

    def __init__(self, trajectory: Trajectory, window_s: float = 5.0, table_dt: float = 0.05,
                 initial_window_s: float | None = None, tol: float = 1e-7,
                 max_iter: int = 8) -> None:
        if not isinstance(trajectory, Trajectory):
            raise ScenarioError(f"trajectory: expected a flatmpc.Trajectory, "
                                f"got {type(trajectory).__name__}")
        self.trajectory = trajectory
        self.window_s = positive("window_s", window_s)
        self.table_dt = positive("table_dt", table_dt)
        if self.table_dt > self.window_s:
            raise ScenarioError(f"table_dt: expected a value <= window_s = {self.window_s} s, "
                                f"got {self.table_dt}")
        self.initial_window_s = (None if initial_window_s is None
                                 else positive("initial_window_s", initial_window_s))
        self.tol = positive("tol", tol)
        if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
            raise ScenarioError(f"max_iter: expected an integer >= 1, got {max_iter!r}")
        self.max_iter = max_iter
        self.t0, self.tf = trajectory.t0, trajectory.tf
        n = max(2, int(math.ceil(trajectory.duration / self.table_dt - 1e-9)) + 1)
        self.times = np.linspace(self.t0, self.tf, n)
        self._dt = (self.tf - self.t0) / (n - 1)
        self._n = n
        z = trajectory.flat(self.times)
        zd = trajectory.flat(self.times, 1)
        self._zx, self._zy = np.ascontiguousarray(z[:, 0]), np.ascontiguousarray(z[:, 1])
        self._zdx, self._zdy = np.ascontiguousarray(zd[:, 0]), np.ascontiguousarray(zd[:, 1])
        self._tlist = self.times.tolist()
        self.jet = _Jet(trajectory)
        self.distance = float("nan")

    # ------------------------------------------------------------------ public API
    def reset(self, position: np.ndarray, t_start: float | None = None) -> float:
        """Global first search over ``[t_start, t_start + initial_window_s]``.

        Parameters
        ----------
        position : array_like (≥2,)
            Vehicle position ``(x, y, ...)`` [m]; only the first two entries are used.
        t_start : float, optional
            Earliest admissible time (default ``t0``).

        Returns
        -------
        float
            τ_c, the time of the closest point in that span. A non-finite position gives
            ``t_start`` (and :attr:`distance` ``nan``).
        """
        lo = self._check_tau("t_start", self.t0 if t_start is None else t_start)
        hi = self.tf if self.initial_window_s is None else min(lo + self.initial_window_s, self.tf)
        return self._search(position, lo, hi, earliest=True)

    def update(self, position: np.ndarray, tau_prev: float) -> float:
        """τ_c of (8.20) searched in ``[τ_prev, min(τ_prev + window_s, t_f)]``.

        Parameters
        ----------
        position : array_like (≥2,)
            Vehicle position [m]; only ``position[0:2]`` is used.
        tau_prev : float
            Previous virtual time; clipped to ``[t0, tf]``.

        Returns
        -------
        float
            τ_c ≥ τ_prev (monotone by construction). A non-finite position returns
            ``tau_prev`` unchanged (no re-timing on a bad measurement).
        """
        lo = self._check_tau("tau_prev", tau_prev)
        return self._search(position, lo, min(lo + self.window_s, self.tf))

    def locate(self, position: np.ndarray, tau_prev: float) -> tuple[float, float]:
        """``(τ_c, distance)``: :meth:`update` and the distance to ``z(τ_c)`` [m]."""
        tau = self.update(position, tau_prev)
        return tau, self.distance

    def point(self, tau: float) -> np.ndarray:
        """``z(τ)`` of shape ``(n_z,)`` (fast scalar evaluation; τ clipped to the span)."""
        return self.jet(float(tau))[0]

    # ------------------------------------------------------------------ internals
    def _check_tau(self, name: str, tau: float) -> float:
        tau = float(tau)
        if not math.isfinite(tau):
            raise ScenarioError(f"{name}: expected a finite time in s, got {tau!r}")
        return min(max(tau, self.t0), self.tf)

    def _search(self, position: np.ndarray, lo: float, hi: float, earliest: bool = False) -> float:
        px, py = float(position[0]), float(position[1])
        if not (math.isfinite(px) and math.isfinite(py)):
            self.distance = float("nan")
            return lo
        # coarse: table entries covering [lo, hi]
        i0 = min(int((lo - self.t0) / self._dt), self._n - 1)
        i1 = min(int(math.ceil((hi - self.t0) / self._dt - 1e-12)), self._n - 1)
        dx = self._zx[i0:i1 + 1] - px
        dy = self._zy[i0:i1 + 1] - py
        d2 = dx * dx + dy * dy
        j = int(np.argmin(d2))
        if earliest:
            # a near-tie goes to the earliest pass: the first entry within TIE of the
            # closest, then down to its local minimum (a closed mission ends where it
            # starts; joining at its end would skip the whole mission)
            dm = math.sqrt(float(d2[j]))
            lim = (dm + max(self.TIE_M, self.TIE_FRACTION * dm)) ** 2
            k = int(np.argmax(d2 <= lim))
            while k + 1 < d2.size and d2[k + 1] < d2[k]:
                k += 1
            j = k
        i = i0 + j
        ti = self._tlist[i]
        # bracket: the two table intervals around the best entry, inside the window
        a = max(self._tlist[i - 1] if i > 0 else ti, lo)
        b = min(self._tlist[i + 1] if i < self._n - 1 else ti, hi)
        t = min(max(ti, lo), hi)
        if b <= a:
            return self._finish(t, px, py)
        return self._refine(t, a, b, px, py)

    def _refine(self, t: float, a: float, b: float, px: float, py: float) -> float:
        """Safeguarded Newton on g(τ) = (z − p)·ż in [a, b] (minimum at an end allowed)."""
        jet = self.jet
        a_tried = b_tried = False
        for _ in range(self.max_iter):
            J = jet(t)
            ex, ey = J[0, 0] - px, J[0, 1] - py
            g = ex * J[1, 0] + ey * J[1, 1]
            h = J[1, 0] * J[1, 0] + J[1, 1] * J[1, 1] + ex * J[2, 0] + ey * J[2, 1]
            if (g > 0.0 and t <= a) or (g < 0.0 and t >= b):
                # distance increasing at the lower end (decreasing at the upper end):
                # the minimum over the bracket is that end
                self.distance = math.hypot(ex, ey)
                return t
            if h > 0.0 and abs(g) <= self.tol * h:      # Newton step below tolerance
                self.distance = math.hypot(ex, ey)
                return min(max(t - g / h, a), b)
            if g > 0.0:
                b, b_tried = t, True
            elif g < 0.0:
                a, a_tried = t, True
            else:
                self.distance = math.hypot(ex, ey)
                return t
            tn = t - g / h if h > 0.0 else math.nan
            if not a < tn < b:
                # Newton left the bracket (or the distance is locally concave): try the
                # end it points at once (a minimum at the window's end is then confirmed
                # in one step), otherwise bisect
                if g > 0.0 and not a_tried:
                    tn = a
                elif g < 0.0 and not b_tried:
                    tn = b
                else:
                    tn = 0.5 * (a + b)
            if abs(tn - t) <= self.tol:
                self.distance = math.hypot(ex, ey)
                return tn
            t = tn
        return self._finish(t, px, py)

    def _finish(self, t: float, px: float, py: float) -> float:
        z = self.jet(t)[0]
        self.distance = math.hypot(z[0] - px, z[1] - py)
        return t


@dataclass(frozen=True)
class RetimingPolicy:
    """When the virtual time is re-computed with (8.20).

    Attributes
    ----------
    threshold : float
        Re-time only when the vehicle is farther than this from its current reference
        point ``z(τ + α·Te)`` [m]; otherwise τ advances by ``α·Te`` as in (8.34).
        0 (the default) re-times every step, the chapter's (8.21).
    """

    threshold: float = 0.0

    def __post_init__(self) -> None:
        v = self.threshold
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ScenarioError(f"retime_threshold: expected a finite number >= 0 m, got {v!r}")
        object.__setattr__(self, "threshold", float(v))


class Retimer:
    """The virtual clock of the path-following modes: (8.20) under a :class:`RetimingPolicy`.

    Each :meth:`step` first advances ``τ ← min(τ + α·Te, t_f)`` ((8.34)); if the policy
    asks for it (every step, or when the vehicle is farther than ``threshold`` from
    ``z(τ)``), τ is replaced by the closest-point time searched forward from the
    *previous* τ, so a lagging vehicle holds τ back and a leading one pulls it forward.

    Parameters
    ----------
    closest : ClosestPoint
        The search structure (its window bounds the jump of one re-timing).
    Te : float
        Control period [s].
    policy : RetimingPolicy
        When to re-time.

    Attributes
    ----------
    tau : float
        Current virtual time [s].
    tau_c : float
        Closest-point time found at the last step (``nan`` if that step did not re-time).
    retimed : bool
        Whether the last step re-timed.
    distance : float
        Distance from the vehicle to ``z(tau)`` at the last step [m].
    """

    def __init__(self, closest: ClosestPoint, Te: float,
                 policy: RetimingPolicy = RetimingPolicy()) -> None:
        if not isinstance(closest, ClosestPoint):
            raise ScenarioError(f"closest: expected a ClosestPoint, got {type(closest).__name__}")
        self.closest = closest
        self.Te = positive("Te", Te)
        if not isinstance(policy, RetimingPolicy):
            raise ScenarioError(f"policy: expected a RetimingPolicy, got {type(policy).__name__}")
        self.policy = policy
        self.tau = closest.t0
        self.tau_c = float("nan")
        self.retimed = False
        self.distance = float("nan")

    def reset(self, position: np.ndarray, t_start: float | None = None) -> float:
        """Global first search (:meth:`ClosestPoint.reset`); returns and stores τ."""
        self.tau = self.closest.reset(position, t_start)
        self.tau_c = self.tau
        self.retimed = True
        self.distance = self.closest.distance
        return self.tau

    def step(self, position: np.ndarray, alpha: float = 1.0) -> float:
        """Advance the virtual time for the measurement ``position``; returns τ.

        Parameters
        ----------
        position : array_like (≥2,)
            Vehicle position [m].
        alpha : float
            Speed-profile factor of the step (1 in the ``path`` mode).
        """
        prev = self.tau
        pred = min(prev + float(alpha) * self.Te, self.closest.tf)
        thr = self.policy.threshold
        if thr > 0.0:
            z = self.closest.point(pred)
            d = math.hypot(float(position[0]) - z[0], float(position[1]) - z[1])
            if not d > thr:             # within the threshold (or a non-finite position)
                self.tau, self.tau_c, self.retimed, self.distance = pred, float("nan"), False, d
                return pred
        self.tau = self.closest.update(position, prev)
        self.tau_c = self.tau
        self.retimed = True
        self.distance = self.closest.distance
        return self.tau
