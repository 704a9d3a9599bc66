"""The 12-state 6-DOF fixed-wing model of Beard & McLain, with the Aerosonde parameters.

State ``x = (pn, pe, pd, u, v, w, φ, θ, ψ, p, q, r)`` (NED position [m], body velocity
relative to the ground [m/s], 3-2-1 Euler angles [rad], body rates [rad/s]); actuators
``δ = (δe, δa, δr, δt)`` (elevator, aileron, rudder [rad], throttle in [0, 1]). Frames:
NED inertial, body x forward, y right, z down; altitude ``h = −pd``.

The aerodynamics use the sigmoid-blended lift curve, the quadratic drag polar
``C_D = C_Dp + (C_L0 + C_Lα α)² / (π e AR)`` and the motor/propeller model in which the
propeller speed Ω is the positive root of the motor/propeller torque balance; the
propeller torque enters the roll moment with a minus sign. Reference: R. W. Beard and
T. W. McLain, *Small Unmanned Aircraft: Theory and Practice*, Princeton, 2012, ch. 3-6.

The numerical core is written with plain float arithmetic (``math``) on closures that
bind the parameters once (:func:`_core`), because a 6-DOF simulation calls it hundreds of
thousands of times; the public functions :func:`derivatives` and :func:`forces_moments`
wrap it for arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from functools import lru_cache
from types import SimpleNamespace
from typing import Any

import numpy as np
from scipy.optimize import root

from flatmpc.errors import ScenarioError

__all__ = [
    "FixedWingParams", "AEROSONDE", "TrimResult", "TransferFunctions", "STATE_NAMES",
    "ACTUATOR_NAMES", "derivatives", "forces_moments", "trim", "transfer_functions",
]

#: Names of the 12 states, in order.
STATE_NAMES = ("pn", "pe", "pd", "u", "v", "w", "phi", "theta", "psi", "p", "q", "r")
#: Names of the 4 actuators, in order.
ACTUATOR_NAMES = ("elevator", "aileron", "rudder", "throttle")

# Parameters that must be strictly positive (checked in FixedWingParams.__post_init__).
_POSITIVE = ("mass", "Jx", "Jy", "Jz", "S_wing", "b", "c", "rho", "e", "g", "M", "alpha0",
             "D_prop", "K_V", "K_Q", "R_motor", "V_max", "C_Q0", "surface_limit")


@dataclass(frozen=True)
class FixedWingParams:
    """Physical parameters of a fixed-wing airframe (defaults: the Aerosonde UAV).

    All quantities are SI, angles in rad. Another airframe is another instance, e.g.
    ``dataclasses.replace(AEROSONDE, mass=13.5)``.

    Attributes
    ----------
    mass : float
        Mass [kg].
    Jx, Jy, Jz, Jxz : float
        Moments and product of inertia in body axes [kg m²].
    S_wing, b, c : float
        Wing area [m²], span [m], mean chord [m].
    rho : float
        Air density [kg/m³].
    e : float
        Oswald efficiency of the quadratic drag polar.
    g : float
        Gravitational acceleration [m/s²].
    C_L_0, C_L_alpha, C_L_q, C_L_delta_e : float
        Lift coefficients (``C_L_q`` per nondimensional rate ``c q / (2 Va)``).
    C_D_0, C_D_alpha : float
        Linear drag-curve coefficients of the published table; informational only,
        the model uses the quadratic polar (see module docstring).
    C_D_p, C_D_q, C_D_delta_e : float
        Parasitic drag and the rate and elevator drag derivatives.
    C_m_0, C_m_alpha, C_m_q, C_m_delta_e : float
        Pitching-moment coefficients.
    M, alpha0 : float
        Steepness and cut-off angle [rad] of the stall blending sigmoid.
    C_Y_*, C_ell_*, C_n_* : float
        Side-force, roll- and yaw-moment coefficients (``0``, ``beta``, ``p``, ``r``,
        ``delta_a``, ``delta_r``); rate derivatives per ``b p / (2 Va)``, ``b r / (2 Va)``.
    D_prop : float
        Propeller diameter [m].
    K_V, K_Q : float
        Motor back-EMF constant [V s/rad] and torque constant [N m/A].
    R_motor, i0, V_max : float
        Motor resistance [Ω], no-load current [A], battery voltage at full throttle [V].
    C_Q0, C_Q1, C_Q2, C_T0, C_T1, C_T2 : float
        Propeller torque and thrust coefficients (quadratic fits in the advance ratio).
    surface_limit : float
        Deflection limit of elevator, aileron and rudder [rad] (±).
    """

    mass: float = 11.0
    Jx: float = 0.8244
    Jy: float = 1.135
    Jz: float = 1.759
    Jxz: float = 0.1204
    S_wing: float = 0.55
    b: float = 2.8956
    c: float = 0.18994
    rho: float = 1.2682
    e: float = 0.9
    g: float = 9.81
    # longitudinal
    C_L_0: float = 0.23
    C_D_0: float = 0.043
    C_m_0: float = 0.0135
    C_L_alpha: float = 5.61
    C_D_alpha: float = 0.03
    C_m_alpha: float = -2.74
    C_L_q: float = 7.95
    C_D_q: float = 0.0
    C_m_q: float = -38.21
    C_L_delta_e: float = 0.13
    C_D_delta_e: float = 0.0135
    C_m_delta_e: float = -0.99
    M: float = 50.0
    alpha0: float = 0.47
    C_D_p: float = 0.0
    # lateral
    C_Y_0: float = 0.0
    C_ell_0: float = 0.0
    C_n_0: float = 0.0
    C_Y_beta: float = -0.98
    C_ell_beta: float = -0.13
    C_n_beta: float = 0.073
    C_Y_p: float = 0.0
    C_ell_p: float = -0.51
    C_n_p: float = 0.069
    C_Y_r: float = 0.0
    C_ell_r: float = 0.25
    C_n_r: float = -0.095
    C_Y_delta_a: float = 0.075
    C_ell_delta_a: float = 0.17
    C_n_delta_a: float = -0.011
    C_Y_delta_r: float = 0.19
    C_ell_delta_r: float = 0.0024
    C_n_delta_r: float = -0.069
    # motor and propeller
    D_prop: float = 0.508
    K_V: float = 60.0 / (2.0 * math.pi * 145.0)
    K_Q: float = 60.0 / (2.0 * math.pi * 145.0)
    R_motor: float = 0.042
    i0: float = 1.5
    V_max: float = 44.4
    C_Q2: float = -0.01664
    C_Q1: float = 0.004970
    C_Q0: float = 0.005230
    C_T2: float = -0.1079
    C_T1: float = -0.06044
    C_T0: float = 0.09357
    # actuators
    surface_limit: float = math.radians(45.0)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ScenarioError(f"FixedWingParams.{f.name}: expected a finite number, "
                                    f"got {v!r}")
        for name in _POSITIVE:
            if getattr(self, name) <= 0.0:
                raise ScenarioError(f"FixedWingParams.{name}: expected a value > 0, "
                                    f"got {getattr(self, name)!r}")
        if self.Jx * self.Jz - self.Jxz**2 <= 0.0:
            raise ScenarioError(f"FixedWingParams.Jxz: inertia not positive definite "
                                f"(Jx Jz - Jxz² <= 0 with Jxz = {self.Jxz!r})")

    @property
    def aspect_ratio(self) -> float:
        """Aspect ratio ``b² / S``."""
        return self.b**2 / self.S_wing

    @property
    def gammas(self) -> tuple[float, ...]:
        """Inertia constants ``(Γ, Γ1, ..., Γ8)`` of the rotational equations."""
        jx, jy, jz, jxz = self.Jx, self.Jy, self.Jz, self.Jxz
        gam = jx * jz - jxz**2
        return (gam,
                jxz * (jx - jy + jz) / gam,
                (jz * (jz - jy) + jxz**2) / gam,
                jz / gam,
                jxz / gam,
                (jz - jx) / jy,
                jxz / jy,
                ((jx - jy) * jx + jxz**2) / gam,
                jx / gam)


#: The Aerosonde UAV of Beard & McLain.
AEROSONDE = FixedWingParams()


# --------------------------------------------------------------------------- float core
@lru_cache(maxsize=16)
def _core(p: FixedWingParams) -> SimpleNamespace:
    """Closures over the constants of ``p``: ``prop``, ``fm`` and ``rhs`` on plain floats.

    ``rhs(x, de, da, dr, dt, wn, we, wd, ug, vg, wg)`` takes the state as a sequence of 12
    floats, the actuators, the steady wind in NED and the gust in body axes, and returns
    the 12 derivatives as a tuple.
    """
    sqrt, sin, cos, tan, atan2, asin, exp = (math.sqrt, math.sin, math.cos, math.tan,
                                             math.atan2, math.asin, math.exp)
    m = p.mass
    inv_m = 1.0 / m
    mg = m * p.g
    _, g1, g2, g3, g4, g5, g6, g7, g8 = p.gammas
    inv_jy = 1.0 / p.Jy
    b, c = p.b, p.c
    half_rho_s = 0.5 * p.rho * p.S_wing          # q̄S = half_rho_s Va²
    quarter_rho_s = 0.25 * p.rho * p.S_wing      # q̄S / (2 Va) = quarter_rho_s Va
    k_polar = 1.0 / (math.pi * p.e * p.aspect_ratio)
    M, a0 = p.M, p.alpha0
    cl0, cla, clq, clde = p.C_L_0, p.C_L_alpha, p.C_L_q * c, p.C_L_delta_e
    cdp, cdq, cdde = p.C_D_p, p.C_D_q * c, p.C_D_delta_e
    cm0, cma, cmq, cmde = p.C_m_0, p.C_m_alpha, p.C_m_q * c * c, p.C_m_delta_e
    cy0, cyb, cyp, cyr, cyda, cydr = (p.C_Y_0, p.C_Y_beta, p.C_Y_p * b, p.C_Y_r * b,
                                      p.C_Y_delta_a, p.C_Y_delta_r)
    cl0_, clb, clp, clr, clda, cldr = (p.C_ell_0, p.C_ell_beta, p.C_ell_p * b * b,
                                       p.C_ell_r * b * b, p.C_ell_delta_a, p.C_ell_delta_r)
    cn0, cnb, cnp, cnr, cnda, cndr = (p.C_n_0, p.C_n_beta, p.C_n_p * b * b, p.C_n_r * b * b,
                                      p.C_n_delta_a, p.C_n_delta_r)
    rho, d = p.rho, p.D_prop
    two_pi = 2.0 * math.pi
    qa = rho * d**5 * p.C_Q0 / two_pi**2          # a of the Ω quadratic (= Q_p Ω² coefficient)
    qb1 = rho * d**4 * p.C_Q1 / two_pi            # b = qb1 Va + qb0
    qb0 = p.K_Q * p.K_V / p.R_motor
    qc2 = rho * d**3 * p.C_Q2                     # c = qc2 Va² - qcv V_in + qc0
    qcv = p.K_Q / p.R_motor
    qc0 = p.K_Q * p.i0
    t0 = rho * d**4 * p.C_T0 / two_pi**2
    t1 = rho * d**3 * p.C_T1 / two_pi
    t2 = rho * d**2 * p.C_T2
    inv_2qa = 0.5 / qa
    vmax = p.V_max

    def prop(va: float, dt: float) -> tuple[float, float]:
        """Thrust [N] and torque [N m] of the motor/propeller at airspeed va, throttle dt."""
        bq = qb1 * va + qb0
        cq = qc2 * va * va - qcv * vmax * dt + qc0
        disc = bq * bq - 4.0 * qa * cq
        om = (-bq + sqrt(disc if disc > 0.0 else 0.0)) * inv_2qa
        if om < 0.0:                       # no positive root: propeller stopped
            om = 0.0
        va2 = va * va
        return (t0 * om * om + t1 * va * om + t2 * va2,
                qa * om * om + qb1 * va * om + qc2 * va2)

    def fm(ur: float, vr: float, wr: float, p_: float, q: float, r: float,
           sph: float, cph: float, sth: float, cth: float,
           de: float, da: float, dr: float, dt: float) -> tuple[float, ...]:
        """(fx, fy, fz, l, m, n, Va, alpha, beta) from air-relative body velocity."""
        va2 = ur * ur + vr * vr + wr * wr
        va = sqrt(va2)
        alpha = atan2(wr, ur)
        if va > 0.0:
            s = vr / va
            beta = asin(1.0 if s > 1.0 else -1.0 if s < -1.0 else s)
        else:
            beta = 0.0
        qs = half_rho_s * va2
        qsv = quarter_rho_s * va
        e1 = exp(-M * (alpha - a0))
        e2 = exp(M * (alpha + a0))
        sigma = (1.0 + e1 + e2) / ((1.0 + e1) * (1.0 + e2))
        sa, ca = sin(alpha), cos(alpha)
        cl_lin = cl0 + cla * alpha
        flat = sa * sa * ca
        cl = (1.0 - sigma) * cl_lin + sigma * (2.0 * flat if alpha > 0.0
                                               else -2.0 * flat if alpha < 0.0 else 0.0)
        cd = cdp + k_polar * cl_lin * cl_lin
        lift = qs * (cl + clde * de) + qsv * clq * q
        drag = qs * (cd + cdde * de) + qsv * cdq * q
        thrust, torque = prop(va, dt)
        fx = -mg * sth + thrust - ca * drag + sa * lift
        fz = mg * cth * cph - sa * drag - ca * lift
        fy = (mg * cth * sph + qs * (cy0 + cyb * beta + cyda * da + cydr * dr)
              + qsv * (cyp * p_ + cyr * r))
        ell = (qs * b * (cl0_ + clb * beta + clda * da + cldr * dr)
               + qsv * (clp * p_ + clr * r) - torque)
        mm = qs * c * (cm0 + cma * alpha + cmde * de) + qsv * cmq * q
        nn = qs * b * (cn0 + cnb * beta + cnda * da + cndr * dr) + qsv * (cnp * p_ + cnr * r)
        return fx, fy, fz, ell, mm, nn, va, alpha, beta

    def air(x: Any, wn: float, we: float, wd: float, ug: float, vg: float,
            wg: float) -> tuple[float, float, float, float, float, float, float]:
        """Air-relative body velocity (ur, vr, wr) and sin/cos of φ, θ for state x."""
        _, _, _, u, v, w, phi, th, psi = x[:9]
        sph, cph, sth, cth, sps, cps = sin(phi), cos(phi), sin(th), cos(th), sin(psi), cos(psi)
        # wind_body = R^T wind_ned
        wbx = cth * cps * wn + cth * sps * we - sth * wd
        wby = ((sph * sth * cps - cph * sps) * wn + (sph * sth * sps + cph * cps) * we
               + sph * cth * wd)
        wbz = ((cph * sth * cps + sph * sps) * wn + (cph * sth * sps - sph * cps) * we
               + cph * cth * wd)
        return u - wbx - ug, v - wby - vg, w - wbz - wg, sph, cph, sth, cth

    def rhs(x: Any, de: float, da: float, dr: float, dt: float, wn: float, we: float,
            wd: float, ug: float, vg: float, wg: float) -> tuple[float, ...]:
        _, _, _, u, v, w, phi, th, psi, p_, q, r = x
        sph, cph, sth, cth, sps, cps = sin(phi), cos(phi), sin(th), cos(th), sin(psi), cos(psi)
        r11, r21, r31 = cth * cps, cth * sps, -sth
        r12 = sph * sth * cps - cph * sps
        r22 = sph * sth * sps + cph * cps
        r32 = sph * cth
        r13 = cph * sth * cps + sph * sps
        r23 = cph * sth * sps - sph * cps
        r33 = cph * cth
        ur = u - (r11 * wn + r21 * we + r31 * wd) - ug
        vr = v - (r12 * wn + r22 * we + r32 * wd) - vg
        wr = w - (r13 * wn + r23 * we + r33 * wd) - wg
        fx, fy, fz, ell, mm, nn, _, _, _ = fm(ur, vr, wr, p_, q, r, sph, cph, sth, cth,
                                              de, da, dr, dt)
        qs_rc = q * sph + r * cph
        return (r11 * u + r12 * v + r13 * w,
                r21 * u + r22 * v + r23 * w,
                r31 * u + r32 * v + r33 * w,
                r * v - q * w + fx * inv_m,
                p_ * w - r * u + fy * inv_m,
                q * u - p_ * v + fz * inv_m,
                p_ + qs_rc * tan(th),
                q * cph - r * sph,
                qs_rc / cth,
                g1 * p_ * q - g2 * q * r + g3 * ell + g4 * nn,
                g5 * p_ * r - g6 * (p_ * p_ - r * r) + mm * inv_jy,
                g7 * p_ * q - g1 * q * r + g4 * ell + g8 * nn)

    return SimpleNamespace(prop=prop, fm=fm, air=air, rhs=rhs)


# --------------------------------------------------------------------------- array API
def _vec(name: str, v: Any, n: int) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape != (n,):
        raise ScenarioError(f"{name}: expected an array of shape ({n},), got shape {a.shape}")
    return a


def _params(params: Any) -> FixedWingParams:
    if not isinstance(params, FixedWingParams):
        raise ScenarioError(f"params: expected a FixedWingParams, got {type(params).__name__}")
    return params


def forces_moments(x: np.ndarray, delta: np.ndarray, wind_ned: np.ndarray = (0.0, 0.0, 0.0),
                   gust_body: np.ndarray = (0.0, 0.0, 0.0),
                   params: FixedWingParams = AEROSONDE) -> tuple[np.ndarray, np.ndarray]:
    """Body-axis forces and moments (gravity, aerodynamics, propulsion) and air data.

    Parameters
    ----------
    x : array_like, shape (12,)
        State ``(pn, pe, pd, u, v, w, φ, θ, ψ, p, q, r)``.
    delta : array_like, shape (4,)
        Actuators ``(δe, δa, δr, δt)``; not saturated here.
    wind_ned : array_like, shape (3,)
        Steady wind in NED [m/s] (rotated into body axes).
    gust_body : array_like, shape (3,)
        Gust in body axes [m/s].
    params : FixedWingParams
        Airframe.

    Returns
    -------
    fm : ndarray, shape (6,)
        ``(fx, fy, fz)`` [N] and ``(l, m, n)`` [N m] in body axes.
    air : ndarray, shape (3,)
        ``(Va [m/s], α [rad], β [rad])``.
    """
    core = _core(_params(params))
    xs = _vec("x", x, 12).tolist()
    de, da, dr, dt = _vec("delta", delta, 4).tolist()
    wn, we, wd = _vec("wind_ned", wind_ned, 3).tolist()
    ug, vg, wg = _vec("gust_body", gust_body, 3).tolist()
    ur, vr, wr, sph, cph, sth, cth = core.air(xs, wn, we, wd, ug, vg, wg)
    out = core.fm(ur, vr, wr, xs[9], xs[10], xs[11], sph, cph, sth, cth, de, da, dr, dt)
    return np.array(out[:6]), np.array(out[6:])


def derivatives(x: np.ndarray, delta: np.ndarray, wind_ned: np.ndarray = (0.0, 0.0, 0.0),
                gust_body: np.ndarray = (0.0, 0.0, 0.0),
                params: FixedWingParams = AEROSONDE) -> np.ndarray:
    """State derivative ``ẋ`` of the 12-state model.

    Parameters
    ----------
    x : array_like, shape (12,)
        State ``(pn, pe, pd, u, v, w, φ, θ, ψ, p, q, r)``.
    delta : array_like, shape (4,)
        Actuators ``(δe, δa, δr, δt)``; not saturated here.
    wind_ned : array_like, shape (3,)
        Steady wind in NED [m/s].
    gust_body : array_like, shape (3,)
        Gust in body axes [m/s].
    params : FixedWingParams
        Airframe.

    Returns
    -------
    ndarray, shape (12,)
    """
    core = _core(_params(params))
    wn, we, wd = _vec("wind_ned", wind_ned, 3).tolist()
    ug, vg, wg = _vec("gust_body", gust_body, 3).tolist()
    return np.array(core.rhs(_vec("x", x, 12).tolist(), *_vec("delta", delta, 4).tolist(),
                             wn, we, wd, ug, vg, wg))


# --------------------------------------------------------------------------- trim
@dataclass(frozen=True)
class TrimResult:
    """Straight-and-level, wings-level trim at one airspeed (no wind).

    Attributes
    ----------
    airspeed : float
        Trim airspeed [m/s].
    alpha, beta : float
        Angle of attack and sideslip [rad] (β is tiny: it balances the propeller torque).
    theta : float
        Pitch angle [rad] (``= alpha`` in level flight).
    elevator, aileron, rudder : float
        Surface deflections [rad].
    throttle : float
        Throttle in [0, 1].
    residual : float
        ``max |ẋ[3:]|`` at the trim (every derivative except position).
    """

    airspeed: float
    alpha: float
    beta: float
    theta: float
    elevator: float
    aileron: float
    rudder: float
    throttle: float
    residual: float

    @property
    def delta(self) -> np.ndarray:
        """Trim actuators ``(δe, δa, δr, δt)``, shape (4,)."""
        return np.array([self.elevator, self.aileron, self.rudder, self.throttle])

    def state(self, north: float = 0.0, east: float = 0.0, altitude: float = 0.0,
              heading: float = 0.0) -> np.ndarray:
        """Trim state, shape (12,), at a position and heading (air-relative velocity)."""
        return _trim_state(self.airspeed, self.alpha, self.beta, north, east, altitude, heading)


def _trim_state(va: float, alpha: float, beta: float, north: float = 0.0, east: float = 0.0,
                altitude: float = 0.0, heading: float = 0.0) -> np.ndarray:
    cb = math.cos(beta)
    return np.array([north, east, -altitude, va * math.cos(alpha) * cb, va * math.sin(beta),
                     va * math.sin(alpha) * cb, 0.0, alpha, heading, 0.0, 0.0, 0.0])


_ZERO3 = (0.0, 0.0, 0.0)


def trim(airspeed: float = 25.0, params: FixedWingParams = AEROSONDE) -> TrimResult:
    """Straight-and-level, wings-level trim at ``airspeed``.

    Solves for ``(α, β, δe, δt, δa, δr)`` such that ``u̇ = v̇ = ẇ = ṗ = q̇ = ṙ = 0`` with
    ``φ = 0``, ``θ = α``, ``p = q = r = 0`` (so the attitude rates vanish as well) by a
    Powell hybrid root solve (:func:`scipy.optimize.root`).

    Parameters
    ----------
    airspeed : float
        Trim airspeed [m/s].
    params : FixedWingParams
        Airframe.

    Returns
    -------
    TrimResult

    Raises
    ------
    ScenarioError
        If the airspeed is not a positive finite number, or the airframe cannot trim at
        it within its actuator limits (throttle in [0, 1], surfaces within ±limit).
    """
    p = _params(params)
    if (isinstance(airspeed, bool) or not isinstance(airspeed, (int, float, np.floating))
            or not math.isfinite(airspeed) or airspeed <= 0.0):
        raise ScenarioError(f"airspeed: expected a finite number > 0 m/s, got {airspeed!r}")
    va = float(airspeed)
    rhs = _core(p).rhs

    def residual(z: np.ndarray) -> np.ndarray:
        alpha, beta, de, dt, da, dr = z
        xd = rhs(_trim_state(va, alpha, beta).tolist(), de, da, dr, dt, *_ZERO3, *_ZERO3)
        return np.array([xd[3], xd[4], xd[5], xd[9], xd[10], xd[11]])

    # initial guess from the linear lift and pitching-moment balances
    cl = p.mass * p.g / (0.5 * p.rho * va * va * p.S_wing)
    a_guess = min(max((cl - p.C_L_0) / p.C_L_alpha, -0.3), 0.3)
    de_guess = -(p.C_m_0 + p.C_m_alpha * a_guess) / p.C_m_delta_e
    z0 = np.array([a_guess, 0.0, de_guess, 0.5, 0.0, 0.0])
    sol = root(residual, z0, method="hybr", options={"xtol": 1e-13})
    alpha, beta, de, dt, da, dr = (float(v) for v in sol.x)
    xd = rhs(_trim_state(va, alpha, beta).tolist(), de, da, dr, dt, *_ZERO3, *_ZERO3)
    res = max(abs(v) for v in xd[3:])
    # the residual is the criterion: hybr may report 'no progress' at a tolerance below
    # what floating point allows although the residual is ~1e-15
    if not math.isfinite(res) or res > 1e-8 or abs(alpha) >= p.alpha0:
        raise ScenarioError(f"airspeed: no straight-and-level trim found at {va} m/s "
                            f"(residual {res:.3g}, alpha {alpha:.3g} rad)")
    if not 0.0 <= dt <= 1.0:
        raise ScenarioError(f"airspeed: trim at {va} m/s needs throttle {dt:.3f}, "
                            "outside [0, 1]")
    for name, val in (("elevator", de), ("aileron", da), ("rudder", dr)):
        if abs(val) > p.surface_limit:
            raise ScenarioError(f"airspeed: trim at {va} m/s needs {name} {val:.3f} rad, "
                                f"beyond ±{p.surface_limit:.3f} rad")
    return TrimResult(airspeed=va, alpha=alpha, beta=beta, theta=alpha, elevator=de,
                      aileron=da, rudder=dr, throttle=dt, residual=res)


# --------------------------------------------------------------------------- transfer functions
@dataclass(frozen=True)
class TransferFunctions:
    """Coefficients of the linear transfer functions at a trim (Beard & McLain §5.4).

    ``φ(s) = a_φ2 / (s (s + a_φ1)) δa``; ``θ(s) = a_θ3 / (s² + a_θ1 s + a_θ2) δe``;
    ``Va(s) = (a_V2 δt − a_V3 (θ − α)) / (s + a_V1)``; ``β(s) = a_β2 / (s + a_β1) δr``.

    Attributes
    ----------
    a_phi1, a_phi2 : float
        Roll [1/s], [1/s²].
    a_theta1, a_theta2, a_theta3 : float
        Pitch [1/s], [1/s²], [1/s²].
    a_V1, a_V2, a_V3 : float
        Airspeed [1/s], [m/s² per unit throttle], [m/s²].
    a_beta1, a_beta2 : float
        Sideslip [1/s], [1/s].
    airspeed : float
        Trim airspeed [m/s].
    """

    a_phi1: float
    a_phi2: float
    a_theta1: float
    a_theta2: float
    a_theta3: float
    a_V1: float
    a_V2: float
    a_V3: float
    a_beta1: float
    a_beta2: float
    airspeed: float


def transfer_functions(trim_result: TrimResult,
                       params: FixedWingParams = AEROSONDE) -> TransferFunctions:
    """Transfer-function coefficients of the model linearised at ``trim_result``.

    The roll, pitch and sideslip coefficients are the closed forms of Beard & McLain;
    the airspeed coefficients use this model's quadratic drag polar and the propeller
    thrust derivatives ``∂T/∂Va`` and ``∂T/∂δt`` (central differences of the propeller
    model).

    Parameters
    ----------
    trim_result : TrimResult
        Operating point (from :func:`trim`).
    params : FixedWingParams
        Airframe used for the trim.

    Returns
    -------
    TransferFunctions
    """
    p = _params(params)
    t = trim_result
    va = t.airspeed
    _, _, _, g3, g4, _, _, _, _ = p.gammas
    c_pp = g3 * p.C_ell_p + g4 * p.C_n_p
    c_pda = g3 * p.C_ell_delta_a + g4 * p.C_n_delta_a
    qsb = 0.5 * p.rho * va * va * p.S_wing * p.b
    k_th = p.rho * va * va * p.c * p.S_wing / (2.0 * p.Jy)
    prop = _core(p).prop
    hv, ht = 1e-4 * max(1.0, va), 1e-5
    dT_dva = (prop(va + hv, t.throttle)[0] - prop(va - hv, t.throttle)[0]) / (2.0 * hv)
    dT_ddt = (prop(va, t.throttle + ht)[0] - prop(va, t.throttle - ht)[0]) / (2.0 * ht)
    cd = p.C_D_p + (p.C_L_0 + p.C_L_alpha * t.alpha) ** 2 / (math.pi * p.e * p.aspect_ratio)
    k_beta = p.rho * va * p.S_wing / (2.0 * p.mass)
    return TransferFunctions(
        a_phi1=-qsb * c_pp * p.b / (2.0 * va),
        a_phi2=qsb * c_pda,
        a_theta1=-k_th * p.C_m_q * p.c / (2.0 * va),
        a_theta2=-k_th * p.C_m_alpha,
        a_theta3=k_th * p.C_m_delta_e,
        a_V1=p.rho * va * p.S_wing / p.mass * (cd + p.C_D_delta_e * t.elevator)
        - dT_dva / p.mass,
        a_V2=dT_ddt / p.mass,
        a_V3=p.g * math.cos(t.theta - t.alpha),
        a_beta1=-k_beta * p.C_Y_beta,
        a_beta2=k_beta * p.C_Y_delta_r,
        airspeed=va,
    )
