"""Flat trajectory generation through waypoints under input and rate limits.

The flat output ``z(t) = (x(t), y(t))`` is a clamped B-spline (8.4) of degree ``k >= 4``
(5 by default) with simple knots, at least four spans per segment of the first time
allocation and at most 8 s apart, so it is ``C^(k-1)``: heading, airspeed and bank are
continuous, and so are their rates.

Method (sequential convex programming with a quadratic-penalty continuation)
----------------------------------------------------------------------------
The control points minimise the integrated squared jerk ``∫ ||z⃛||² dt`` (plus a weight
on the tangential acceleration, which keeps the airspeed steady) subject to

* interpolation ``z(t_i) = w_i`` at every waypoint time (exact, equality constraints),
* a start in steady flight: ``ż(t0) = v0 (cos Ψ0, sin Ψ0)``, ``z̈(t0) = z⃛(t0) = 0``, and a
  straight, steady end ``z̈(tf) = z⃛(tf) = 0``,
* the limits, written along the unit tangent ``e`` and right normal ``n`` of the
  previous iterate (with ``ψ̇`` and ``Φ`` of the previous iterate), which makes each of
  them linear in the control points:

  - airspeed ``v_a = e·ż`` in ``[v_min, v_max]``,
  - airspeed rate ``v̇_a = e·z̈``, ``|v̇_a| <= a_max``,
  - bank ``tan Φ = n·z̈ / g``, ``|Φ| <= Φ_max``,
  - bank rate ``Φ̇ = cos²Φ (n·z⃛ − ψ̇ e·z̈) / g``, ``|Φ̇| <= Φ̇_max``,

  on a collocation grid (6 points per knot span). Each iteration is one KKT solve
  (dense, or sparse banded for long missions): rows that violate their interval are pulled to it by a quadratic penalty whose
  weight grows fourfold while the row stays violated (a penalty continuation); the
  iteration stops when no row is violated, or gives up when the violation grows.

These linearisations are exact at convergence (``e``, ``n`` are then the spline's own).

Time allocation per segment: the intermediate waypoints' times are unknowns of the same
iteration (``z(t_i + δ_i) ≈ B(t_i) c + ż(t_i) δ_i = w_i``, in a trust region), so each
segment's duration grows or shrinks with the control points; the last iterations at fixed
times make the interpolation exact. A cruise speed sets the total duration: for
``objective="duration"`` the fastest one that verifies, searched over the whole speed box;
for ``"smoothness"`` the given (or mid-range) one, or the nearest that verifies. A steady
tuning is tried first and a flexible one (freer times) where it does not verify; a verified
pass whose path came out shorter is followed by one on its own arc lengths (the best
verified pass is kept); near misses are retried with a larger reserve.

A mission whose waypoints change altitude also gets ``h(t)``, a scalar B-spline on the same
knots: the minimum-jerk profile through the waypoints' altitudes within the climb, sink and
vertical-acceleration limits (one convex QP, OSQP), with every segment at least as long as
its climb needs.

Every result is **verified** on a grid 10× finer than the collocation grid with the full
limits; if no allocation verifies, :class:`InfeasibleTrajectoryError` names the limit,
the nearest waypoint, the speeds tried and the excess, and a reason where one holds (a leg
shorter than the tightest turn's diameter, a climb its leg cannot hold).
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.interpolate import BSpline

from flatmpc.planning.altitude import VerticalSpec, altitude_profile, vertical_spec
from flatmpc.planning.detours import (Detour, LegNeeds, find_detours, insert_detours,
                                     turn_radius)
from flatmpc.errors import DetourWarning, InfeasibleTrajectoryError, ScenarioError
from flatmpc.settings.limits import Limits
from flatmpc.models.uav3dof import G, UAV3DOF
from flatmpc.settings.scenario import Mission, PlannerSettings, Scenario
from flatmpc.planning.spline import basis_matrix, clamped_knots, derivative_gram, design_matrix
from flatmpc.planning.trajectory import Trajectory
from flatmpc.planning.verification import CONSTRAINTS, UNITS, VerificationReport, verify

__all__ = ["plan", "plan_trajectory", "plan_scenario", "verify", "Plan", "VerificationReport",
           "CONSTRAINTS"]

_COLLOCATION_PER_SPAN = 6     # constraint points per knot span
_INTERIOR_KNOTS = 3           # least number of extra knots per waypoint segment
_KNOT_DT = 8.0                # s, largest knot spacing
_PENALTY_MAX = 1e9             # largest penalty weight (keeps the KKT system well conditioned)
_PENALTY0 = 10.0              # first weight of a violated limit row (cost normalised to ~1)
#: (tangential-acceleration weight, waypoint-time proximal weight) of the two tunings: a
#: steady one (airspeed nearly constant, times close to the first allocation) tried first,
#: and a flexible one (segment durations move freely) where the steady one does not verify
_TUNINGS = ((10.0, 1.0), (1.0, 1e-2))
_SCP_ITERS = 40
_MAX_LENGTH_FACTOR = 20.0      # a path 20x its first length estimate has diverged
_PROX0 = 1e-3
_PROX_MAX = 10.0
_TIME_TOL = 1e-2              # s, waypoint-time steps below this count as converged
_FIXED_ITERS = 8              # iterations at fixed times after the free-time phase
_TRUST0 = 0.05                # first waypoint-time trust region, fraction of a segment
_TRUST_MAX = 0.2
_SPEED_FRACTIONS = (0.5, 0.75, 0.25, 0.9, 0.1, 0.6, 0.4, 0.0)   # of the speed box
_SMOOTH_STEPS = (0.0, -0.03, 0.03, -0.06, 0.06, -0.1, 0.1)    # relative to the cruise speed
_BISECTIONS = 4
_LENGTH_PASSES = 2              # arc-length passes after a verified attempt
_NEAR_MISS = 0.1                # relative excess below which a failed attempt is retried
_DENSE_MAX = 240              # unknowns up to which the KKT system is solved dense
_MIN_SEGMENT_M = 1.0          # consecutive waypoints closer than this are duplicates
_MAX_LEG_M = 200e3            # a leg longer than this is refused as a mistake
_DETOUR_ROUNDS = 4            # refusals after which detours are widened no more
_DETOUR_SCALE_MAX = 4.0       # widest turn detour, times its first radius


@dataclass(frozen=True)
class Plan:
    """A planned, verified trajectory with how it was obtained.

    Attributes
    ----------
    trajectory : Trajectory
        The reference.
    report : VerificationReport
        Its verification on the fine grid.
    solve_s : float
        Wall time of planning and verification [s].
    cruise_speed : float
        Cruise speed of the time allocation [m/s].
    qp_solves : int
        Number of QPs solved.
    info : dict
        Further details of the solve.
    detours : tuple of Detour
        The detours added to legs too short for what they ask (empty when none was
        needed); the trajectory passes their via points but lists only the mission's
        waypoints.
    """

    trajectory: Trajectory
    report: VerificationReport
    solve_s: float
    cruise_speed: float
    qp_solves: int
    info: dict = field(default_factory=dict)
    detours: tuple[Detour, ...] = ()


# ----------------------------------------------------------------------------- checks
def _validate(points: np.ndarray, name_of: Callable[[int], str] | None = None) -> None:
    if points.shape[0] < 2:
        raise ScenarioError("mission.waypoints: expected at least one waypoint besides the start")
    if not np.all(np.isfinite(points)):
        i = int(np.argwhere(~np.isfinite(points))[0, 0])
        raise ScenarioError(f"mission.waypoints[{i - 1}]: expected finite coordinates, got "
                            f"{points[i].tolist()}")
    seg = np.hypot(*np.diff(points, axis=0).T)
    for i, L in enumerate(seg):
        if L < _MIN_SEGMENT_M:
            what = "mission.start" if i == 0 else f"mission.waypoints[{i - 1}]"
            raise ScenarioError(
                f"mission.waypoints[{i}]: duplicate of {what} (only {L:.3g} m apart; "
                f"expected consecutive points at least {_MIN_SEGMENT_M} m apart)")
        if L > _MAX_LEG_M:
            where = name_of(i + 1) if name_of is not None else f"mission.waypoints[{i}]"
            raise ScenarioError(
                f"{where}: {L / 1e3:.0f} km from the point before; expected legs of at most "
                f"{_MAX_LEG_M / 1e3:.0f} km (a mistyped coordinate or unit?)")


# ------------------------------------------------------------------------------ the QP
class _SplineQP:
    """The control-point QP for one time allocation (built once, iterated by SCP)."""

    def __init__(self, points: np.ndarray, times: np.ndarray, degree: int, start_flags: np.ndarray,
                 limits: Limits, margin: float) -> None:
        n_int = np.maximum(_INTERIOR_KNOTS, np.ceil(np.diff(times) / _KNOT_DT).astype(int) - 1)
        self.knots = clamped_knots(times, degree, n_int)
        self.n_c = len(self.knots) - degree - 1
        spans = np.unique(self.knots[degree:-degree])
        tg = np.concatenate([np.linspace(a, b, _COLLOCATION_PER_SPAN, endpoint=False)
                             for a, b in zip(spans[:-1], spans[1:])] + [spans[-1:]])
        self.tg = tg
        # dense matrices for small problems (lower overhead), sparse beyond: every basis
        # row touches degree+1 coefficients, so memory and work stay linear in the size
        self.sparse = 2 * self.n_c > _DENSE_MAX
        # derivative bases 1..3 (the limits need ż, z̈, z⃛; positions are equality rows)
        basis = design_matrix if self.sparse else basis_matrix
        self.D = {nu: basis(self.knots, degree, tg, nu) for nu in (1, 2, 3)}
        absum = abs(self.D[1]) + abs(self.D[2]) + abs(self.D[3])
        pattern = sp.csr_matrix(absum > 0)
        pattern.sort_indices()
        r, cidx = pattern.nonzero()
        self.pcount = np.diff(pattern.indptr)
        self.pvals = {nu: np.asarray(self.D[nu][r, cidx]).ravel() for nu in (1, 2, 3)}
        nnz = r.size
        X = sp.csr_matrix((np.arange(1, nnz + 1, dtype=float), pattern.indices, pattern.indptr),
                          shape=pattern.shape)
        Y = sp.csr_matrix((np.arange(nnz + 1, 2 * nnz + 1, dtype=float), pattern.indices,
                           pattern.indptr), shape=pattern.shape)
        XY = sp.hstack([X, Y], format="csr")
        XY.sort_indices()
        self.pperm = XY.data.astype(np.int64) - 1
        self.M_indices = np.tile(XY.indices, 4)
        self.M_indptr = np.concatenate([XY.indptr[:-1] + i * XY.nnz for i in range(4)] + [[4 * XY.nnz]])
        # equality constraints (per axis, identical rows for x and y). The start and the
        # last waypoint are pinned at t0 and tf; the intermediate waypoints' times are
        # free (see :meth:`solve`), their rows are rebuilt at every iteration.
        t0, tf = times[0], times[-1]
        def rows_at(ts: list[float], nu: int) -> np.ndarray:
            if self.sparse:
                return design_matrix(self.knots, degree, ts, nu).toarray()
            return basis_matrix(self.knots, degree, ts, nu)

        E = [rows_at([t0, tf], 0), rows_at([t0], 1), rows_at([t0, tf], 2), rows_at([t0, tf], 3)]
        self.E = np.vstack(E)
        # rows: start, last waypoint, ż(t0), z̈(t0), z̈(tf), z⃛(t0), z⃛(tf)
        self.e_rhs = np.vstack([points[0], points[-1], start_flags[0], start_flags[1], np.zeros(2),
                                start_flags[2], np.zeros(2)])
        self.w_free = points[1:-1]
        self.degree = degree
        H1 = derivative_gram(self.knots, degree, 3, sparse=self.sparse)
        self.H1 = H1
        n_c = self.n_c
        m_e = self.E.shape[0]
        E2 = np.zeros((2 * m_e, 2 * n_c))
        E2[:m_e, :n_c] = self.E
        E2[m_e:, n_c:] = self.E
        self.E2 = sp.csr_matrix(E2)
        if self.sparse:
            self.Hj_s = sp.block_diag([H1, H1], format="csr")
        else:
            self.Hj = np.zeros((2 * n_c, 2 * n_c))
            self.Hj[:n_c, :n_c] = H1
            self.Hj[n_c:, n_c:] = H1
        self.beq = np.concatenate([self.e_rhs[:, 0], self.e_rhs[:, 1]])
        self.dt_g = np.gradient(tg)
        m = margin
        dv = limits.airspeed_max - limits.airspeed_min
        self.v_lo = limits.airspeed_min + m * dv
        self.v_hi = limits.airspeed_max - m * dv
        self.a_max = limits.airspeed_rate * (1 - m)
        self.phidot_max = limits.bank_rate * (1 - m)
        self.tan_max = math.tan(limits.bank * (1 - m))
        self.solves = 0

    def waypoint_rows(self, times: np.ndarray) -> sp.csr_matrix:
        """Position basis at the intermediate waypoints' times ``times[1:-1]`` (sparse)."""
        if times.size <= 2:
            return sp.csr_matrix((0, self.n_c))
        tw = np.clip(times[1:-1], self.knots[self.degree], self.knots[-self.degree - 1])
        return BSpline.design_matrix(tw, self.knots, self.degree).tocsr()

    def unconstrained(self, times: np.ndarray) -> np.ndarray:
        """Minimum-jerk interpolant at the waypoint times ``times``, coefficients (n_c, 2)."""
        n = self.n_c
        rhs = np.vstack([np.zeros((n, 2)), self.e_rhs, self.w_free])
        if self.sparse:
            E = sp.vstack([sp.csr_matrix(self.E), self.waypoint_rows(times)], format="csr")
            K = sp.bmat([[self.H1, E.T], [E, None]], format="csc")
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("error", spla.MatrixRankWarning)
                    sol = spla.splu(K).solve(rhs)
                if np.all(np.isfinite(sol)):
                    return sol[:n]
            except (RuntimeError, spla.MatrixRankWarning):
                pass
            # a singular KKT (too few waypoints for the jerk's null space): least squares
            sol = np.column_stack([spla.lsqr(K, rhs[:, j], atol=1e-14, btol=1e-14,
                                             iter_lim=20 * K.shape[0])[0] for j in range(2)])
            return sol[:n]
        E = np.vstack([self.E, self.waypoint_rows(times).toarray()])
        m = E.shape[0]
        K = np.block([[self.H1, E.T], [E, np.zeros((m, m))]])
        sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
        return sol[:n]

    def rows(self, c_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Limit rows linearised at ``c_prev``: ``(M (4 n_g, 2 n_c), lo, hi)`` in units of
        their limits (rows: airspeed, airspeed rate, bank, bank rate)."""
        D1, D2, D3 = self.D[1], self.D[2], self.D[3]
        zd, zdd = D1 @ c_prev, D2 @ c_prev
        v = np.maximum(np.hypot(zd[:, 0], zd[:, 1]), 1e-6)
        e = zd / v[:, None]
        nrm = np.column_stack([-e[:, 1], e[:, 0]])
        psidot = (e[:, 0] * zdd[:, 1] - e[:, 1] * zdd[:, 0]) / v
        tanphi = (nrm * zdd).sum(1) / G
        cos2 = 1.0 / (1.0 + tanphi**2)
        n_g = self.tg.size

        sb = (cos2 / (G * self.phidot_max))[:, None]
        # row weights along the tangent/normal for each block, on D1, D2, D3
        blocks = [
            ((e / self.v_hi, D1, 1),),
            ((e / self.a_max, D2, 2),),
            ((nrm / (G * self.tan_max), D2, 2),),
            ((nrm * sb, D3, 3), (-psidot[:, None] * e * sb, D2, 2)),
        ]
        if not self.sparse:
            M = np.vstack([sum(np.hstack([w[:, :1] * D, w[:, 1:] * D]) for w, D, _ in blk)
                           for blk in blocks])
        else:
            vals = []
            for blk in blocks:
                vx = sum(self.pvals[nu] * np.repeat(w[:, 0], self.pcount) for w, _, nu in blk)
                vy = sum(self.pvals[nu] * np.repeat(w[:, 1], self.pcount) for w, _, nu in blk)
                vals.append(np.concatenate([vx, vy])[self.pperm])
            M = sp.csr_matrix((np.concatenate(vals), self.M_indices, self.M_indptr),
                              shape=(4 * n_g, 2 * self.n_c))
        lo = np.concatenate([np.full(n_g, self.v_lo / self.v_hi), -np.ones(3 * n_g)])
        hi = np.ones(4 * n_g)
        return M, lo, hi

    def solve(self, c_prev: np.ndarray, times: np.ndarray, weights: np.ndarray, cost_scale: float,
              accel_weight: float, prox: float = 0.0, time_weight: float | None = None,
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One penalty-SCP step linearised at ``c_prev`` and the waypoint times ``times``.

        Minimises ``J_jerk / cost_scale + accel_weight ∫ (e·z̈ / a_max)² dt
        + Σ_g w_g (m_g·c − clip(m_g·c_prev, lo_g, hi_g))²`` subject to the equality
        constraints, by one KKT solve. Rows whose current value lies outside its
        interval are pulled to the nearest bound with weight ``w_g``; the caller raises
        ``w_g`` where a limit stays violated (a quadratic-penalty continuation). A proximal
        term ``prox · h̄ ||c − c_prev||²`` (``h̄`` the mean Hessian diagonal) damps the
        step where the linearisation is poor (Levenberg–Marquardt style).

        With ``time_weight`` given, the intermediate waypoints' times are unknowns too:
        their rows are ``z(t_i + δ_i) ≈ B(t_i) c + ż_prev(t_i) δ_i = w_i`` and
        ``time_weight · h̄ · δ_i²`` is added to the cost, so each segment's duration
        grows or shrinks where that lowers the jerk, the speed changes and the
        violations. With ``time_weight=None`` the times are fixed (exact interpolation).

        Returns the new coefficients ``(n_c, 2)``, the time steps ``δ`` (zeros when the
        times are fixed) and the relative violations ``(4 n_g,)`` of the previous iterate.
        """
        n = self.n_c
        n_f = self.w_free.shape[0]
        free = time_weight is not None and n_f > 0
        M, lo, hi = self.rows(c_prev)
        x_prev = np.concatenate([c_prev[:, 0], c_prev[:, 1]])
        val = M @ x_prev
        viol = np.maximum(val - hi, lo - val).clip(min=0.0)
        target = np.clip(val, lo + 0.02 * (hi - lo), hi - 0.02 * (hi - lo))
        n_g = self.tg.size
        dt = self.dt_g
        w = weights * np.tile(dt, 4)
        w[n_g:2 * n_g] += accel_weight * dt
        acc_t = target.copy()
        acc_t[n_g:2 * n_g] = np.where(weights[n_g:2 * n_g] > 0, target[n_g:2 * n_g], 0.0)
        Bw = self.waypoint_rows(times)
        z0 = sp.csr_matrix((n_f, n))
        Ew = sp.bmat([[Bw, z0], [z0, Bw]], format="csr")           # (2 n_f, 2 n)
        if free:
            zd = BSpline(self.knots, c_prev, self.degree)(times[1:-1], 1)
            Dt = sp.vstack([sp.diags(zd[:, 0]), sp.diags(zd[:, 1])], format="csr")
        n_t = n_f if free else 0
        n_e = self.beq.size + 2 * n_f
        rhs = np.zeros(2 * n + n_t + n_e)
        rhs[2 * n + n_t:] = np.concatenate([self.beq, self.w_free[:, 0], self.w_free[:, 1]])
        if self.sparse:
            MW = (sp.diags(w) @ M).T
            H = self.Hj_s / cost_scale + MW @ M
            rhs[:2 * n] = MW @ acc_t
            hbar = float(H.diagonal().mean())
            if prox > 0:
                H = H + prox * hbar * sp.identity(2 * n)
                rhs[:2 * n] += prox * hbar * x_prev
            # the equality rows are scaled by h̄ so that they weigh like the Hessian (the
            # penalty weights grow large: an unbalanced KKT loses the interpolation accuracy)
            rhs[2 * n + n_t:] *= hbar
            if free:
                Ht = sp.identity(n_f) * (time_weight * hbar)
                Aeq = sp.bmat([[self.E2, None], [Ew, Dt]], format="csr") * hbar
                K = sp.bmat([[H, None, Aeq[:, :2 * n].T], [None, Ht, Aeq[:, 2 * n:].T],
                             [Aeq[:, :2 * n], Aeq[:, 2 * n:], None]], format="csc")
            else:
                Aeq = sp.vstack([self.E2, Ew], format="csr") * hbar
                K = sp.bmat([[H, Aeq.T], [Aeq, None]], format="csc")
            lu = spla.splu(K)
            x = lu.solve(rhs)
            x += lu.solve(rhs - K @ x)        # one step of iterative refinement
        else:
            MW = (M * w[:, None]).T
            H = self.Hj / cost_scale + MW @ M
            rhs[:2 * n] = MW @ acc_t
            hbar = float(np.diag(H).mean())
            if prox > 0:
                H[np.diag_indices(2 * n)] += prox * hbar
                rhs[:2 * n] += prox * hbar * x_prev
            nv = 2 * n + n_t
            K = np.zeros((nv + n_e, nv + n_e))
            K[:2 * n, :2 * n] = H
            Aeq = np.zeros((n_e, nv))
            Aeq[: self.beq.size, :2 * n] = self.E2.toarray()
            Aeq[self.beq.size:, :2 * n] = Ew.toarray()
            if free:
                K[2 * n:nv, 2 * n:nv] = np.eye(n_f) * (time_weight * hbar)
                Aeq[self.beq.size:, 2 * n:nv] = Dt.toarray()
            Aeq *= hbar                       # balanced KKT (see the sparse branch)
            rhs[nv:] *= hbar
            K[nv:, :nv] = Aeq
            K[:nv, nv:] = Aeq.T
            lu = sla.lu_factor(K, check_finite=False)
            x = sla.lu_solve(lu, rhs, check_finite=False)
            x += sla.lu_solve(lu, rhs - K @ x, check_finite=False)   # iterative refinement
        self.solves += 1
        delta = x[2 * n:2 * n + n_t] if free else np.zeros(n_f)
        return np.column_stack([x[:n], x[n:2 * n]]), delta, viol


def _fit_durations(seg: np.ndarray, seg_min: np.ndarray, total: float) -> np.ndarray:
    """The durations nearest ``seg`` in ratio that are ``>= seg_min`` and add up to
    ``total`` (the knots fix the whole duration): segments at their minimum are held
    there and the others scaled, until none is below its minimum."""
    seg = np.maximum(seg, seg_min)
    for _ in range(seg.size + 1):
        low = seg <= seg_min
        free = total - seg_min[low].sum()
        scale = free / max(seg[~low].sum(), 1e-300)
        new = np.where(low, seg_min, seg * scale)
        if np.all(new >= seg_min - 1e-12):
            return new
        seg = np.maximum(new, seg_min)
    return seg


def _arc_lengths(knots: np.ndarray, k: int, c: np.ndarray, times: np.ndarray) -> np.ndarray:
    d = BSpline(knots, c, k).derivative(1)
    gx, gw = np.polynomial.legendre.leggauss(24)
    out = []
    for a, b in zip(times[:-1], times[1:]):
        tt = 0.5 * (a + b) + 0.5 * (b - a) * gx
        zd = d(tt)
        out.append(0.5 * (b - a) * float(gw @ np.hypot(zd[:, 0], zd[:, 1])))
    return np.array(out)


def _initial_lengths(points: np.ndarray, heading0: float, chord: np.ndarray, limits: Limits) -> np.ndarray:
    """First guess of the segments' arc lengths: the chord plus the extra length of turning
    onto it (heading change ``Δψ`` at the segment's start, at a turn radius of twice the
    tightest one at mid-range airspeed; the SCP then moves the waypoint times): ``L = chord + R (|Δψ| − sin|Δψ|)``."""
    d = np.diff(points, axis=0)
    psi = np.arctan2(d[:, 1], d[:, 0])
    incoming = np.concatenate([[heading0], psi[:-1]])
    dpsi = np.abs((psi - incoming + np.pi) % (2 * np.pi) - np.pi)
    v = 0.5 * (limits.airspeed_min + limits.airspeed_max)
    radius = 2.0 * turn_radius(v, limits.bank)
    return chord + radius * (dpsi - np.sin(dpsi)) + 0.02 * chord


def _attempt(points: np.ndarray, seg_len: np.ndarray, cruise: float, degree: int,
             start_flags: np.ndarray | None, heading0: float, v_start: float | None, limits: Limits,
             margin: float, vertical: VerticalSpec | None = None,
             tuning: tuple[float, float] = _TUNINGS[0],
             ) -> tuple[Trajectory, VerificationReport, int, np.ndarray]:
    """Plan for one cruise speed; returns (trajectory, report, qp solves, segment lengths).

    The total duration is ``Σ seg_len / cruise``; the first allocation gives each segment
    its share of it, then the SCP moves the intermediate waypoints' times with the
    control points (each segment's duration free to grow or shrink), and a last few
    iterations at fixed times make the interpolation exact. With ``vertical`` (a mission
    that changes altitude) no segment is shorter than its climb needs, and the altitude
    profile is planned on the same knots and waypoint times (:func:`~flatmpc.planning.altitude.altitude_profile`).
    """
    if start_flags is None:   # steady, wings-level start
        v = v_start if v_start is not None else cruise
        start_flags = np.array([[v * math.cos(heading0), v * math.sin(heading0)], [0.0, 0.0], [0.0, 0.0]])
    t_min = vertical.min_durations(margin) if vertical is not None else np.zeros(seg_len.size)
    times = np.concatenate([[0.0], np.cumsum(np.maximum(seg_len / cruise, t_min))])
    qp = _SplineQP(points, times, degree, start_flags, limits, margin)
    c, times = _scp(qp, qp.unconstrained(times), times, t_min, tuning)
    spline = BSpline(qp.knots, c, degree, extrapolate=False)
    if vertical is None:
        traj = Trajectory(spline, UAV3DOF(), 0.0, times, points)
    else:
        h = altitude_profile(qp.knots, degree, times, qp.tg, vertical, limits, margin)
        if h is None:   # no profile within the limits: the unconstrained one, for the report
            h = altitude_profile(qp.knots, degree, times, qp.tg, vertical, limits, margin,
                                  constrained=False)
        wps = np.column_stack([points, vertical.altitudes])
        traj = Trajectory(spline, UAV3DOF(), float(vertical.altitudes[0]), times, wps,
                          altitude_spline=h)
    return traj, verify(traj, limits), qp.solves, _arc_lengths(qp.knots, degree, c, times)


def _scp(qp: _SplineQP, c: np.ndarray, times: np.ndarray, t_min: np.ndarray,
         tuning: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Penalty SCP from ``(c, times)``: free waypoint times until no limit row is violated
    and the times settle, then a few iterations at fixed times for an exact interpolation.
    No segment becomes shorter than ``t_min`` [s]; ``tuning`` is one of :data:`_TUNINGS`.
    Returns the last ``(c, times)``."""
    accel_weight, time_weight = tuning
    cost0 = max(float(np.sum(c * (qp.H1 @ c))), 1e-12)
    weights = np.zeros(4 * qp.tg.size)
    worst: list[float] = []
    prox = 0.0
    # no segment shrinks below a quarter of its share, nor below what its climb needs
    seg_min = np.maximum(0.25 * np.diff(times), t_min)
    fixed_iters = 0
    trust = _TRUST0
    for _it in range(_SCP_ITERS):
        free = fixed_iters == 0
        c_new, delta, viol = qp.solve(c, times, weights, cost0, accel_weight, prox,
                                      time_weight if free else None)
        if not np.all(np.isfinite(c_new)) or not np.all(np.isfinite(delta)):
            break   # numerically broken step: keep the last finite iterate
        c = c_new
        if free and delta.size:
            # trust region: a waypoint moves at most a fraction ``trust`` of its
            # neighbouring segments; it grows while the violation falls
            seg = np.diff(times)
            radius = trust * np.minimum(seg[:-1], seg[1:])
            times = times.copy()
            times[1:-1] += np.clip(delta, -radius, radius)
            seg = _fit_durations(np.diff(times), seg_min, float(times[-1]))
            times = np.concatenate([[0.0], np.cumsum(seg)])
            times[-1] = qp.knots[-1]
        bad = viol > 0
        step = float(np.max(np.abs(delta))) if delta.size else 0.0
        if not free:
            fixed_iters += 1
            if (not bad.any() and fixed_iters > 1) or fixed_iters > _FIXED_ITERS:
                break
        elif not bad.any() and _it > 1 and step < _TIME_TOL:
            fixed_iters = 1     # converged with free times: make the interpolation exact
        worst.append(float(viol.max()))
        if len(worst) > 1 and worst[-1] > worst[-2]:
            prox = max(4.0 * prox, _PROX0)   # poor linearisation: damp the next step
            trust *= 0.5
        else:
            prox *= 0.5
            trust = min(1.5 * trust, _TRUST_MAX)
        if prox > _PROX_MAX:
            break   # no progress even with tiny steps: this allocation is infeasible
        weights = np.where(bad, np.clip(weights * 4.0, _PENALTY0, _PENALTY_MAX), weights)
    if fixed_iters == 0:   # never converged: the last iterate at exact times
        c, _, _ = qp.solve(c, times, weights, cost0, accel_weight, prox, None)
    return c, times


def plan(mission: Mission, limits: Limits = Limits(), settings: PlannerSettings = PlannerSettings(),
         start_flags: np.ndarray | None = None,
         start_climb: tuple[float, float] | None = None) -> Plan:
    """Plan a verified flat trajectory from ``mission.start`` through its waypoints.

    Parameters
    ----------
    mission : Mission
        Start (position, optional heading and airspeed) and waypoints.
    limits : Limits
        Airspeed range, bank, airspeed-rate and bank-rate limits.
    settings : PlannerSettings
        Degree, cruise speed, objective and optimisation margin.
    start_flags : ndarray (3, 2), optional
        ``(ż, z̈, z⃛)`` at the start, for replanning in flight: the new reference then
        continues the old one's position, heading, airspeed, bank and their rates
        (take them from ``Trajectory.flags(τ, 3)[1:, 0]``). Overrides the mission's
        start heading and airspeed. Default: steady, wings-level flight.
    start_climb : (float, float), optional
        ``(dh/dt, d²h/dt²)`` at the start [m/s, m/s²], for replanning a mission that
        changes altitude (take them from ``Trajectory.altitude_at(τ, 1)`` and ``(τ, 2)``).
        Default: level flight.

    Returns
    -------
    Plan
        The trajectory and its verification report (every limit met).

    Raises
    ------
    ScenarioError
        Fewer than one waypoint, non-finite or duplicate consecutive points, a start
        airspeed outside the limits.
    InfeasibleTrajectoryError
        No time allocation meets every limit; the message names the limit, the nearest
        waypoint and the excess.

    Notes
    -----
    A mission whose waypoints change altitude gets an altitude profile ``h(t)`` (a third
    B-spline component on the same knots, :meth:`Trajectory.altitude_at`) within
    ``limits.climb_rate``, ``sink_rate`` and ``vertical_accel``; each segment lasts at least
    as long as its climb needs. The horizontal flat output and its limits are those of the
    planar model: ``v_a`` is the horizontal airspeed (at the default 4 m/s climb and 18 m/s,
    the airspeed along the flight path is 2.4 % higher). A mission at one altitude is
    planned exactly as a planar one.
    """
    # the planner's matrices are small: multi-threaded BLAS only adds contention (measured
    # 10-100x slower planning on a busy 2-core machine); limited here, not at import
    with threadpool_limits(limits=1, user_api="blas"):
        if not settings.detours:
            return _plan(mission, limits, settings, start_flags, start_climb)
        return _plan_with_detours(mission, limits, settings, start_flags, start_climb)


def _plan_with_detours(mission: Mission, limits: Limits, settings: PlannerSettings,
                       start_flags: np.ndarray | None,
                       start_climb: tuple[float, float] | None) -> Plan:
    """:func:`_plan` on the mission with the detours it needs: first those its geometry
    asks for (:func:`~flatmpc.planning.detours.find_detours`), then, after each refusal,
    one more or a wider one on the legs next to where the limit was exceeded, up to
    ``_DETOUR_ROUNDS`` times. The trajectory keeps only the mission's own waypoints."""
    t_start = time.perf_counter()
    points = np.vstack([mission.start[None, :], mission.waypoints])
    _validate(points[:, :2], mission.point_name)
    heading0 = _start_heading(mission, start_flags)
    forced: dict[int, LegNeeds] = {}
    probe: float | None = None
    rounds = 0
    searched = False        # the last detours given the whole speed search, not one probe
    while True:
        detours = find_detours(points, heading0, limits, mission.point_name, forced)
        if not detours:
            trial = mission
            src = np.arange(len(points))
        else:
            aug, src = insert_detours(points, detours)
            labels = [mission.point_name(i) if i >= 0 else
                      f"a detour point between {mission.point_name(-1 - i)} and "
                      f"{mission.point_name(-i)}" for i in src[1:]]
            trial = dataclasses.replace(mission, waypoints=aug[1:], labels=tuple(labels))
        try:
            # a retry first checks the speed that came closest before (the whole speed
            # search again only once that one verifies)
            p = _plan(trial, limits, settings, start_flags, start_climb, probe)
        except InfeasibleTrajectoryError as e:
            tried_one = probe is not None
            if math.isfinite(e.cruise_speed):
                probe = e.cruise_speed
            if rounds == _DETOUR_ROUNDS or not _force_detours(e, src, points, forced):
                if detours and tried_one and not searched:
                    # the probe tried one speed only: before refusing, these detours get
                    # the whole speed search (another speed may meet every limit)
                    searched, probe = True, None
                    continue
                if not detours:
                    raise
                raise InfeasibleTrajectoryError(
                    f"{e} (with {len(detours)} detour(s) added: "
                    f"{'; '.join(d.describe() for d in detours)})", constraint=e.constraint,
                    waypoint=e.waypoint, excess=e.excess, cruise_speed=e.cruise_speed) from e
            rounds += 1
            continue
        if not detours:
            return p
        for d in detours:
            warnings.warn(d.describe(), DetourWarning, stacklevel=4)
        keep = src >= 0
        tr = p.trajectory
        traj = Trajectory(tr.spline, tr.system, tr.altitude, tr.waypoint_times[keep],
                          tr.waypoints[keep], altitude_spline=tr.altitude_spline,
                          origin=tr.origin)
        return Plan(traj, p.report, time.perf_counter() - t_start, p.cruise_speed, p.qp_solves,
                    dict(p.info), tuple(detours))


def _start_heading(mission: Mission, start_flags: np.ndarray | None) -> float:
    """The heading the flight starts with [rad]: the start flags' velocity when replanning
    (flags of shape (3, 2)), else the mission's start heading, else toward its first
    waypoint."""
    if start_flags is not None:
        sf = np.asarray(start_flags, float)
        if sf.shape == (3, 2):
            return math.atan2(sf[0, 1], sf[0, 0])
    if mission.start_heading is not None:
        return float(mission.start_heading)
    d01 = mission.waypoints[0, :2] - mission.start[:2]
    return math.atan2(d01[1], d01[0])


def _force_detours(err: InfeasibleTrajectoryError, src: np.ndarray, points: np.ndarray,
                   forced: dict[int, LegNeeds]) -> bool:
    """Widen or add the detours next to where a plan was refused (``err.waypoint``, an
    index into the planned points whose origins ``src`` gives); False when nothing is
    left to try there."""
    wp = err.waypoint
    if wp is None or not 0 <= wp < len(src):
        return False
    j = int(src[wp])
    legs = [-1 - j] if j < 0 else [k for k in (j - 1, j) if 0 <= k < len(points) - 1]
    vertical = err.constraint in ("climb_rate", "sink_rate", "vertical_accel")
    changed = False
    for leg in legs:
        need = forced.setdefault(leg, LegNeeds())
        climbs = points[leg + 1, 2] != points[leg, 2]
        # too slow on a leg that changes altitude: its climb takes longer than its path
        # lasts at the slowest airspeed, so it needs a longer path, not a wider turn
        if vertical or (err.constraint == "airspeed_min" and climbs):
            if not climbs:
                continue
            if need.extra_turns < 3:
                need.helix, need.extra_turns, changed = True, need.extra_turns + 1, True
        elif need.turn_scale < _DETOUR_SCALE_MAX:
            need.turn_scale = 1.0 if need.turn_scale == 0.0 else need.turn_scale * 1.6
            changed = True
    return changed


def _plan(mission: Mission, limits: Limits, settings: PlannerSettings,
          start_flags: np.ndarray | None, start_climb: tuple[float, float] | None,
          probe: float | None = None) -> Plan:
    """The planner proper (see the module docstring). With ``probe`` (a cruise speed) only
    that speed is tried first and nothing else if it fails: a cheap check of whether
    new detours helped, where the speed that came closest before is the one to try."""
    t_start = time.perf_counter()
    points = np.vstack([mission.start[None, :2], mission.waypoints[:, :2]])
    _validate(points, mission.point_name)
    speed0 = mission.start_airspeed
    if start_flags is not None:
        start_flags = np.asarray(start_flags, float)
        if start_flags.shape != (3, 2) or not np.all(np.isfinite(start_flags)):
            raise ScenarioError(f"start_flags: expected finite (ż, z̈, z⃛) of shape (3, 2), got "
                                f"{start_flags!r}")
        speed0 = float(np.hypot(*start_flags[0]))
        if not limits.airspeed_min * 0.999 <= speed0 <= limits.airspeed_max * 1.001:
            raise ScenarioError(f"start_flags: start speed {speed0:.3f} m/s is outside limits.airspeed "
                                f"[{limits.airspeed_min}, {limits.airspeed_max}]")
        speed0 = min(max(speed0, limits.airspeed_min), limits.airspeed_max)
    if settings.degree < 4:
        raise ScenarioError(f"planner.degree: expected >= 4, got {settings.degree}")
    v_start = mission.start_airspeed
    if v_start is not None and not (limits.airspeed_min <= v_start <= limits.airspeed_max):
        raise ScenarioError(f"mission.start_airspeed: {v_start} m/s is outside limits.airspeed "
                            f"[{limits.airspeed_min}, {limits.airspeed_max}]")
    heading0 = _start_heading(mission, None)
    chord = np.hypot(*np.diff(points, axis=0).T)
    vmin, vmax = limits.airspeed_min, limits.airspeed_max
    dv = vmax - vmin
    m = settings.margin
    lo_v, hi_v = vmin + 2 * m * dv, vmax - 2 * m * dv
    if settings.cruise_speed is not None:
        if not vmin <= settings.cruise_speed <= vmax:
            raise ScenarioError(f"planner.cruise_speed: {settings.cruise_speed} m/s is outside "
                                f"limits.airspeed [{vmin}, {vmax}]")
    solves = 0
    best: tuple | None = None
    L = _initial_lengths(points, _start_heading(mission, start_flags), chord, limits)
    vertical = vertical_spec(mission, limits, chord, start_climb)

    def run(v: float) -> tuple:
        nonlocal L
        tuning = _TUNINGS[0]

        def attempt(seg_len: np.ndarray, margin: float = m,
                    vert: VerticalSpec | None = vertical) -> tuple:
            nonlocal solves
            r = _attempt(points, seg_len, v, settings.degree, start_flags, heading0, v_start,
                         limits, margin, vert, tuning)
            solves += r[2]
            return r

        res = attempt(L)
        if not res[1].ok:   # the flexible tuning: segment durations free to move further
            tuning = _TUNINGS[1]
            res = attempt(L)
        if vertical is not None:
            for stretch in (1.3, 1.7):
                if res[1].ok or res[1].worst(limits)[0] not in ("climb_rate", "sink_rate",
                                                                "vertical_accel"):
                    break
                # the altitude profile did not fit: give the climbs more time
                res = attempt(L, vert=dataclasses.replace(vertical, stretch=stretch))
        if not res[1].ok and res[1].worst(limits)[1] < _NEAR_MISS:
            # a near miss (the limit exceeded between collocation points, or by less than
            # the reserve): the same allocation with a larger reserve
            res = attempt(L, margin=min(2.0 * m + 0.02, 0.3))
        for _ in range(_LENGTH_PASSES):
            # the path came out shorter than allocated (turns cost less than the first
            # guess): allocate its own arc lengths at the same cruise speed, keep the pass
            # if it verifies (a shorter flight; otherwise the verified one stands)
            if not res[1].ok or res[3].sum() > 0.99 * L.sum():
                break
            L = res[3]
            r2 = attempt(L)
            if not r2[1].ok:
                break
            res = r2
        if res[1].ok:
            L = res[3]
        return res

    failures: list[tuple] = []
    if settings.objective == "smoothness":
        # the given (or mid-range) cruise speed; if that allocation does not verify, the
        # nearest speeds to it, alternately slower and faster
        v0 = settings.cruise_speed if settings.cruise_speed is not None else 0.5 * (vmin + vmax)
        for f in (_SMOOTH_STEPS if probe is None else (0.0,)):
            v = min(max(v0 * (1.0 + f), vmin), vmax) if probe is None else probe
            res = run(v)
            if res[1].ok:
                best = (v, res)
                break
            failures.append((v, res))
    else:
        # shortest duration: the largest cruise speed that verifies. Feasibility is not
        # monotone in the speed (turn radius grows with it, speed changes shrink), so the
        # whole box is searched: the fastest first, then points spread over the box; from
        # the first that verifies, bisect toward the slowest faster one that failed.
        hi = settings.cruise_speed if settings.cruise_speed is not None else hi_v
        lo_box = lo_v if settings.cruise_speed is None else max(lo_v, 0.5 * hi)
        candidates = [hi] + [lo_box + f * (hi - lo_box) for f in _SPEED_FRACTIONS]
        if speed0 is not None:   # a given start speed: cruising at it needs no speed change
            candidates.insert(0, min(max(speed0, lo_v), hi))
        if probe is not None:
            candidates = [probe]
        for v in candidates:
            res = run(v)
            if res[1].ok:
                best = (v, res)
                break
            failures.append((v, res))
        if best is not None:
            lo = best[0]
            faster = [f[0] for f in failures if f[0] > lo]
            top = min(faster) if faster else (hi if hi > lo else None)
            if top is not None and not faster:
                r = run(top)
                if r[1].ok:
                    best, top = (top, r), None
            for _ in range(_BISECTIONS):
                if top is None or top - lo < 0.02 * dv:
                    break
                mid = 0.5 * (lo + top)
                r = run(mid)
                if r[1].ok:
                    best, lo = (mid, r), mid
                else:
                    top = mid
    if best is None:
        v_f, res_f = min(failures, key=lambda f: f[1][1].worst(limits)[1])
        _raise_infeasible(res_f[0], res_f[1], limits, [f[0] for f in failures], v_f,
                          mission.point_name)
    v, (traj, rep, _, _) = best
    if vertical is None:
        h0 = float(mission.start[2])
        traj = Trajectory(traj.spline, traj.system, h0, traj.waypoint_times,
                          np.column_stack([points, np.full(len(points), h0)]))
        rep = dataclasses.replace(rep, altitude_min=h0, altitude_max=h0)
    return Plan(traj, rep, time.perf_counter() - t_start, float(v), solves)


def _raise_infeasible(traj: Trajectory, rep: VerificationReport, limits: Limits,
                      speeds: list[float], v_closest: float,
                      name_of: Callable[[int], str]) -> None:
    name = rep.worst(limits)[0]
    t = rep.worst_time[name]
    wp = int(np.argmin(np.abs(traj.waypoint_times - t)))
    unit = UNITS[name]
    where = name_of(wp) if wp == 0 else f"{name_of(wp)} {np.round(traj.waypoints[wp], 1).tolist()}"
    tried = (f"at the cruise speed {speeds[0]:.2f} m/s" if len(speeds) == 1 else
             f"at any of the {len(speeds)} cruise speeds tried in [{min(speeds):.2f}, "
             f"{max(speeds):.2f}] m/s")
    msg = (f"no trajectory meets the limit '{name}' near {where} {tried}; the closest attempt "
           f"({v_closest:.2f} m/s) exceeds it by {rep.excess[name]:.4g} {unit}")
    hint = _short_leg_hint(traj.waypoints[:, :2], wp, limits, name_of)
    raise InfeasibleTrajectoryError(msg + (f"; {hint}" if hint else ""), constraint=name,
                                    waypoint=wp, excess=rep.excess[name], cruise_speed=v_closest)


def _short_leg_hint(points: np.ndarray, wp: int, limits: Limits,
                    name_of: Callable[[int], str]) -> str:
    """Name a leg next to point ``wp`` that is shorter than the diameter of the tightest
    turn (at the slowest airspeed and the largest bank), with both numbers, or ``""``."""
    diameter = 2.0 * turn_radius(limits.airspeed_min, limits.bank)
    legs = [(i, float(np.hypot(*(points[i + 1] - points[i]))))
            for i in range(max(0, wp - 2), min(len(points) - 1, wp + 2))]
    short = [(i, L) for i, L in legs if L < diameter]
    if not short:
        return ""
    i, L = min(short, key=lambda x: x[1])
    return (f"{name_of(i)} and {name_of(i + 1)} are {L:.0f} m apart, less than the "
            f"{diameter:.0f} m "
            f"diameter of the tightest turn the limits allow (at {limits.airspeed_min:g} m/s "
            f"and a bank of {limits.bank:g} rad)")


def plan_trajectory(mission: Mission, limits: Limits = Limits(),
                    settings: PlannerSettings = PlannerSettings()) -> Trajectory:
    """Like :func:`plan` but returns only the trajectory."""
    return plan(mission, limits, settings).trajectory


def plan_scenario(scenario: Scenario) -> Trajectory:
    """Plan the reference of a :class:`~flatmpc.settings.scenario.Scenario`: its mission
    under its limits and planner settings, carrying the scenario's geodetic ``origin``
    (``None`` where the scenario has none).

    Raises
    ------
    InfeasibleTrajectoryError
        If no trajectory meets the limits (:func:`plan` says which, where, by how much).
    """
    return plan(scenario.mission, scenario.limits, scenario.planner).trajectory.with_origin(
        scenario.origin)
