"""Successive-loop-closure autopilot of the 6-DOF fixed-wing: ``(Va_c, φ_c, h_c) → δ``.

Loops (Beard & McLain ch. 6), all evaluated once per sample ``dt`` (discrete time, the
actuators are held over the sample):

- roll: ``δa = δa* + kp_φ (φ_c − φ) − kd_φ p``;
- yaw damper: ``δr = δr* + k_r s / (s + p_wo) r`` (exact discretisation of the washout);
- altitude → pitch: ``θ_c = θ* + γ_c + kp_h e_h + ki_h ∫ e_h`` with ``e_h = h_c − h``
  clipped to ``±altitude_zone``, ``γ_c`` the reference's flight-path angle (feed-forward
  of a climb, 0 in level flight) and ``θ_c`` limited to ``±theta_limit``;
- pitch: ``δe = δe* + kp_θ (θ_c − θ) − kd_θ q``;
- airspeed → throttle: ``δt = δt* + kp_V e_V + ki_V ∫ e_V`` clipped to [0, 1];

surfaces saturated at the airframe's ``surface_limit``. The starred values are the trim
(feed-forward), so the integrators start at zero at the trim. Both integrators use
conditional integration (anti-windup): a step that would drive a saturated output
further into its limit is not integrated.

Gains come from the transfer functions at trim (:func:`~flatmpc.models.fixedwing.
transfer_functions`) and the design choices of :class:`AutopilotDesign`, by pole
placement of the second-order loops::

    kp_φ = ω_φ² / a_φ2,               kd_φ = (2 ζ_φ ω_φ − a_φ1) / a_φ2
    kp_θ = (ω_θ² − a_θ2) / a_θ3,      kd_θ = (2 ζ_θ ω_θ − a_θ1) / a_θ3
    K_θDC = kp_θ a_θ3 / (a_θ2 + kp_θ a_θ3),  ω_h = ω_θ / W_h
    kp_h = 2 ζ_h ω_h / (K_θDC Va*),   ki_h = ω_h² / (K_θDC Va*)
    kp_V = (2 ζ_V ω_V − a_V1) / a_V2, ki_V = ω_V² / a_V2
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from flatmpc.errors import ScenarioError
from flatmpc.validate import positive_fields
from flatmpc.models.fixedwing import (AEROSONDE, FixedWingParams, TransferFunctions, TrimResult,
                                      transfer_functions)
from flatmpc.models.fixedwing import trim as _trim_at

__all__ = ["AutopilotDesign", "AutopilotGains", "Autopilot", "climb_feedforward"]


def climb_feedforward(va_c: float, climb_rate: float) -> tuple[float, float]:
    """The autopilot's airspeed command and flight-path feed-forward for a climb.

    The planar model's airspeed ``v_a`` is horizontal, so a reference climbing at ``ḣ``
    asks for the airspeed ``sqrt(v_a² + ḣ²)`` on the flight-path angle
    ``asin(ḣ / V)`` (clipped to ±30°).

    Returns
    -------
    (float, float)
        Airspeed command [m/s] and flight-path angle [rad] (``(va_c, 0)`` in level flight).
    """
    if climb_rate == 0.0:
        return va_c, 0.0
    va = math.sqrt(va_c * va_c + climb_rate * climb_rate)
    return va, math.asin(max(-0.5, min(0.5, climb_rate / va)))


@dataclass(frozen=True)
class AutopilotDesign:
    """Design choices of the successive-loop-closure autopilot.

    The defaults are the typical choices of Beard & McLain. They are stable at any
    sample time up to ~0.01 s: the fastest closed-loop poles are the pitch pair at
    ``ω_θ = 24`` rad/s and the roll pair at 20 rad/s, so ``ω dt ≤ 0.12`` at the plant's
    default 0.005 s (``≤ 0.24`` at 0.01 s, where the sample-and-hold lag ``ω dt / 2`` still
    costs only ~7° of phase); RK4 on these poles is accurate far below its stability bound
    ``|λ| dt ≈ 2.8``.

    Attributes
    ----------
    omega_phi, zeta_phi : float
        Roll loop natural frequency [rad/s] and damping.
    omega_theta, zeta_theta : float
        Pitch loop natural frequency [rad/s] and damping.
    altitude_separation : float
        Bandwidth separation ``W_h = ω_θ / ω_h`` of the altitude loop (≥ 5).
    zeta_h : float
        Altitude loop damping.
    omega_V, zeta_V : float
        Airspeed (throttle) loop natural frequency [rad/s] and damping.
    k_r, p_wo : float
        Yaw damper gain [rad per rad/s] and washout corner [rad/s].
    theta_limit : float
        Limit of the pitch command [rad] (±).
    altitude_zone : float
        The altitude error is clipped to ± this [m].
    """

    omega_phi: float = 20.0
    zeta_phi: float = 0.707
    omega_theta: float = 24.0
    zeta_theta: float = 0.707
    altitude_separation: float = 30.0
    zeta_h: float = 0.8
    omega_V: float = 3.0
    zeta_V: float = 0.707
    k_r: float = 0.2
    p_wo: float = 0.45
    theta_limit: float = math.radians(30.0)
    altitude_zone: float = 10.0

    def __post_init__(self) -> None:
        positive_fields(self)
        if self.altitude_separation < 5.0:
            raise ScenarioError(f"AutopilotDesign.altitude_separation: expected >= 5 "
                                f"(loops must be separated), got {self.altitude_separation!r}")


@dataclass(frozen=True)
class AutopilotGains:
    """Gains and limits of the autopilot (see the module docstring for the laws).

    Attributes
    ----------
    kp_phi, kd_phi : float
        Roll proportional [rad/rad] and rate [rad per rad/s] gains.
    kp_theta, kd_theta : float
        Pitch gains (negative for the Aerosonde: nose-up needs negative elevator).
    k_theta_dc : float
        DC gain of the closed pitch loop.
    kp_h, ki_h : float
        Altitude PI gains [rad/m], [rad/(m s)].
    kp_V, ki_V : float
        Airspeed PI gains [1/(m/s)], [1/m].
    k_r, p_wo : float
        Yaw damper gain and washout corner [rad/s].
    theta_limit, altitude_zone, surface_limit : float
        Pitch-command limit [rad], altitude-error clip [m], surface limit [rad].
    """

    kp_phi: float
    kd_phi: float
    kp_theta: float
    kd_theta: float
    k_theta_dc: float
    kp_h: float
    ki_h: float
    kp_V: float
    ki_V: float
    k_r: float
    p_wo: float
    theta_limit: float
    altitude_zone: float
    surface_limit: float

    @classmethod
    def from_trim(cls, params: FixedWingParams = AEROSONDE, trim: TrimResult | None = None,
                  design: AutopilotDesign = AutopilotDesign()) -> "AutopilotGains":
        """Gains by pole placement on the transfer functions at ``trim``.

        Parameters
        ----------
        params : FixedWingParams
            Airframe.
        trim : TrimResult, optional
            Operating point; default the trim at 25 m/s.
        design : AutopilotDesign
            Loop bandwidths and damping.

        Returns
        -------
        AutopilotGains
        """
        t = _trim_at(25.0, params) if trim is None else trim
        return cls.from_coefficients(transfer_functions(t, params), design,
                                     params.surface_limit)

    @classmethod
    def from_coefficients(cls, tf: TransferFunctions, design: AutopilotDesign = AutopilotDesign(),
                          surface_limit: float = 1.0) -> "AutopilotGains":
        """Gains by pole placement on the transfer-function coefficients of any airframe.

        Parameters
        ----------
        tf : TransferFunctions
            Coefficients at the operating point (from the 6-DOF model's trim, or from
            another model's linearisation, e.g. :mod:`flatmpc.sim.jsbsim`).
        design : AutopilotDesign
            Loop bandwidths and damping.
        surface_limit : float
            Saturation of every surface, in the unit the coefficients use (rad, or a
            normalised command).

        Returns
        -------
        AutopilotGains
        """
        if not isinstance(design, AutopilotDesign):
            raise ScenarioError(f"design: expected an AutopilotDesign, got {type(design).__name__}")
        d = design
        kp_phi = d.omega_phi**2 / tf.a_phi2
        kd_phi = (2.0 * d.zeta_phi * d.omega_phi - tf.a_phi1) / tf.a_phi2
        kp_theta = (d.omega_theta**2 - tf.a_theta2) / tf.a_theta3
        kd_theta = (2.0 * d.zeta_theta * d.omega_theta - tf.a_theta1) / tf.a_theta3
        k_dc = kp_theta * tf.a_theta3 / (tf.a_theta2 + kp_theta * tf.a_theta3)
        omega_h = d.omega_theta / d.altitude_separation
        kp_h = 2.0 * d.zeta_h * omega_h / (k_dc * tf.airspeed)
        ki_h = omega_h**2 / (k_dc * tf.airspeed)
        kp_v = (2.0 * d.zeta_V * d.omega_V - tf.a_V1) / tf.a_V2
        ki_v = d.omega_V**2 / tf.a_V2
        return cls(kp_phi=kp_phi, kd_phi=kd_phi, kp_theta=kp_theta, kd_theta=kd_theta,
                   k_theta_dc=k_dc, kp_h=kp_h, ki_h=ki_h, kp_V=kp_v, ki_V=ki_v,
                   k_r=d.k_r, p_wo=d.p_wo, theta_limit=d.theta_limit,
                   altitude_zone=d.altitude_zone, surface_limit=float(surface_limit))


class Autopilot:
    """Discrete-time autopilot holding ``(Va_c, φ_c, h_c)``, sampled every ``dt``.

    Parameters
    ----------
    gains : AutopilotGains
        Gains and limits.
    trim : TrimResult
        Feed-forward actuators and pitch (usually the trim at the initial airspeed).
    dt : float
        Sample time [s].
    """

    def __init__(self, gains: AutopilotGains, trim: TrimResult, dt: float) -> None:
        self.gains = gains
        self.trim = trim
        self.dt = 0.0
        self.set_dt(dt)
        self.reset()

    def set_dt(self, dt: float) -> None:
        """Change the sample time [s], keeping the integrator and washout states."""
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt) \
                or dt <= 0.0:
            raise ScenarioError(f"dt: expected a finite number > 0 s, got {dt!r}")
        self.dt = float(dt)
        self._a_wo = math.exp(-self.gains.p_wo * self.dt)
        self._b_wo = (1.0 - self._a_wo) / self.gains.p_wo * self.gains.k_r

    def reset(self) -> None:
        """Zero the integrators and the washout state."""
        self.int_h = 0.0
        self.int_V = 0.0
        self.xi_r = 0.0
        self.theta_c = self.trim.theta

    def step(self, va_c: float, phi_c: float, h_c: float, x: Any,
             va: float, gamma_c: float = 0.0) -> tuple[float, float, float, float]:
        """Actuators for one sample.

        Parameters
        ----------
        va_c, phi_c, h_c : float
            Airspeed [m/s], bank [rad] and altitude [m] commands.
        x : sequence of 12 floats
            Plant state ``(pn, pe, pd, u, v, w, φ, θ, ψ, p, q, r)``.
        va : float
            Measured airspeed [m/s].
        gamma_c : float
            Flight-path angle of the altitude reference [rad], added to the pitch command
            as feed-forward (0 for level flight).

        Returns
        -------
        (δe, δa, δr, δt) : tuple of float
            Saturated actuators.
        """
        g = self.gains
        t = self.trim
        lim = g.surface_limit
        dt = self.dt
        h = -x[2]
        phi, theta, p, q, r = x[6], x[7], x[9], x[10], x[11]
        # roll
        da = t.aileron + g.kp_phi * (phi_c - phi) - g.kd_phi * p
        da = lim if da > lim else -lim if da < -lim else da
        # yaw damper (washout output uses the current state, then the state advances)
        dr = t.rudder + g.k_r * r - g.p_wo * self.xi_r
        self.xi_r = self._a_wo * self.xi_r + self._b_wo * r
        dr = lim if dr > lim else -lim if dr < -lim else dr
        # altitude -> pitch command (PI, conditional integration)
        z = g.altitude_zone
        e_h = h_c - h
        e_h = z if e_h > z else -z if e_h < -z else e_h
        i_new = self.int_h + dt * e_h
        th_c = t.theta + gamma_c + g.kp_h * e_h + g.ki_h * i_new
        tl = g.theta_limit
        if th_c > tl:
            th_c = tl
            if e_h <= 0.0:
                self.int_h = i_new
        elif th_c < -tl:
            th_c = -tl
            if e_h >= 0.0:
                self.int_h = i_new
        else:
            self.int_h = i_new
        self.theta_c = th_c
        # pitch
        de = t.elevator + g.kp_theta * (th_c - theta) - g.kd_theta * q
        de = lim if de > lim else -lim if de < -lim else de
        # airspeed -> throttle (PI, conditional integration)
        e_v = va_c - va
        i_new = self.int_V + dt * e_v
        dth = t.throttle + g.kp_V * e_v + g.ki_V * i_new
        if dth > 1.0:
            dth = 1.0
            if e_v <= 0.0:
                self.int_V = i_new
        elif dth < 0.0:
            dth = 0.0
            if e_v >= 0.0:
                self.int_V = i_new
        else:
            self.int_V = i_new
        return de, da, dr, dth
