"""Path-following MPC modes of Sect. 8.4: ``path``, ``speed`` and ``speed-linear``.

All three are :class:`~flatmpc.controller.Controller` s built on the tracking controller
:class:`~flatmpc.mpc.TrackingMPC` (its linearization tables and Voronoi cells, wind
estimate and wind-aware reference, wind-feasible timing, Riccati terminal cost, the OSQP
core :class:`~flatmpc.mpc.LinearMPC` and its fallback); what changes is the virtual time
of the reference.

``path`` — closest-point re-timing, (8.20)–(8.21)
    Every step (or, with ``controller.retime_threshold > 0``, only when the vehicle is
    farther than the threshold from its reference point) the virtual time is the time of
    the closest point of the reference, searched forward only (:class:`~flatmpc.pathfollow.Retimer`).
    The stages of the horizon take the reference at ``τ_c + t_s`` (``t_s`` the stage times
    ``Σ dt``; (8.21) with ``T_e`` the prediction step), flown at the wind-feasible rate
    ``σ(τ)`` of the tracking controller when ``controller.timing = "wind-feasible"``.

``speed`` — the speed-profile factor α of (8.22)
    The reference of stage s is taken at ``τ_c + α t_s``: the same path flown at α times
    its (wind-feasible) speed — the flags are re-timed with ``α σ``, so the reference
    airspeed and bank match the stretched positions. α ∈ ``controller.alpha_bounds`` is
    chosen each step by a scalar search on the exact cost of (8.22): the QP is solved at
    ``α_prev − h``, ``α_prev`` and ``α_prev + h`` (warm started), the parabola through the
    three optimal costs gives a candidate (kept within ``α_prev ± alpha_trust``), which is
    solved too unless it lies within ``alpha_tol`` of a probe, and the best of the three
    or four is applied (the search's resolution is ``alpha_tol``; the cost is flat in α
    near its minimum). The cost compared is the QP's own
    objective (state, terminal, input and input-rate terms) plus
    ``N · alpha_weight · (α − 1)²`` — (8.33)'s ``Σ_s ‖α(k+s) − 1‖`` for one α per horizon.

``speed-linear`` — the variable-sampling model, (8.23)–(8.34)
    α becomes a third QP input per stage, ``α_s``, with the bounds
    ``controller.alpha_bounds`` (the chapter's (0, 1] is one choice), the cost
    ``alpha_weight · (α_s − 1)²`` of (8.33) and no rate limit. Its column in the
    prediction model is ``B2`` of (8.29), linearized at ``(x^j, u^j, α^j = 1)`` — the
    Voronoi cell's point — by :func:`~flatmpc.varsampling.alpha_linearization`, in the
    **Taylor** form ``B2 = dt · f(x^j, u^j, w) = ∂f_d/∂α`` (``PathSettings.b2_form``).
    The chapter's printed (8.32), ``dt (f − f_x x^j − f_u u^j)``, is not ``∂f_d/∂α``:
    it carries ``−dt f_x x^j``, which for the UAV grows with the numerical value of the
    heading ``Ψ^j`` (a 2π re-labelling of the heading changes the model), so it is kept
    only as an option for comparison. The x and u columns are the tracking model's (at
    α^j = 1 they are (8.30)–(8.31)), so with α fixed at 1 the QP is exactly the ``path``
    QP. The reference is sampled on the nominal virtual-time grid — (8.34)'s
    ``τ(k+s+1) = τ(k+s) + α T_e`` at the linearization point α^j = 1, like every other
    α-dependence the linear model (8.28) freezes at α^j — so α acts in the prediction
    as a stretch of the vehicle's step relative to the reference's. Between two steps
    the virtual time advances by (8.34), ``τ ← τ + α(k) σ T_e``, unless the step re-times.

Adaptive horizon (Remark 8.8, ``controller.adaptive_horizon``)
    For the α modes the horizon of the next QP is
    :func:`~flatmpc.varsampling.adaptive_horizon` of the α of the last solution (the
    Remark's well-posed reading: the smallest n with ``Σ_{s<n} α_s dt_s ≥ Σ_{s<N_p} dt_s``;
    stages past ``N_p`` take the last step): in ``speed-linear`` that keeps the time the
    prediction spans at its nominal value; in ``speed`` it keeps the virtual-time span
    of the reference, ``n α dt``, at ``N_p dt``. One QP is set up per horizon length, on
    first use.

Far from the path (the chapter's start at (−30, −800, 150), Fig. 8.9)
    * The first search of (8.20) is global: the vehicle joins the path at its closest
      point (the waypoints before it are not flown, as (8.20) reads).
    * τ may advance at most ``PathSettings.max_advance · T_e`` per step (the look-ahead
      window of the forward search is that long): where the closest point slides fast
      along the path (a vehicle far away, near a centre of curvature), τ cannot race
      ahead and skip waypoints; near the path the closest point moves at most
      ``(V + W)/V_ref ≈ 1.5`` times the nominal rate, far below the bound, so the bound
      never binds there, and the window is far shorter than the time between two passes
      of a self-crossing path.
    * The MPC is a linearization about the reference, valid for errors of metres, not
      hundreds of metres: at a distance ``d`` from the closest point larger than
      ``e(d) = clip(capture_gain · d^(2/3), capture_distance, capture_max)``, the
      measured position is moved toward the path so that the QP sees an offset of
      exactly ``e(d)`` (its Voronoi cell is chosen there too). The MPC's own feedback
      then flies a steady intercept at the angle it uses for that offset (roughly
      proportional to it: about 16° at 30 m), and sees the true error once within
      ``capture_distance``. Why this schedule: the lateral speed ``v sin θ`` of the
      intercept must be cancelled before the path at a lateral jerk of at most
      ``g · bank_rate`` (the bank-rate limit), which allows a closing speed growing like
      ``(d² g Φ̇_max)^(1/3)``; so the offset shown grows like ``d^(2/3)``, from 30 m near
      the path (a fixed 45 m already overshoots by ~10 m, a fixed 60 m falls into a
      rate-limited limit cycle) to at most 60 m far away (about 30°, where the heading
      linearization is still fair). Measured from (−30, −800) on the paper path: joined
      within 2 m after 40–51 s under 5 m/s from the east and 8 m/s from the south-west
      and the north (48–55 s with a fixed 30 m); the waypoints after the join are flown
      within 1 m.

Measured (3-DOF plant, paper reference, default controller; ``benchmarks/table_modes.py``)
    Under no wind, 5 m/s from the east and 8 m/s from the south-west and the north, the
    path error rms of ``path`` is 2–3 mm under every wind, while ``tracking``'s grows from
    3 mm without wind to 7–8 mm under wind (it lags along the path and cuts the turns a
    little): re-timing does make the error insensitive to the wind (the chapter's claim),
    at a millimetre scale once the reference is wind-aware and wind-feasibly timed.
    ``speed`` and ``speed-linear`` are within a few per cent of ``path`` (the chapter's
    "no discernible difference"). The L1 baseline: 5 mm, 0.16 m, 6.4 m and 0.34 m. The
    printed (8.32) as the α column (``b2_form = "chapter"``) leaves the path by 2.2 m rms
    (7.9 m max) under 5 m/s from the east, 700 times the Taylor form's 3.1 mm; the
    adaptive horizon changes the rms by a few per cent.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from .controller import SolverStatus, StepInfo
from .errors import ScenarioError
from .guidance import L1Guidance
from .limits import Limits
from .linearize import _uav_step, discretize
from .mpc import LinearMPC, MPCSolution, TrackingMPC
from .pathfollow import ClosestPoint, Retimer, RetimingPolicy
from .scenario import ControllerSettings, Scenario
from .trajectory import Trajectory
from .varsampling import adaptive_horizon, alpha_linearization
from .wind import Wind

__all__ = [
    "PathMPC",
    "PathSettings",
    "SpeedLinearMPC",
    "SpeedMPC",
    "make_l1",
    "make_path",
    "make_speed",
    "make_speed_linear",
]

_TWO_PI = 2.0 * math.pi


def _num(name: str, v: object, *, lo: float = 0.0, open_lo: bool = True) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
            or v < lo or (open_lo and v == lo):
        raise ScenarioError(f"path.{name}: expected a finite number {'>' if open_lo else '>='} "
                            f"{lo}, got {v!r}")
    return float(v)


@dataclass(frozen=True)
class PathSettings:
    """Settings of the path-following modes beyond :class:`~flatmpc.scenario.ControllerSettings`.

    Attributes
    ----------
    max_advance : float
        τ advances at most ``max_advance · Te`` per step: the look-ahead window of the
        forward closest-point search (8.20), > 0 (see the module notes).
    capture_distance : float
        Position error shown to the QP unchanged [m]; farther away the measured position
        is moved toward the path (module notes). ``inf`` turns the capture off.
    capture_max : float
        Largest position error shown to the QP [m], >= ``capture_distance``.
    capture_gain : float
        ``γ`` of the offset ``γ d^(2/3)`` shown at a distance ``d`` [m^(1/3)], > 0.
    table_dt : float
        Step of the closest-point table [s] (capped at the window).
    alpha_step : float
        ``speed``: offset ``h`` of the two probes around the previous α, > 0.
    alpha_trust : float
        ``speed``: largest change of α in one step, >= ``alpha_step``.
    alpha_tol : float
        ``speed``: resolution of the search — the parabola's vertex is solved only when it
        is farther than this from every probe (otherwise the nearest probe is taken),
        in ``[0, alpha_step)``.
    b2_form : {"taylor", "chapter"}
        ``speed-linear``: the α column, ``∂f_d/∂α`` (Taylor, default) or the chapter's
        printed (8.32).
    horizon_rule : {"cumulative", "mean"}
        Reading of Remark 8.8 used by the adaptive horizon
        (:func:`~flatmpc.varsampling.adaptive_horizon`).
    """

    max_advance: float = 3.0
    capture_distance: float = 30.0
    capture_max: float = 60.0
    capture_gain: float = 1.1
    table_dt: float = 0.05
    alpha_step: float = 0.05
    alpha_trust: float = 0.1
    alpha_tol: float = 0.01
    b2_form: str = "taylor"
    horizon_rule: str = "cumulative"

    def __post_init__(self) -> None:
        _num("max_advance", self.max_advance)
        if not (isinstance(self.capture_distance, (int, float))
                and not isinstance(self.capture_distance, bool)
                and self.capture_distance > 0 and not math.isnan(self.capture_distance)):
            raise ScenarioError(f"path.capture_distance: expected a number > 0 m (inf for "
                                f"no capture), got {self.capture_distance!r}")
        if not (isinstance(self.capture_max, (int, float)) and not isinstance(self.capture_max, bool)
                and self.capture_max >= self.capture_distance):
            raise ScenarioError(f"path.capture_max: expected a number >= capture_distance = "
                                f"{self.capture_distance} m, got {self.capture_max!r}")
        _num("capture_gain", self.capture_gain)
        _num("table_dt", self.table_dt)
        _num("alpha_step", self.alpha_step)
        _num("alpha_trust", self.alpha_trust)
        if self.alpha_trust < self.alpha_step:
            raise ScenarioError(f"path.alpha_trust: expected a value >= alpha_step = "
                                f"{self.alpha_step}, got {self.alpha_trust!r}")
        if not (isinstance(self.alpha_tol, (int, float)) and not isinstance(self.alpha_tol, bool)
                and 0.0 <= self.alpha_tol < self.alpha_step):
            raise ScenarioError(f"path.alpha_tol: expected a number in [0, alpha_step = "
                                f"{self.alpha_step}), got {self.alpha_tol!r}")
        if self.b2_form not in ("taylor", "chapter"):
            raise ScenarioError(f"path.b2_form: expected 'taylor' or 'chapter', got {self.b2_form!r}")
        if self.horizon_rule not in ("cumulative", "mean"):
            raise ScenarioError(f"path.horizon_rule: expected 'cumulative' or 'mean', "
                                f"got {self.horizon_rule!r}")


class _Stages:
    """One QP of ``n`` stages with its model buffers (built once, reused every step)."""

    def __init__(self, mpc: LinearMPC, h: np.ndarray, n_u: int) -> None:
        n = h.size
        self.mpc = mpc
        self.n = n
        self.h = h
        self.offsets = np.concatenate([[0.0], np.cumsum(h)])
        self.groups = [(float(dt), np.flatnonzero(h == dt)) for dt in np.unique(h)]
        self.A = np.empty((n, 3, 3))
        self.B = np.zeros((n, 3, n_u))
        self.fx = np.empty((n, 3))              # Voronoi features of the stages
        self.fu = np.empty((n, 2))
        self.cells: np.ndarray | None = None
        self.wind_key: int | None = None       # tables' rebuild count the models are from
        self.P: np.ndarray | None = None


class PathMPC(TrackingMPC):
    """The ``path`` mode: closest-point re-timing (8.20) and the MPC (8.21).

    Parameters
    ----------
    trajectory : Trajectory
        Reference (3-DOF UAV flat system).
    limits : Limits, optional
        Input boxes and rate limits.
    settings : ControllerSettings, optional
        Tuning shared with the tracking mode (``retime_threshold`` sets the re-timing
        policy; ``alpha_bounds``, ``alpha_weight`` and ``adaptive_horizon`` are used by
        the α modes).
    path : PathSettings, optional
        Re-timing window, capture distance and the α search.
    wind, wind_filter_s, wind_tol, osqp_settings
        As for :class:`~flatmpc.mpc.TrackingMPC`.

    Attributes
    ----------
    closest : ClosestPoint
    retimer : Retimer
        The virtual clock (``retimer.tau``, ``retimer.distance``).
    alpha : float
        Speed factor applied at the last step (1 in this mode).
    info : StepInfo
        ``tau`` the virtual time of stage 0, ``tau_c`` the closest-point time when the step
        re-timed (``nan`` otherwise), ``alpha``, ``horizon`` the stages of the QP.
    record : dict
        As the tracking mode's, plus ``path_distance_m``, the distance to the reference
        point at ``tau`` [m].
    """

    name = "path"
    #: Inputs of the QP (v_a, Φ); the speed-linear mode adds α.
    _n_qp_inputs = 2

    def __init__(self, trajectory: Trajectory, limits: Limits | None = None,
                 settings: ControllerSettings | None = None, path: PathSettings | None = None,
                 *, wind: Wind | None = None, wind_filter_s: float | None = None, wind_tol: float = 0.2,
                 osqp_settings: dict[str, Any] | None = None) -> None:
        super().__init__(trajectory, limits, settings, wind=wind, wind_filter_s=wind_filter_s,
                         wind_tol=wind_tol, osqp_settings=osqp_settings)
        self.path = p = PathSettings() if path is None else path
        if not isinstance(p, PathSettings):
            raise ScenarioError(f"path: expected a PathSettings, got {type(p).__name__}")
        s = self.settings
        window = p.max_advance * self.Te
        self.closest = ClosestPoint(trajectory, window_s=window, table_dt=min(p.table_dt, window))
        self.retimer = Retimer(self.closest, self.Te, RetimingPolicy(s.retime_threshold))
        self._threshold = float(s.retime_threshold)
        self._osqp_settings = osqp_settings
        self._h_nominal = np.asarray(s.stage_dts, float)
        self._span = float(self._h_nominal.sum())
        lo, hi = s.alpha_bounds
        self.alpha_bounds = (float(lo), float(hi))
        if s.adaptive_horizon and self._uses_alpha:
            self._n_min = max(1, math.floor(self.N / hi + 1e-9))
            self._n_max = max(self.N, math.ceil(self.N / lo - 1e-9))
        else:
            self._n_min = self._n_max = self.N
        self._stages: dict[int, _Stages] = {}
        self._stages[self.N] = self._new_stages(self.N)
        self.alpha = 1.0
        self._alpha_plan = np.ones(self._n_max)
        self._x_virtual = np.empty(3)
        self._tau1 = np.empty(1)

    # ------------------------------------------------------------------ construction
    @property
    def _uses_alpha(self) -> bool:
        return False

    def _stage_dts(self, n: int) -> np.ndarray:
        """Steps of an ``n``-stage horizon: the nominal ones, extended by the last."""
        h = self._h_nominal
        if n <= h.size:
            return h[:n].copy()
        return np.concatenate([h, np.full(n - h.size, h[-1])])

    def _qp(self, n: int, h: np.ndarray) -> LinearMPC:
        """The QP of ``n`` stages: the tracking controller's, with α as a third input in
        the speed-linear mode."""
        s, lim = self.settings, self.limits
        if n == self.N and self._n_qp_inputs == 2 and np.array_equal(h, self._h_nominal):
            return self.mpc                                 # the tracking QP itself
        rate = np.asarray(lim.du_max, float)
        rw = np.asarray(s.rate_weight, float)
        hp = h[:-1, None]
        R = self.R
        u_min, u_max = np.asarray(lim.u_min, float), np.asarray(lim.u_max, float)
        du_first = rate * self.Te
        du_stage = np.broadcast_to(rate * hp, (n - 1, 2)) if n > 1 else np.zeros((0, 2))
        du_w = rw / hp if n > 1 else np.zeros((0, 2))
        du_w1 = rw / self.Te
        if self._n_qp_inputs == 3:
            lo, hi = self.alpha_bounds
            w_a = float(s.alpha_weight)
            if not w_a > 0:
                raise ScenarioError(f"controller.alpha_weight: the speed-linear mode needs a "
                                    f"weight > 0 on (α − 1)², got {s.alpha_weight!r}")
            R = np.append(R, w_a)
            u_min, u_max = np.append(u_min, lo), np.append(u_max, hi)
            du_first = np.append(du_first, np.inf)
            du_stage = np.column_stack([du_stage, np.full(n - 1, np.inf)])
            du_w = np.column_stack([du_w, np.zeros(n - 1)])
            du_w1 = np.append(du_w1, 0.0)
        return LinearMPC(3, self._n_qp_inputs, n, self.Q, R, u_min, u_max,
                         P=None if s.terminal == "riccati" else np.zeros((3, 3)),
                         du_first=du_first, du_stage=du_stage if n > 1 else None,
                         du_weight=du_w if n > 1 else None, du_weight_first=du_w1,
                         angle_states=self.trajectory.system.angle_states,
                         steps_per_stage=h / self.Te, rate_penalty=s.rate_penalty,
                         osqp_settings=self._osqp_settings)

    def _new_stages(self, n: int) -> _Stages:
        h = self._stage_dts(n)
        for dt in np.unique(h):
            if float(dt) not in self.tables:              # pragma: no cover - extension uses h[-1]
                raise ScenarioError(f"horizon: no linearization table for the step {dt} s")
        return _Stages(self._qp(n, h), h, self._n_qp_inputs)

    def _stages_for(self, n: int) -> _Stages:
        st = self._stages.get(n)
        if st is None:
            st = self._stages[n] = self._new_stages(n)
        return st

    # ------------------------------------------------------------------ Controller API
    def reset(self, t0: float, y0: np.ndarray, u0: np.ndarray) -> None:
        """Start a run: global closest-point search (8.20) from ``y0``, α = 1."""
        super().reset(t0, y0, u0)
        y0 = np.asarray(y0, float)
        self._tau = self.retimer.reset(y0[:2])
        for st in self._stages.values():
            st.mpc.reset()
            st.cells = None
            st.wind_key = None
        self.alpha = 1.0
        self._alpha_plan[:] = 1.0
        self.info = StepInfo(tau=self._tau, tau_c=self._tau, alpha=1.0, horizon=self.N)

    def step(self, t: float, y: np.ndarray) -> np.ndarray:
        """Command ``(v_a, Φ)`` for the measurement ``y = (x, y, Ψ, h, v_a, Φ)`` at ``t``.

        ``info.solve_s`` is the wall time of the whole step (re-timing, references, models
        and every QP solve), not of the QP alone.
        """
        t_start = time.perf_counter()
        w, w_ref, w_mod, dt = self._update_wind(t, y)
        tau = self._retime(y, dt)
        st = self._stages_for(self._next_horizon())
        x = self._capture(y, tau)
        sol, cells, x_ref, u_ref, alpha = self._plan(st, x, tau, w_ref, w_mod)
        u = sol.u[0, :2].copy()
        self._u_prev = u
        self.alpha = alpha
        self.last_solution = sol
        self.last_reference = (x_ref, u_ref)
        self.record = {"wind_estimate": w, "x_ref_used": x_ref[0], "u_ref_used": u_ref[0],
                       "path_distance_m": self.retimer.distance}
        self.info = StepInfo(tau=tau, tau_c=self.retimer.tau_c, alpha=alpha, cell=int(cells[0]),
                             solve_s=time.perf_counter() - t_start, status=sol.status,
                             horizon=st.n)
        return u

    # ------------------------------------------------------------------ pieces of a step
    def _rate(self, tau: float) -> float:
        """``dτ/dt`` of the reference at ``τ`` (σ of the wind-feasible timing, else 1)."""
        if self.timing is None:
            return 1.0
        self._tau1[0] = tau
        return float(self.timing.rate(self._tau1)[0][0])

    def _retime(self, y: np.ndarray, dt: float) -> float:
        """The virtual time of this step: (8.34)'s advance, then (8.20) per the policy."""
        if dt > 0.0:
            # the advance α σ Te only matters when the policy may skip the re-timing
            rate = self.alpha * self._rate(self._tau) if self._threshold > 0.0 else self.alpha
            self._tau = self.retimer.step(y[:2], rate)
        return self._tau

    def _next_horizon(self) -> int:
        return self.N

    def capture_offset(self, distance: float) -> float:
        """Position error shown to the QP at ``distance`` from the closest point [m]."""
        p = self.path
        if not distance > p.capture_distance:
            return float(distance)
        return min(max(p.capture_gain * distance ** (2.0 / 3.0), p.capture_distance),
                   p.capture_max)

    def _capture(self, y: np.ndarray, tau: float) -> np.ndarray:
        """The state shown to the QP: the measurement, moved toward the path when far."""
        xv = self._x_virtual
        xv[:] = y[:3]
        d = self.retimer.distance
        if d > self.path.capture_distance:
            cap = self.capture_offset(d)
            z = self.closest.point(tau)
            k = 1.0 - cap / d
            xv[0] -= k * (xv[0] - z[0])
            xv[1] -= k * (xv[1] - z[1])
        return xv

    def _reference(self, st: _Stages, tau: float, alpha: float,
                   w_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Reference of the stages at ``τ + α t_s``, flown at ``α σ`` (the same path)."""
        timing = self.timing
        if timing is not None:
            taus = timing.advance(tau, alpha * st.offsets) if alpha != 1.0 \
                else timing.advance(tau, st.offsets)
            taus[0] = tau
            sg, sl = timing.rate(taus)
            if alpha != 1.0:
                sg = alpha * sg
                sl = alpha * sl
            return self.sampler.reference(taus, w_ref, sg, sl)
        taus = tau + alpha * st.offsets
        if alpha == 1.0:
            return self.sampler.reference(taus, w_ref)
        return self.sampler.reference(taus, w_ref, np.full(taus.size, alpha), None)

    def _select(self, st: _Stages, x: np.ndarray, x_ref: np.ndarray,
                u_ref: np.ndarray) -> tuple[bool, np.ndarray | None]:
        """Voronoi cells of the stages and their models in ``st.A``, ``st.B``.

        Returns ``(changed, P)``: whether the matrices changed since the last call, and
        the new terminal weight (``None`` when unchanged).
        """
        s = self.settings
        n = st.n
        table = self.table
        if s.model == "time-varying" and n > 1:
            cells = table.select_stages(x, self._u_prev, x_ref, u_ref, st.fx, st.fu)
        else:
            j = table.select_one(x, self._u_prev, None if st.cells is None else int(st.cells[0]))
            if st.cells is not None and st.wind_key == self.rebuilds and st.cells[0] == j:
                return False, None
            cells = np.full(n, j)
        key = self.rebuilds
        if st.cells is not None and st.wind_key == key and np.array_equal(cells, st.cells):
            return False, None
        st.cells = cells
        st.wind_key = key
        for dt, ks in st.groups:
            tab = self.tables[dt]
            st.A[ks] = tab.A[cells[ks]]
            st.B[ks, :, :2] = tab.B[cells[ks]]
        self._extra_columns(st, cells)
        if s.terminal != "riccati":
            return True, None
        last = self.tables[float(st.h[-1])]
        st.P = last.terminal_costs(self.Q, self.R)[cells[-1]]
        return True, st.P

    def _f_d(self, st: _Stages, x: np.ndarray, u: np.ndarray, w: np.ndarray,
             u_end: np.ndarray | None = None) -> np.ndarray:
        """``f^d`` of every stage with its own step, ``x (..., n, 3)`` → ``(..., n, 3)``
        (input ramped to ``u_end`` when given)."""
        sys_ = self.trajectory.system
        d = w if (w[0] != 0.0 or w[1] != 0.0) else None
        method = self.settings.discretization
        if self._uav:                           # the tracking controller's closed form
            return _uav_step(sys_, x, u, st.h, method, d, u_end)  # type: ignore[arg-type]
        out = np.empty(x.shape)
        for dt, ks in st.groups:
            out[..., ks, :] = discretize(sys_, x[..., ks, :], u[..., ks, :], dt, method, d,
                                         None if u_end is None else u_end[..., ks, :])
        return out

    def _affine(self, st: _Stages, x_ref: np.ndarray, u_ref: np.ndarray,
                w_mod: np.ndarray) -> np.ndarray:
        """``c`` (the model's residual along the reference, ``affine = "reference"``) or
        ``d`` (the cells' affine terms (8.14) with the wind terms), ``(n, 3)``."""
        n = st.n
        s = self.settings
        if s.affine == "reference":
            # expansion about the reference: c_k = f^d(x_k^ref, u_k^ref, w) − x_{k+1}^ref
            c = self._f_d(st, x_ref[:n], u_ref[:n], w_mod, self._u_end(u_ref, n))
            c -= x_ref[1:n + 1]
            return c
        cells = st.cells
        dd = np.empty((n, 3))
        for dt, ks in st.groups:
            tab = self.tables[dt]
            ck = cells[ks]                                          # type: ignore[index]
            dd[ks] = (tab.d[ck] + tab.branch_shift(ck, x_ref[ks])
                      + tab.E[ck] @ (w_mod - tab.wind))
        return dd

    def _extra_columns(self, st: _Stages, cells: np.ndarray) -> None:
        """Columns of the extra QP inputs in ``st.B[:, :, 2:]`` (none in this mode)."""

    def _solve(self, st: _Stages, x: np.ndarray, x_ref: np.ndarray, u_ref: np.ndarray,
               w_mod: np.ndarray, u_prev: np.ndarray, u_ref_qp: np.ndarray,
               select: bool = True, cd: np.ndarray | None = None) -> MPCSolution:
        """Cells (if ``select``), affine terms (unless given) and the QP solve for one
        reference."""
        changed, P = self._select(st, x, x_ref, u_ref) if select else (False, None)
        if cd is None:
            cd = self._affine(st, x_ref, u_ref, w_mod)
        if self.settings.affine == "reference":
            return st.mpc.solve(x, u_prev, st.A, st.B, None, x_ref, u_ref_qp, P=P,
                                model_changed=changed, c=cd)
        return st.mpc.solve(x, u_prev, st.A, st.B, cd, x_ref, u_ref_qp, P=P,
                            model_changed=changed)

    def _plan(self, st: _Stages, x: np.ndarray, tau: float, w_ref: np.ndarray,
              w_mod: np.ndarray) -> tuple[MPCSolution, np.ndarray, np.ndarray, np.ndarray, float]:
        """The plan of this step: ``(solution, cells, x_ref, u_ref, α)``."""
        x_ref, u_ref = self._reference(st, tau, 1.0, w_ref)
        sol = self._solve(st, x, x_ref, u_ref, w_mod, self._u_prev, u_ref[:st.n])
        return sol, st.cells, x_ref, u_ref, 1.0  # type: ignore[return-value]


# --------------------------------------------------------------------------- speed (8.22)
class SpeedMPC(PathMPC):
    """The ``speed`` mode: the speed-profile factor α of (8.22) by a scalar search.

    Same parameters as :class:`PathMPC`. Each step solves the QP of the ``path`` mode for
    the reference at ``τ_c + α t_s`` (re-timed flags ``α σ``) at three to four values of α
    and applies the best (module notes); ``info.alpha`` is that α.

    Attributes
    ----------
    evaluations : int
        QP solves of the last step.
    cost : float
        Cost of (8.22) (plus the α term) of the applied plan.
    """

    name = "speed"

    def __init__(self, trajectory: Trajectory, limits: Limits | None = None,
                 settings: ControllerSettings | None = None, path: PathSettings | None = None,
                 **kw: Any) -> None:
        super().__init__(trajectory, limits, settings, path, **kw)
        self._cw: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._last: tuple[Any, ...] | None = None
        self.evaluations = 0
        self.cost = math.nan

    @property
    def _uses_alpha(self) -> bool:
        return True

    def _next_horizon(self) -> int:
        if not self.settings.adaptive_horizon:
            return self.N
        return self._adapted(np.full(self._n_max, self.alpha))

    def _adapted(self, alpha: np.ndarray) -> int:
        """Remark 8.8: horizon covering the nominal span with stage steps ``α_s dt_s``."""
        hh = self._stage_dts(self._n_max)
        mean_h = self._span / self.N
        return adaptive_horizon(alpha[: self._n_max] * hh / mean_h, self.N, n_max=self._n_max,
                                n_min=self._n_min, rule=self.path.horizon_rule)

    def cost_at(self, alpha: float) -> float:
        """Cost of (8.22) (plus the α term) at ``alpha`` for the state, virtual time and
        wind of the last step — one QP solve, for analysis (``J(α)`` curves, tests); it
        moves the solver's warm start but not the controller's state."""
        if self._last is None:
            raise ScenarioError("cost_at: no step taken yet (call step first)")
        a = float(alpha)
        if not math.isfinite(a) or a <= 0:
            raise ScenarioError(f"alpha: expected a finite number > 0, got {alpha!r}")
        st, x, tau, w_ref, w_mod, u_prev = self._last
        n_eval, u_now = self.evaluations, self._u_prev
        self.evaluations = 1                       # keep the cells of that step
        self._u_prev = u_prev
        try:
            return self._evaluate(st, x, tau, a, w_ref, w_mod)[0]
        finally:
            self.evaluations, self._u_prev = n_eval, u_now

    def _cost_weights(self, st: _Stages) -> tuple[np.ndarray, np.ndarray]:
        """Residual buffer and weights of :meth:`_cost` for ``st`` (built once)."""
        key = st.n
        cw = self._cw.get(key)
        if cw is None:
            n = st.n
            rw = np.asarray(self.settings.rate_weight, float)
            w = np.concatenate([np.tile(self.Q, n - 1), np.tile(self.R, n),
                                (rw / st.h[:-1, None]).ravel(), rw / self.Te])
            cw = self._cw[key] = (np.empty(w.size), w)
        return cw

    def _cost(self, st: _Stages, sol: MPCSolution, x_ref: np.ndarray, u_ref: np.ndarray,
              alpha: float) -> float:
        """Cost of the plan ``sol`` for this reference: the QP's objective (state, terminal,
        input and input-rate terms) plus ``n · alpha_weight · (α − 1)²``."""
        n = st.n
        r, w = self._cost_weights(st)
        m = 3 * (n - 1)
        ex = r[:m].reshape(n - 1, 3)
        np.subtract(sol.x[1:n], x_ref[1:n], out=ex)
        eh = ex[:, 2]
        np.subtract(np.pi, np.mod(np.pi - eh, _TWO_PI), out=eh)
        du = r[m:m + 2 * n].reshape(n, 2)
        np.subtract(sol.u[:, :2], u_ref[:n], out=du)
        m2 = m + 2 * n
        moves = r[m2:m2 + 2 * (n - 1)].reshape(n - 1, 2)
        np.subtract(sol.u[1:, :2], sol.u[:-1, :2], out=moves)
        np.subtract(sol.u[0, :2], self._u_prev, out=r[-2:])
        if self.settings.rate_penalty == "deviation" and n > 1:   # as LinearMPC's cost
            ref_moves = u_ref[1:n] - u_ref[:n - 1]
            r[-2:] -= ref_moves[0] * (self.Te / st.h[0])
            moves -= ref_moves
        J = float(np.dot(r * r, w))
        if st.P is not None and self.settings.terminal == "riccati":
            eN = sol.x[n] - x_ref[n]
            eN[2] = math.pi - (math.pi - eN[2]) % _TWO_PI
            J += float(eN @ st.P @ eN)
        return J + n * float(self.settings.alpha_weight) * (alpha - 1.0) ** 2

    def _probe_references(self, st: _Stages, tau: float, alphas: tuple[float, ...],
                          w_ref: np.ndarray, w_mod: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """References ``(m, n+1, 3)``, ``(m, n+1, 2)`` and residuals ``c (m, n, 3)`` of
        several α in one vectorised pass (what :meth:`_reference` and :meth:`_affine`
        give one α at a time)."""
        a = np.asarray(alphas, float)
        n1 = st.n + 1
        off = (a[:, None] * st.offsets[None, :]).ravel()
        rep = np.repeat(a, n1)
        timing = self.timing
        if timing is not None:
            taus = timing.advance(tau, off)
            taus[::n1] = tau
            sg, sl = timing.rate(taus)
            x, u = self.sampler.reference(taus, w_ref, rep * sg, rep * sl)
        else:
            x, u = self.sampler.reference(tau + off, w_ref, rep, None)
        x3 = x.reshape(a.size, n1, 3)
        u3 = u.reshape(a.size, n1, 2)
        if self.settings.affine != "reference":
            return x3, u3, None
        c = self._f_d(st, x3[:, :-1], u3[:, :-1], w_mod, self._u_end(u3, st.n))
        c -= x3[:, 1:]
        return x3, u3, c

    def _evaluate(self, st: _Stages, x: np.ndarray, tau: float, alpha: float,
                  w_ref: np.ndarray, w_mod: np.ndarray,
                  given: tuple[np.ndarray, np.ndarray, np.ndarray | None] | None = None
                  ) -> tuple[float, tuple[Any, ...]]:
        """QP at one α (the cells are selected at the first evaluation of a step);
        ``given`` = that α's reference and residual from :meth:`_probe_references`."""
        if given is None:
            x_ref, u_ref = self._reference(st, tau, alpha, w_ref)
            cd = None
        else:
            x_ref, u_ref, cd = given
        sol = self._solve(st, x, x_ref, u_ref, w_mod, self._u_prev, u_ref[:st.n],
                          select=self.evaluations == 0, cd=cd)
        cells = st.cells
        self.evaluations += 1
        if sol.status not in (SolverStatus.OK, SolverStatus.INACCURATE, SolverStatus.MAX_ITER):
            return math.inf, (sol, cells, x_ref, u_ref, alpha)
        return self._cost(st, sol, x_ref, u_ref, alpha), (sol, cells, x_ref, u_ref, alpha)

    def _plan(self, st: _Stages, x: np.ndarray, tau: float, w_ref: np.ndarray,
              w_mod: np.ndarray) -> tuple[MPCSolution, np.ndarray, np.ndarray, np.ndarray, float]:
        lo, hi = self.alpha_bounds
        a0 = min(max(self.alpha, lo), hi)
        self.evaluations = 0
        self._last = (st, x.copy(), tau, w_ref.copy(), w_mod.copy(), self._u_prev.copy())
        if hi - lo < 1e-12:
            J, best = self._evaluate(st, x, tau, a0, w_ref, w_mod)
            self.cost = J
            return best  # type: ignore[return-value]
        h = min(self.path.alpha_step, 0.5 * (hi - lo))
        c = min(max(a0, lo + h), hi - h)               # probes inside the bounds
        tried: list[tuple[float, float, tuple[Any, ...]]] = []
        probes = (c, c - h, c + h)                     # c first: warm start from the last step
        xs, us, cs = self._probe_references(st, tau, probes, w_ref, w_mod)
        for i, a in enumerate(probes):
            J, r = self._evaluate(st, x, tau, a, w_ref, w_mod,
                                  (xs[i], us[i], None if cs is None else cs[i]))
            tried.append((J, a, r))
        J0, Jm, Jp = tried[0][0], tried[1][0], tried[2][0]
        curv = Jm - 2.0 * J0 + Jp
        trust = self.path.alpha_trust
        if math.isfinite(curv) and curv > 0.0:
            a_new = c - 0.5 * h * (Jp - Jm) / curv     # vertex of the parabola
        else:                                          # concave or a failed probe: go downhill
            a_new = c - trust if Jm < Jp else c + trust
        a_new = min(max(a_new, a0 - trust, lo), a0 + trust, hi)
        if min(abs(a_new - a) for _, a, _ in tried) > self.path.alpha_tol:
            J, r = self._evaluate(st, x, tau, a_new, w_ref, w_mod)
            tried.append((J, a_new, r))
        J, _, best = min(tried, key=lambda v: v[0])
        self.cost = J
        return best  # type: ignore[return-value]


# --------------------------------------------------------------------------- speed-linear
class SpeedLinearMPC(PathMPC):
    """The ``speed-linear`` mode: α as a QP input through the variable-sampling model.

    Same parameters as :class:`PathMPC`; the QP has the inputs ``(v_a, Φ, α)`` per stage
    (module notes). ``info.alpha`` is the first stage's α, which advances the virtual
    time by (8.34) when the step does not re-time.

    Attributes
    ----------
    alpha_plan : ndarray (n,)
        The α of every stage of the last plan.
    """

    name = "speed-linear"
    _n_qp_inputs = 3

    def __init__(self, trajectory: Trajectory, limits: Limits | None = None,
                 settings: ControllerSettings | None = None, path: PathSettings | None = None,
                 **kw: Any) -> None:
        super().__init__(trajectory, limits, settings, path, **kw)
        self._b2_key: int | None = None
        self._b2 = np.empty((self.table.n_lin, 3))
        self._u3_prev = np.empty(3)
        self._u3_ref: dict[int, np.ndarray] = {}

    @property
    def _uses_alpha(self) -> bool:
        return True

    @property
    def alpha_plan(self) -> np.ndarray:
        """The α of every stage of the last plan."""
        sol = self.last_solution
        return np.ones(self.N) if sol is None else sol.u[:, 2].copy()

    def _next_horizon(self) -> int:
        if not self.settings.adaptive_horizon:
            return self.N
        a = self._alpha_plan
        hh = self._stage_dts(self._n_max)
        mean_h = self._span / self.N
        return adaptive_horizon(a * hh / mean_h, self.N, n_max=self._n_max, n_min=self._n_min,
                                rule=self.path.horizon_rule)

    def _b2_unit(self) -> np.ndarray:
        """``B2 / dt`` at every linearization point (8.32), at the tables' wind."""
        if self._b2_key != self.rebuilds:
            tab = self.table
            w = tab.wind if (tab.wind[0] != 0.0 or tab.wind[1] != 0.0) else None
            self._b2[...] = alpha_linearization(self.trajectory.system, tab.x, tab.u, 1.0,
                                                d=w, form=self.path.b2_form).B2
            self._b2_key = self.rebuilds
        return self._b2

    def _extra_columns(self, st: _Stages, cells: np.ndarray) -> None:
        np.multiply(self._b2_unit()[cells], st.h[:, None], out=st.B[:, :, 2])

    def _affine(self, st: _Stages, x_ref: np.ndarray, u_ref: np.ndarray,
                w_mod: np.ndarray) -> np.ndarray:
        cd = super()._affine(st, x_ref, u_ref, w_mod)
        if self.settings.affine != "reference":
            # the QP adds B2 · α^j (α^j = 1, the reference value of the α input) to the
            # cell's model: take it out of d so that α = 1 is the tracking model (8.13)
            cd -= st.B[:, :, 2]
        return cd

    def _plan(self, st: _Stages, x: np.ndarray, tau: float, w_ref: np.ndarray,
              w_mod: np.ndarray) -> tuple[MPCSolution, np.ndarray, np.ndarray, np.ndarray, float]:
        x_ref, u_ref = self._reference(st, tau, 1.0, w_ref)
        n = st.n
        u3 = self._u3_ref.get(n)
        if u3 is None:
            u3 = self._u3_ref[n] = np.ones((n, 3))
        u3[:, :2] = u_ref[:n]
        up = self._u3_prev
        up[:2] = self._u_prev
        up[2] = self.alpha
        sol = self._solve(st, x, x_ref, u_ref, w_mod, up, u3)
        cells = st.cells
        a = sol.u[:, 2]
        m = min(a.size, self._alpha_plan.size)
        self._alpha_plan[:m] = a[:m]
        self._alpha_plan[m:] = a[-1]
        return sol, cells, x_ref, u_ref, float(a[0])  # type: ignore[return-value]


# --------------------------------------------------------------------------- factories
def make_path(scenario: Scenario, trajectory: Trajectory) -> PathMPC:
    """``path`` mode of a scenario (its limits and controller settings)."""
    return PathMPC(trajectory, scenario.limits, scenario.controller)


def make_speed(scenario: Scenario, trajectory: Trajectory) -> SpeedMPC:
    """``speed`` mode of a scenario."""
    return SpeedMPC(trajectory, scenario.limits, scenario.controller)


def make_speed_linear(scenario: Scenario, trajectory: Trajectory) -> SpeedLinearMPC:
    """``speed-linear`` mode of a scenario."""
    return SpeedLinearMPC(trajectory, scenario.limits, scenario.controller)


def make_l1(scenario: Scenario, trajectory: Trajectory) -> L1Guidance:
    """``l1`` baseline of a scenario: L1 guidance under its limits at its control period."""
    return L1Guidance(trajectory, scenario.limits, scenario.controller.Te)
