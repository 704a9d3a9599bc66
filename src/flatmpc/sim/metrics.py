"""Metrics of a closed-loop run, each defined exactly (the docs' Metrics page and ``--json`` use these).

Distances are horizontal (north, east) in metres, except the waypoint misses, which are
3-D when the reference changes altitude; positions are the measurements ``y[:, :2]`` (and
the altitude ``y[:, 3]``) recorded once per controller step; inputs are the *commanded* ``u``.

``completed``
    The run ended because the controller's virtual time reached the end of the reference
    (``result.end == "end of reference"``) and the last recorded position is within
    :data:`COMPLETION_RADIUS_M` (50 m) of the last waypoint.
``waypoint_miss_m``
    For each mission waypoint (``trajectory.waypoints[1:]``; the start is not a
    waypoint), the smallest distance from the waypoint to the flown path, the polyline
    through the recorded positions (point-to-segment distances, exact); in 3-D
    (north, east, altitude) when the reference changes altitude, horizontal otherwise.
``max_waypoint_miss_m``
    The largest of them.
``waypoints_skipped``
    How many waypoints the flight missed by more than :data:`SKIP_RADIUS_M` (50 m): not
    flown, e.g. those before the point where a far start joins the path by (8.20). A
    run can be ``completed`` and still have skipped waypoints.
``path_error_rms_m``, ``path_error_max_m``
    Root mean square and maximum over the recorded positions of the distance to the
    nearest point of the reference path ``{z(τ) : τ ∈ [t0, tf]}`` continued past its end
    by the ray along the final tangent (:func:`path_distance` with ``extend_end``): the
    last step is recorded when the virtual time reaches ``tf``, up to one step past
    the end point, and counts only its lateral offset, not that overshoot.
``tracking_error_rms_m``
    Root mean square of ``|p_k − z(τ_k)|``, the distance to the reference position at
    the step's virtual time (``τ = t`` in tracking mode; the recorded ``x_ref``).
``input_violation_max``
    Largest exceedance of the input boxes by a command,
    ``max_k,i max(0, u_ki − u_max,i, u_min,i − u_ki)``, pooled over the inputs in their
    units (m/s, rad); exceedances below ``1e-9`` count as zero.
``rate_violation_max``
    Largest exceedance of the rate limits by consecutive commands,
    ``max_k,i max(0, |u_k+1,i − u_k,i| / Te − rate_i)`` (m/s², rad/s); below ``1e-9``
    (rounding of the difference of two floats divided by ``Te``) counts as zero.
``bank_rate_saturation``
    Fraction of the consecutive command pairs whose bank moves at the bank-rate limit,
    ``mean_k [|Φ_k+1 − Φ_k| ≥ 0.98 · Φ̇_max · Te]`` (0 for fewer than two steps or no
    finite limit): near 1, the vehicle's roll authority, not the controller, bounds
    what it holds.
``solve_ms_median``, ``solve_ms_p99``
    Median and 99th percentile of the per-step optimisation wall time [ms].
``solver_failures``
    Steps whose status is a fallback (``SolverStatus.FALLBACK_SHIFT`` or ``FALLBACK_REF``).
``solver_unconverged``
    Steps whose plan is OSQP's iterate at its iteration limit (``SolverStatus.MAX_ITER``):
    applied (projected onto the input and rate bounds) rather than replaced by a fallback.
``retimings``
    Steps at which the virtual time was set by the closest-point search (8.20): every
    step in the path modes and L1, the re-initialisations in tracking
    (``controller.tracking_retime``).
``steps``
    Recorded controller steps.
``wall_s``
    Wall time of the simulation loop [s].
``flight_time_s``
    ``t_last − t_first`` [s].
``altitude_error_max_m``
    ``max_k |h_k − h_ref(τ_k)|`` [m], ``h_ref(τ)`` the reference's altitude at the step's
    virtual time (its constant altitude for a level reference); 0 on the 3-DOF plant
    along a level reference (it keeps its altitude).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from flatmpc.control.base import SolverStatus
from flatmpc.settings.limits import Limits
from flatmpc.sim.loop import SimResult
from flatmpc.planning.trajectory import Trajectory

__all__ = [
    "COMPLETION_RADIUS_M",
    "Metrics",
    "compute_metrics",
    "path_distance",
    "polyline_distance",
]

#: A waypoint missed by more than this is counted in ``waypoints_skipped`` [m].
SKIP_RADIUS_M = 50.0
#: Radius around the last waypoint within which a run that reached the end is completed [m].
COMPLETION_RADIUS_M = 50.0

_VIOLATION_TOL = 1e-9
#: A bank step of at least this fraction of ``bank_rate · Te`` is at the rate limit.
_AT_RATE_LIMIT = 0.98
_PATH_SPACING_M = 0.5
_CANDIDATES = 8


@dataclass(frozen=True)
class Metrics:
    """The metrics of one run (see the module docstring for the exact definitions)."""

    completed: bool
    end: str
    waypoint_miss_m: list[float]
    max_waypoint_miss_m: float
    path_error_rms_m: float
    path_error_max_m: float
    tracking_error_rms_m: float
    input_violation_max: float
    rate_violation_max: float
    solve_ms_median: float
    solve_ms_p99: float
    solver_failures: int
    steps: int
    wall_s: float
    flight_time_s: float
    altitude_error_max_m: float = 0.0
    solver_unconverged: int = 0
    retimings: int = 0
    waypoints_skipped: int = 0
    bank_rate_saturation: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict."""
        return asdict(self)


def polyline_distance(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Distance of each of ``points (m, d)`` to the polyline through ``polyline (n, d)``
    (any dimension ``d``, 2 or 3 here).

    Exact point-to-segment distances, vectorised (``O(m n)`` memory in chunks).
    """
    P = np.atleast_2d(np.asarray(points, float))
    L = np.atleast_2d(np.asarray(polyline, float))
    if L.shape[0] == 1:
        return np.linalg.norm(P - L[0], axis=1)
    a, b = L[:-1], L[1:]
    ab = b - a
    den = np.maximum(np.sum(ab * ab, axis=1), 1e-300)
    out = np.empty(P.shape[0])
    chunk = max(1, 2_000_000 // max(1, a.shape[0]))
    for s in range(0, P.shape[0], chunk):
        p = P[s:s + chunk, None, :]
        lam = np.clip(np.sum((p - a) * ab, axis=2) / den, 0.0, 1.0)
        q = a + lam[..., None] * ab
        out[s:s + chunk] = np.sqrt(np.min(np.sum((p - q) ** 2, axis=2), axis=1))
    return out


def path_distance(trajectory: Trajectory, points: np.ndarray,
                  extend_end: bool = False) -> np.ndarray:
    """Horizontal distance of ``points (m, 2)`` to the reference path ``z([t0, tf])``.

    With ``extend_end`` the path is continued past ``z(tf)`` by the ray along ``ż(tf)``
    (a point beyond the end then measures its lateral offset from that ray).

    The path is sampled every 0.5 m of arc length; the 8 nearest samples are found with
    a ``cKDTree`` (several, because where the path crosses itself the nearest sample can
    lie on the other pass); around each the foot point is refined on the two adjacent
    chords, then by two Newton steps on ``(z(τ) − p)·ż(τ) = 0`` kept within the
    neighbouring samples, and the smallest distance is kept (the remaining error is far
    below a millimetre); the ends of the path are honoured. Non-finite points get NaN.
    """
    P = np.atleast_2d(np.asarray(points, float))[:, :2]
    finite = np.all(np.isfinite(P), axis=1)
    if not finite.all():
        out = np.full(P.shape[0], np.nan)
        if finite.any():
            out[finite] = path_distance(trajectory, P[finite], extend_end)
        return out
    if extend_end:
        d = path_distance(trajectory, P)
        end = np.array([trajectory.tf])
        z_end = trajectory.flat(end)[0]
        v_end = trajectory.flat(end, 1)[0]
        sp = float(np.hypot(*v_end))
        if sp > 0.0:
            e = v_end / sp
            r = P - z_end
            past = r @ e > 0.0
            lateral = np.abs(r[:, 0] * e[1] - r[:, 1] * e[0])
            d = np.where(past, np.minimum(d, lateral), d)
        return d
    n = max(2, int(np.ceil(trajectory.length / _PATH_SPACING_M)) + 1)
    ts = trajectory.time_at_arc(np.linspace(0.0, trajectory.length, n))
    zs = trajectory.flat(ts)
    m = P.shape[0]
    k = min(_CANDIDATES, n)
    _, idx = cKDTree(zs).query(P, k=k)          # several candidates: where the path crosses
    idx = idx.reshape(m, k)                     # itself the nearest sample can be on the
    Pk = np.repeat(P, k, axis=0)                # other pass than the nearest point
    i = idx.ravel()
    lo = np.maximum(i - 1, 0)
    hi = np.minimum(i + 1, n - 1)
    best_t = ts[i].copy()
    best_d = np.hypot(*(Pk - zs[i]).T)
    for a_, b_ in ((lo, i), (i, hi)):
        ab = zs[b_] - zs[a_]
        den = np.maximum(np.sum(ab * ab, axis=1), 1e-300)
        lam = np.clip(np.sum((Pk - zs[a_]) * ab, axis=1) / den, 0.0, 1.0)
        d = np.hypot(*(Pk - zs[a_] - lam[:, None] * ab).T)
        better = d < best_d
        best_d = np.where(better, d, best_d)
        best_t = np.where(better, ts[a_] + lam * (ts[b_] - ts[a_]), best_t)
    t = best_t
    for _ in range(2):
        r = trajectory.flat(t) - Pk
        zd = trajectory.flat(t, 1)
        zdd = trajectory.flat(t, 2)
        g = np.sum(r * zd, axis=1)
        h = np.sum(zd * zd, axis=1) + np.sum(r * zdd, axis=1)
        step = np.where(h > 0, g / np.where(h > 0, h, 1.0), 0.0)
        t = np.clip(t - step, ts[lo], ts[hi])
    d = np.minimum(np.hypot(*(trajectory.flat(t) - Pk).T), best_d)
    return d.reshape(m, k).min(axis=1)


def compute_metrics(result: SimResult, trajectory: Trajectory, limits: Limits,
                    references: list[tuple[float, Trajectory, float]] | None = None) -> Metrics:
    """All metrics of a run (exact definitions in the module docstring).

    Parameters
    ----------
    result : SimResult
    trajectory : Trajectory
        The reference the run followed (its waypoints and path).
    limits : Limits
        Input boxes and rate limits the commands are checked against.
    references : list of (t_switch, Trajectory, tau_switch), optional
        For a replanned flight: every reference flown, with the time it took over and the
        virtual time on the *previous* reference where it starts. The path error of a step
        is then measured to the reference active at that step (``result.extras
        ["reference"]``); the waypoints are those of each reference reached before it was
        replaced (waypoint time < the next reference's ``tau_switch``) plus all of the
        final reference's; ``completed`` refers to the final reference's last waypoint.
    """
    n = result.steps
    if n == 0:
        nan = float("nan")
        return Metrics(False, result.end, [], nan, nan, nan, nan, 0.0, 0.0, nan, nan, 0, 0,
                       float(result.wall_s), 0.0)
    p = result.y[:, :2]
    if not np.all(np.isfinite(p)):
        # corrupted measurements (sensor-fault runs): score the positions the controller
        # used (``extras["y_used"]``, recorded by MeasurementGuard) where available; rows
        # still non-finite take the last finite position before them
        used = result.extras.get("y_used")
        if used is not None:
            p = np.asarray(used, float)[:, :2]
        good = np.all(np.isfinite(p), axis=1)
        if good.any() and not good.all():
            idx = np.where(good, np.arange(n), 0)
            idx = np.maximum.accumulate(idx)
            idx[~good[idx]] = int(np.flatnonzero(good)[0])
            p = p[idx]
    if references is not None and len(references) > 1:
        refs = [r[1] for r in references]
        idx = np.asarray(result.extras["reference"], int)
        parts = []
        for r, tr in enumerate(refs):
            w = np.asarray(tr.waypoints, float)[1:]
            if r + 1 < len(refs):
                w = w[np.asarray(tr.waypoint_times)[1:] < references[r + 1][2] - 1e-9]
            parts.append(w)
        wps3 = (np.vstack([w[:, :3] for w in parts]) if all(w.shape[1] > 2 for w in parts)
                else None)
        wps = np.vstack([w[:, :2] for w in parts])
        last = np.asarray(refs[-1].waypoints, float)[-1, :2]
        dpath = np.empty(n)
        for r, tr in enumerate(refs):
            sel = idx == r
            if sel.any():
                dpath[sel] = path_distance(tr, p[sel], extend_end=True)
    else:
        w = np.asarray(trajectory.waypoints, float)[1:]
        wps3 = w[:, :3] if w.shape[1] > 2 else None
        wps = w[:, :2]
        last = np.asarray(trajectory.waypoints, float)[-1, :2]
        dpath = path_distance(trajectory, p, extend_end=True)
    h_ref = result.extras.get("h_ref")
    if h_ref is not None and wps3 is not None:   # a reference that changes altitude: 3-D misses
        miss = (polyline_distance(wps3, np.column_stack([p, result.y[:, 3]])) if wps3.size
                else np.zeros(0))
    else:
        miss = polyline_distance(wps, p) if wps.size else np.zeros(0)
    alt_err = float(np.nanmax(np.abs(result.y[:, 3] - (np.asarray(h_ref, float) if h_ref is not None
                                                         else trajectory.altitude))))
    completed = bool(result.end == "end of reference"
                     and np.hypot(*(p[-1] - last)) <= COMPLETION_RADIUS_M)
    dtrack = np.hypot(*(p - result.x_ref[:, :2]).T)
    u = result.u
    umin = np.asarray(limits.u_min)
    umax = np.asarray(limits.u_max)
    box = np.maximum(0.0, np.maximum(u - umax, umin - u)).max()
    if n > 1:
        du = np.abs(np.diff(u, axis=0))
        rate = du / result.Te - np.asarray(limits.du_max)
        rate_v = max(0.0, float(rate.max()))
        bank_step = float(limits.du_max[1]) * result.Te
        at_limit = (float(np.mean(du[:, 1] >= _AT_RATE_LIMIT * bank_step))
                    if np.isfinite(bank_step) else 0.0)
    else:
        rate_v = at_limit = 0.0
    box = float(box) if box > _VIOLATION_TOL else 0.0
    rate_v = rate_v if rate_v > _VIOLATION_TOL else 0.0
    fails = int(np.isin(result.status, (SolverStatus.FALLBACK_SHIFT, SolverStatus.FALLBACK_REF)).sum())
    ms = 1e3 * result.solve_s
    return Metrics(
        completed=completed,
        end=result.end,
        waypoint_miss_m=[float(v) for v in miss],
        max_waypoint_miss_m=float(miss.max()) if miss.size else 0.0,
        waypoints_skipped=int(np.sum(miss > SKIP_RADIUS_M)),
        path_error_rms_m=float(np.sqrt(np.mean(dpath ** 2))),
        path_error_max_m=float(dpath.max()),
        tracking_error_rms_m=float(np.sqrt(np.mean(dtrack ** 2))),
        input_violation_max=box,
        rate_violation_max=rate_v,
        solve_ms_median=float(np.median(ms)),
        solve_ms_p99=float(np.percentile(ms, 99)),
        solver_failures=fails,
        steps=int(n),
        wall_s=float(result.wall_s),
        flight_time_s=float(result.t[-1] - result.t[0]),
        altitude_error_max_m=alt_err,
        solver_unconverged=int(np.count_nonzero(result.status == SolverStatus.MAX_ITER)),
        retimings=int(np.count_nonzero(np.isfinite(result.tau_c))),
        bank_rate_saturation=at_limit,
    )
