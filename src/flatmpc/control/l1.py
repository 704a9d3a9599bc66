"""The L1 nonlinear lateral guidance law (Park, Deyst & How, 2004): the ``l1`` baseline.

This is the family of lateral guidance that PX4 (``ECL_L1_Pos_Controller``) and
ArduPilot (``AP_L1_Control``) fly, applied to the reference *path* (its timing is
ignored), at a constant airspeed, under the same bank and bank-rate limits as the MPC.

Default law (``law="tangent-ff"``), per step:

* closest point ``z(τ_c)`` from :class:`~flatmpc.control.closest_point.ClosestPoint` (forward
  only, bounded window; global first search at :meth:`L1Guidance.reset`), unit tangent
  ``T`` and signed cross-track error ``e`` (> 0 right of the path);
* ``L1 = (ζ T_L1 / π) V_g`` from the period/damping pair, like PX4
  (``L1_ratio = damping · period / π``), never below ``l1_min``;
* PX4's / ArduPilot's ``η = η1 + η2``: ``η1 = asin(−e / L1)``, capped at
  ``capture_angle`` (ArduPilot's 45° track capture), and ``η2`` the angle from the
  ground velocity to ``T``. The L1 reference point is the point at distance L1 from the
  vehicle on the path's tangent line (:attr:`L1Guidance.reference_point`);
* lateral acceleration ``a = V_t² κ/(1 − κ e) + K V_g² / L1 · sin η`` with
  ``K = 4 ζ²`` (PX4's ``K_L1``; Park's 2 at ζ = 1/√2): the L1 term plus the centripetal
  feed-forward of the path curvature κ at the closest point (``V_t`` the ground speed
  along ``T``) — the spline generalisation of PX4's loiter term
  ``V_t² / (R + e)``. Using the ground velocity is what makes the law handle wind;
* bank ``Φ = atan(a / (g cos(Ψ − χ)))`` (χ the course; ``crab_correction=False`` gives
  PX4's plain ``atan(a / g)``), saturated to ``|Φ| ≤ bank`` and rate-limited to
  ``bank_rate · Te`` per step; the airspeed command is constant, rate-limited to
  ``airspeed_rate · Te`` per step.

``law="park"`` is Park's original form on the curved path: the reference point is the
point of the path ahead of ``τ_c`` at distance L1 from the vehicle (a few Newton steps on
``||z(τ) − p|| = L1``; the closest point itself when the vehicle is farther than L1), η
the angle from the ground velocity to it, ``a = K V_g² / L1 · sin η``, no feed-forward.

The chapter's bank-rate limit (0.04 rad/s) is some 25 times slower than a real
autopilot's roll loop, which L1 assumes to be fast. A lateral oscillation of amplitude
``A`` at the L1 period needs a lateral jerk ``A (2π/T)³``, while the rate limit allows
about ``g · bank_rate``; beyond that the rate limiter adds lag and the loop falls into a
limit cycle (observed: ±0.3 rad, ~100 m, after a capture from 450 m). So the period is
scheduled on the distance to the path, ``T = max(period, 2π (d / (m g Φ̇_max))^{1/3})``
with ``m = jerk_margin`` (0 turns this off); near the path it is the nominal period.

The ground velocity is the measured air velocity ``v_a (cos Ψ, sin Ψ)`` plus the wind
estimate of every controller (:class:`~flatmpc.control.wind_estimator.WindEstimator`, time
constant ``wind_tau``: ``Δp / Δt −`` the mean air velocity over the step, low-passed), or
the known wind if given. Past the
end of the reference the path is continued along its final tangent.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from flatmpc.control.base import Controller, SolverStatus, StepInfo
from flatmpc.errors import ScenarioError
from flatmpc.settings.limits import Limits
from flatmpc.models.uav3dof import G
from flatmpc.control.closest_point import ClosestPoint
from flatmpc.planning.trajectory import Trajectory
from flatmpc.settings.wind import Wind
from flatmpc.control.wind_estimator import WindEstimator
from flatmpc.validate import number

__all__ = ["L1Settings", "L1Guidance"]

# shrink of the per-step rate bound, so |Δu| / Te never exceeds a limit by rounding
_RATE_MARGIN = 1.0 - 1e-9


def _num(name: str, v: object, lo: float, *, open_lo: bool = True) -> float:
    return number(f"l1.{name}", v, lo=lo, lo_open=open_lo)


@dataclass(frozen=True)
class L1Settings:
    """Settings of :class:`L1Guidance` (defaults: PX4's period and damping).

    Attributes
    ----------
    period : float
        Nominal L1 period T [s] (PX4 ``FW_L1_PERIOD``, default 20 there too). Longer is
        smoother and slower.
    damping : float
        L1 damping ζ (PX4 ``FW_L1_DAMPING``), in (0, 2]; gain ``K = 4 ζ²``.
    l1_min : float
        Smallest L1 distance [m].
    airspeed : float or None
        Constant airspeed command [m/s]; ``None`` = the middle of the airspeed range.
        (The mid-range rather than the reference's mean: a lower ground speed leaves
        bank margin in the turns under wind — on the paper path under 5 m/s from the east
        the reference's mean, 24.2 m/s, saturates the bank at 0.43 rad.)
    wind : Wind or None
        Known wind; ``None`` estimates it from the measured positions.
    wind_tau : float
        Time constant of the wind estimator [s].
    crab_correction : bool
        ``tan Φ = a / (g cos(Ψ − χ))``, the exact coordinated-turn relation between the
        ground-track lateral acceleration and the bank under wind (default); ``False``
        is PX4's ``tan Φ = a / g``.
    law : {"tangent-ff", "park"}
        The law, see the module notes.
    capture_angle : float
        Largest ``|η1|`` [rad], the track-capture angle (ArduPilot: 45°), in (0, π/2].
    jerk_margin : float
        Fraction ``m`` of the lateral jerk ``g · bank_rate`` the period scheduling
        allows, in [0, 1]; 0 keeps the period fixed.
    window_s : float
        Look-ahead window of the closest-point search [s].
    table_dt : float
        Table step of the closest-point search [s].
    initial_window_s : float or None
        Span of the first, global closest-point search from ``t0`` at :meth:`reset`
        [s]; ``None`` searches the whole reference (a far start joins the path at its
        closest point, possibly skipping waypoints, as (8.20) reads).
    """

    period: float = 20.0
    damping: float = 0.75
    l1_min: float = 10.0
    airspeed: float | None = None
    wind: Wind | None = None
    wind_tau: float = 2.0
    crab_correction: bool = True
    law: str = "tangent-ff"
    capture_angle: float = math.pi / 4
    jerk_margin: float = 0.5
    window_s: float = 5.0
    table_dt: float = 0.05
    initial_window_s: float | None = None

    def __post_init__(self) -> None:
        _num("period", self.period, 0.0)
        _num("damping", self.damping, 0.0)
        if self.damping > 2.0:
            raise ScenarioError(f"l1.damping: expected a value in (0, 2], got {self.damping!r}")
        _num("l1_min", self.l1_min, 0.0)
        if self.airspeed is not None:
            _num("airspeed", self.airspeed, 0.0)
        if self.wind is not None and not isinstance(self.wind, Wind):
            raise ScenarioError(f"l1.wind: expected a flatmpc.Wind or None, got {self.wind!r}")
        _num("wind_tau", self.wind_tau, 0.0)
        if not isinstance(self.crab_correction, bool):
            raise ScenarioError(f"l1.crab_correction: expected true or false, "
                                f"got {self.crab_correction!r}")
        if self.law not in ("tangent-ff", "park"):
            raise ScenarioError(f"l1.law: expected 'tangent-ff' or 'park', got {self.law!r}")
        _num("capture_angle", self.capture_angle, 0.0)
        if self.capture_angle > math.pi / 2:
            raise ScenarioError(f"l1.capture_angle: expected a value in (0, pi/2] rad, "
                                f"got {self.capture_angle!r}")
        _num("jerk_margin", self.jerk_margin, 0.0, open_lo=False)
        if self.jerk_margin > 1.0:
            raise ScenarioError(f"l1.jerk_margin: expected a value in [0, 1], "
                                f"got {self.jerk_margin!r}")
        _num("window_s", self.window_s, 0.0)
        _num("table_dt", self.table_dt, 0.0)
        if self.initial_window_s is not None:
            _num("initial_window_s", self.initial_window_s, 0.0)

    @property
    def l1_ratio(self) -> float:
        """``L1 / V_g = ζ T / π`` [s]."""
        return self.damping * self.period / math.pi

    @property
    def gain(self) -> float:
        """``K = 4 ζ²`` of ``a = K V² / L1 · sin η``."""
        return 4.0 * self.damping ** 2


class L1Guidance(Controller):
    """L1 lateral guidance along a reference path, with constant airspeed.

    Parameters
    ----------
    trajectory : Trajectory
        The reference; its path (not its timing) is followed.
    limits : Limits
        Airspeed, bank and rate limits honoured by the commands.
    Te : float
        Control period [s] (the rate limits act per step of ``Te``).
    settings : L1Settings
        Gains and options.

    Attributes
    ----------
    info : StepInfo
        ``tau = tau_c`` = closest-point time, ``status = NO_SOLVER``, ``solve_s`` the
        wall time of the step.
    wind_estimate : ndarray (2,)
        Current wind estimate [m/s].
    l1_distance : float
        L1 used at the last step [m].
    eta : float
        Angle from the ground velocity to the reference point at the last step [rad].
    reference_point : ndarray (2,)
        The L1 reference point of the last step [m].
    record : dict
        Per-step values for the simulator's ``SimResult.extras``: ``"l1_m"`` (L1
        distance [m]), ``"eta"`` [rad], ``"wind_estimate"`` ((2,) [m/s]).
    """

    def __init__(self, trajectory: Trajectory, limits: Limits = Limits(), Te: float = 0.01,
                 settings: L1Settings = L1Settings()) -> None:
        if not isinstance(trajectory, Trajectory):
            raise ScenarioError(f"trajectory: expected a flatmpc.Trajectory, "
                                f"got {type(trajectory).__name__}")
        if not isinstance(limits, Limits):
            raise ScenarioError(f"limits: expected a flatmpc.Limits, got {type(limits).__name__}")
        if not isinstance(settings, L1Settings):
            raise ScenarioError(f"settings: expected an L1Settings, got {type(settings).__name__}")
        self.Te = _num("Te", Te, 0.0)
        self.trajectory = trajectory
        self.limits = limits
        self.settings = settings
        self.closest = ClosestPoint(trajectory, window_s=settings.window_s,
                                    table_dt=min(settings.table_dt, settings.window_s),
                                    initial_window_s=settings.initial_window_s)
        va = (settings.airspeed if settings.airspeed is not None
              else 0.5 * (limits.airspeed_min + limits.airspeed_max))
        self.airspeed_cmd = min(max(va, limits.airspeed_min), limits.airspeed_max)
        zf = trajectory.flat(trajectory.tf)[0]
        vf = trajectory.flat(trajectory.tf, 1)[0]
        self._z_end = (float(zf[0]), float(zf[1]))
        self._v_end = (float(vf[0]), float(vf[1]))
        self._dphi = limits.bank_rate * self.Te * _RATE_MARGIN
        self._sin_capture = math.sin(settings.capture_angle)
        self._jerk = settings.jerk_margin * G * limits.bank_rate
        self._dva = limits.airspeed_rate * self.Te * _RATE_MARGIN
        self.info = StepInfo(status=SolverStatus.NO_SOLVER)
        self.wind_estimate = np.zeros(2) if settings.wind is None else settings.wind.vector
        self.l1_distance = float("nan")
        self.eta = float("nan")
        self.reference_point = np.full(2, np.nan)
        self.record: dict[str, object] = {}
        self._tau = trajectory.t0
        self._u = np.array([self.airspeed_cmd, 0.0])
        self._estimator = WindEstimator(settings.wind_tau)
        self._t_prev: float | None = None

    # ------------------------------------------------------------------ Controller API
    def reset(self, t0: float, y0: np.ndarray, u0: np.ndarray) -> None:
        """Start a run: global closest-point search from ``y0``, commands start at ``u0``."""
        y0 = np.asarray(y0, float)
        u0 = np.asarray(u0, float)
        if y0.shape != (6,):
            raise ScenarioError(f"y0: expected shape (6,) = (x, y, psi, h, v_a, phi), "
                                f"got {y0.shape}")
        if u0.shape != (2,) or not np.all(np.isfinite(u0)):
            raise ScenarioError(f"u0: expected 2 finite numbers (v_a, phi), got {u0!r}")
        self._tau = self.closest.reset(y0[:2])
        self._u = u0.copy()
        self._t_prev = float(t0) if np.all(np.isfinite(y0)) else None
        if self.settings.wind is None:
            self._estimator.reset(y0)
            self.wind_estimate = np.zeros(2)
        self.info = StepInfo(tau=self._tau, tau_c=self._tau, status=SolverStatus.NO_SOLVER)

    def step(self, t: float, y: np.ndarray) -> np.ndarray:
        """Command ``(v_a, Φ)`` for the measurement ``y = (x, y, Ψ, h, v_a, Φ)`` at ``t``."""
        t_start = time.perf_counter()
        px, py, psi, va = float(y[0]), float(y[1]), float(y[2]), float(y[4])
        if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(psi)
                and math.isfinite(va) and va > 0.0):
            # hold the last command (within the rate limits by construction)
            self.info = StepInfo(tau=self._tau, tau_c=self._tau,
                                 solve_s=time.perf_counter() - t_start,
                                 status=SolverStatus.BAD_MEASUREMENT)
            return self._u.copy()
        c, s = math.cos(psi), math.sin(psi)
        if self.settings.wind is None:
            # differenced against the last accepted measurement (a rejected one is skipped)
            dt = 0.0 if self._t_prev is None else float(t) - self._t_prev
            self.wind_estimate = self._estimator.update(y, dt)
        self._t_prev = float(t)
        wx, wy = float(self.wind_estimate[0]), float(self.wind_estimate[1])
        vgx, vgy = va * c + wx, va * s + wy
        vg = max(math.hypot(vgx, vgy), 1.0)

        st = self.settings
        tau = self.closest.update((px, py), self._tau)
        self._tau = tau
        d = self.closest.distance
        period = st.period
        if self._jerk > 0.0:
            # an oscillation of amplitude d at period T needs a lateral jerk d (2π/T)³:
            # keep it within what the bank-rate limit allows (no rate-limit limit cycle)
            period = max(period, 2.0 * math.pi * (d / self._jerk) ** (1.0 / 3.0))
        l1 = max(st.damping * period / math.pi * vg, st.l1_min)
        if st.law == "park":
            rx, ry = self._l1_point(tau, px, py, d, l1)
            lx, ly = rx - px, ry - py
            eta = math.atan2(vgx * ly - vgy * lx, vgx * lx + vgy * ly)
            acc_ff = 0.0
        else:
            J = self._jet(tau)
            zx, zy, zdx, zdy = J[0][0], J[0][1], J[1][0], J[1][1]
            sp = max(math.hypot(zdx, zdy), 1e-9)
            tx, ty = zdx / sp, zdy / sp
            e = (px - zx) * (-ty) + (py - zy) * tx          # cross-track, > 0 right of the path
            x1 = min(max(-e / l1, -self._sin_capture), self._sin_capture)
            eta = math.asin(x1) + math.atan2(vgx * ty - vgy * tx, vgx * tx + vgy * ty)
            eta = math.atan2(math.sin(eta), math.cos(eta))
            rx = zx + tx * l1 * math.sqrt(1.0 - x1 * x1)
            ry = zy + ty * l1 * math.sqrt(1.0 - x1 * x1)
            # centripetal feed-forward of the path curvature (PX4's loiter term), on the
            # parallel curve through the vehicle: κ / (1 − κ e)
            if tau >= self.closest.tf and (px - zx) * tx + (py - zy) * ty > 0.0:
                acc_ff = 0.0                                 # past the end: a straight line
            else:
                kappa = (zdx * J[2][1] - zdy * J[2][0]) / sp ** 3
                kappa /= max(1.0 - kappa * e, 0.5)
                vt = vgx * tx + vgy * ty
                acc_ff = vt * vt * kappa
        sin_eta = math.sin(eta) if abs(eta) <= 0.5 * math.pi else math.copysign(1.0, eta)
        acc = acc_ff + st.gain * vg * vg / l1 * sin_eta
        tan_phi = acc / G
        if st.crab_correction:
            cos_crab = (vgx * c + vgy * s) / vg
            tan_phi /= max(cos_crab, 0.5)
        phi_des = min(max(math.atan(tan_phi), -self.limits.bank), self.limits.bank)

        phi_prev, va_prev = float(self._u[1]), float(self._u[0])
        phi = phi_prev + min(max(phi_des - phi_prev, -self._dphi), self._dphi)
        phi = min(max(phi, -self.limits.bank), self.limits.bank)
        va_cmd = va_prev + min(max(self.airspeed_cmd - va_prev, -self._dva), self._dva)
        va_cmd = min(max(va_cmd, self.limits.airspeed_min), self.limits.airspeed_max)
        self._u = np.array([va_cmd, phi])

        self.l1_distance, self.eta = l1, eta
        self.reference_point = np.array([rx, ry])
        self.record = {"l1_m": l1, "eta": eta, "wind_estimate": self.wind_estimate}
        self.info = StepInfo(tau=tau, tau_c=tau, alpha=1.0, cell=-1,
                             solve_s=time.perf_counter() - t_start,
                             status=SolverStatus.NO_SOLVER, horizon=0)
        return self._u.copy()

    # ------------------------------------------------------------------ internals
    def _jet(self, tau: float) -> list[list[float]]:
        return self.closest.jet(tau).tolist()

    def _path(self, tau: float) -> tuple[float, float, float, float]:
        """``(z, ż)`` at τ, continued along the final tangent past ``tf``."""
        tf = self.closest.tf
        if tau > tf:
            (zx, zy), (vx, vy) = self._z_end, self._v_end
            return zx + (tau - tf) * vx, zy + (tau - tf) * vy, vx, vy
        J = self.closest.jet(tau)
        return float(J[0, 0]), float(J[0, 1]), float(J[1, 0]), float(J[1, 1])

    def _l1_point(self, tau_c: float, px: float, py: float, d: float,
                  l1: float) -> tuple[float, float]:
        """Point of the path ahead of ``τ_c`` at distance ``l1`` from ``p`` (or ``z(τ_c)``)."""
        zx, zy, vx, vy = self._path(tau_c)
        if not d < l1:
            return zx, zy
        speed = max(math.hypot(vx, vy), 1e-6)
        tau = tau_c + math.sqrt(l1 * l1 - d * d) / speed
        for _ in range(4):
            zx, zy, vx, vy = self._path(tau)
            ex, ey = zx - px, zy - py
            r = math.hypot(ex, ey)
            dr = (ex * vx + ey * vy) / max(r, 1e-9)
            if dr <= 1e-6:
                break
            step = (r - l1) / dr
            tau = max(tau - step, tau_c)
            if abs(step) * speed < 1e-3:
                break
        zx, zy, _, _ = self._path(tau)
        return zx, zy
