"""An autopilot for a JSBSim aircraft, designed from the model itself.

:func:`design_autopilot` trims the aircraft at an airspeed and altitude (JSBSim's full
trim), linearises it there (JSBSim's ``FGLinearization``) and reads the coefficients of
the classical transfer functions (Beard & McLain §5.4) off the state-space matrices::

    a_φ1 = −∂ṗ/∂p,  a_φ2 = ∂ṗ/∂δa                       (roll)
    a_θ1 = −(M_q + Z_α),  a_θ2 = M_q Z_α − M_α ∂α̇/∂q,  a_θ3 = ∂q̇/∂δe
                                                          (pitch, short period)
    a_V1 = −∂V̇/∂V,  a_V2 = ∂V̇/∂δt                       (airspeed)

with ``M_x = ∂q̇/∂x`` and ``Z_α = ∂α̇/∂α``. The bandwidths follow from the surfaces'
authority (Beard & McLain §6.1): a roll error of ``roll_error_full_aileron`` commands
full aileron, so ``ω_φ = sqrt(|a_φ2| / e_φ)``; a pitch error of
``pitch_error_full_elevator`` full elevator, so ``ω_θ = sqrt(a_θ2 + |a_θ3| / e_θ)``; the
altitude loop is ``altitude_separation`` times slower than pitch; the throttle loop has
``omega_V`` (slow by default: a piston engine's propeller lags the throttle by about a
second, which the first-order airspeed model omits, and a faster loop cycles between idle
and full throttle); a yaw damper adds ``yaw_damping`` [1/s] to the yaw rate's decay
(``k_r = yaw_damping / |∂ṙ/∂δr|``). The altitude loop is then checked in a turn flown
on the model (:data:`TURN_CHECK_BANK`, :data:`TURN_CHECK_S`): where the altitude or the
airspeed still swings more than :data:`TURN_CHECK_ALTITUDE_M` /
:data:`TURN_CHECK_AIRSPEED_MPS` at its end, the altitude loop is made slower (the next of
:data:`TURN_CHECK_SEPARATIONS`). The gains come from :meth:`~flatmpc.sim.autopilot.AutopilotGains.from_coefficients`, the same pole placement
as the built-in 6-DOF plant's, and the control law is
:class:`~flatmpc.sim.autopilot.Autopilot`'s.

Where JSBSim's trim fails (e.g. "udot doesn't appear to be trimmable"), the aircraft is
linearised where it stands and then *settled*: flown wings level for
:data:`SETTLE_S` seconds under the designed autopilot, its controls at the end becoming
the feed-forward. :attr:`AircraftDesign.trimmed` says which happened.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from flatmpc.errors import ScenarioError
from flatmpc.models.fixedwing import TransferFunctions, TrimResult
from flatmpc.sim.autopilot import Autopilot, AutopilotDesign, AutopilotGains
from flatmpc.validate import positive_fields
from flatmpc.sim.jsbsim.fdm import (FT, TRIM_CONTROLS, Aircraft, apply_controls, import_jsbsim,
                                    log_tail, set_initial, set_throttle, started, throttle_names,
                                    trim)

__all__ = ["AircraftDesign", "JSBSimAutopilotDesign", "SETTLE_S", "design_autopilot",
           "coefficients_from_linearisation"]

#: Length of the settling flight where JSBSim's trim fails [s].
SETTLE_S = 40.0

#: The JSBSim time step of the design's flights [s] (200 Hz).
DESIGN_DT = 0.005

#: The turn check: bank [rad] and length [s] of the turn flown with the designed gains,
#: the peak-to-peak altitude [m] and airspeed [m/s] over its last 10 s that pass, and the
#: altitude-loop separations tried in turn (from the design's ``altitude_separation`` up)
#: until they do.
TURN_CHECK_BANK = 0.4
TURN_CHECK_S = 30.0
TURN_CHECK_ALTITUDE_M = 1.0
TURN_CHECK_AIRSPEED_MPS = 0.5
TURN_CHECK_SEPARATIONS = (8.0, 12.0, 18.0, 27.0)


@dataclass(frozen=True)
class JSBSimAutopilotDesign:
    """Design choices of the autopilot of a JSBSim aircraft (see the module docstring).

    Attributes
    ----------
    roll_error_full_aileron : float
        Bank error [rad] that commands full aileron.
    pitch_error_full_elevator : float
        Pitch error [rad] that commands full elevator.
    zeta_phi, zeta_theta : float
        Damping of the roll and pitch loops (raised where the airframe is damped more).
    altitude_separation : float
        ``ω_θ / ω_h`` (≥ 5).
    zeta_h : float
        Damping of the altitude loop.
    omega_V, zeta_V : float
        Natural frequency [rad/s] and damping of the throttle loop.
    yaw_damping : float
        Yaw-rate decay [1/s] the yaw damper adds.
    p_wo : float
        Washout corner of the yaw damper [rad/s].
    theta_limit : float
        Limit of the pitch command [rad].
    altitude_zone : float
        The altitude error is clipped to ± this [m].
    """

    roll_error_full_aileron: float = math.radians(15.0)
    pitch_error_full_elevator: float = math.radians(10.0)
    zeta_phi: float = 0.707
    zeta_theta: float = 0.707
    altitude_separation: float = 8.0
    zeta_h: float = 0.8
    omega_V: float = 0.3
    zeta_V: float = 0.9
    yaw_damping: float = 3.0
    p_wo: float = 0.45
    theta_limit: float = math.radians(20.0)
    altitude_zone: float = 15.0

    def __post_init__(self) -> None:
        positive_fields(self)
        if self.altitude_separation < 5.0:
            raise ScenarioError(f"JSBSimAutopilotDesign.altitude_separation: expected >= 5, got "
                                f"{self.altitude_separation!r}")


@dataclass(frozen=True)
class AircraftDesign:
    """What :func:`design_autopilot` found for one aircraft at one operating point.

    Attributes
    ----------
    aircraft : Aircraft
        The aircraft.
    airspeed, altitude : float
        Operating point: true airspeed [m/s], altitude [m].
    trim : TrimResult
        Feed-forward: attitude and controls (JSBSim's normalised commands).
    trimmed : bool
        ``True`` where JSBSim's trim converged, ``False`` where the aircraft was settled.
    trim_controls : dict
        The trim tabs JSBSim's trim set (``fcs/pitch-trim-cmd-norm``, ...).
    coefficients : TransferFunctions
        The transfer-function coefficients read off the linearisation.
    design : AutopilotDesign
        The loop bandwidths and damping chosen.
    gains : AutopilotGains
        The autopilot's gains.
    turn_check : tuple of (float, float, float)
        The turn checks flown: altitude-loop separation, peak-to-peak altitude [m] and
        airspeed [m/s] over the turn's last 10 s; the last is the design's.
    """

    aircraft: Aircraft
    airspeed: float
    altitude: float
    trim: TrimResult
    trimmed: bool
    trim_controls: dict[str, float]
    coefficients: TransferFunctions
    design: AutopilotDesign
    gains: AutopilotGains
    turn_check: tuple[tuple[float, float, float], ...] = ()

    def summary(self) -> str:
        """What was found, in a few lines (printed by ``flatmpc simulate --plant jsbsim``)."""
        t, c, d, g = self.trim, self.coefficients, self.design, self.gains
        how = "JSBSim trim" if self.trimmed else f"settled in a {SETTLE_S:.0f} s level flight " \
                                                 f"(JSBSim's trim failed)"
        omega_h = d.omega_theta / d.altitude_separation
        return "\n".join([
            f"aircraft {self.aircraft.label} at {self.airspeed:.1f} m/s, {self.altitude:.0f} m: "
            f"{how}: alpha {math.degrees(t.alpha):.1f} deg, pitch {math.degrees(t.theta):.1f} "
            f"deg, throttle {t.throttle:.2f}, elevator {t.elevator:+.2f}, aileron "
            f"{t.aileron:+.2f}, rudder {t.rudder:+.2f}",
            f"  roll: a_phi1 {c.a_phi1:.2f} 1/s, a_phi2 {c.a_phi2:.2f} 1/s^2 -> kp {g.kp_phi:.2f}, "
            f"kd {g.kd_phi:.3f}; bandwidth {d.omega_phi:.2f} rad/s, damping {d.zeta_phi:.2f}",
            f"  pitch: a_theta1 {c.a_theta1:.2f}, a_theta2 {c.a_theta2:.2f}, a_theta3 "
            f"{c.a_theta3:.2f} -> kp {g.kp_theta:.2f}, kd {g.kd_theta:.3f}; bandwidth "
            f"{d.omega_theta:.2f} rad/s",
            f"  altitude: kp {g.kp_h:.4f} rad/m, ki {g.ki_h:.5f} rad/(m s); bandwidth "
            f"{omega_h:.2f} rad/s",
            f"  airspeed: a_V1 {c.a_V1:.3f} 1/s, a_V2 {c.a_V2:.2f} m/s^2 -> kp {g.kp_V:.3f}, ki "
            f"{g.ki_V:.3f}; bandwidth {d.omega_V:.2f} rad/s",
            f"  yaw damper: k_r {g.k_r:.3f}, washout {g.p_wo:.2f} rad/s",
            *(f"  turn check at {math.degrees(TURN_CHECK_BANK):.0f} deg of bank, altitude loop "
              f"{sep:g}x slower than pitch: altitude {dh:.2f} m, airspeed {dv:.2f} m/s peak "
              f"to peak" for sep, dh, dv in self.turn_check),
        ])


def coefficients_from_linearisation(x_names: list[str], u_names: list[str], A: np.ndarray,
                                    B: np.ndarray,
                                    airspeed: float) -> tuple[TransferFunctions, float]:
    """The transfer-function coefficients of a JSBSim linearisation (formulas in the
    module docstring), and the rudder's yaw authority ``∂ṙ/∂δr`` [1/s²]. ``A`` and ``B``
    are in JSBSim's units (ft/s for ``Vt``)."""
    xi = {n: i for i, n in enumerate(x_names)}
    ui = {n: i for i, n in enumerate(u_names)}
    for name in ("Vt", "Alpha", "Q", "Beta", "P", "R"):
        if name not in xi:
            raise ScenarioError(f"simulation.aircraft: JSBSim's linearisation has no state "
                                f"{name!r} (states {x_names})")
    if "ThtlCmd" not in ui:
        raise ScenarioError("simulation.aircraft: the aircraft has no throttle (no engine): "
                            "its airspeed cannot be held")
    v, al, q, be, p, r = (xi[n] for n in ("Vt", "Alpha", "Q", "Beta", "P", "R"))
    th, da, de, dr = (ui[n] for n in ("ThtlCmd", "DaCmd", "DeCmd", "DrCmd"))
    theta = xi.get("Theta")
    m_q, m_a, z_a, a_q = A[q, q], A[q, al], A[al, al], A[al, q]
    return TransferFunctions(
        a_phi1=float(-A[p, p]), a_phi2=float(B[p, da]),
        a_theta1=float(-(m_q + z_a)), a_theta2=float(m_q * z_a - m_a * a_q),
        a_theta3=float(B[q, de]),
        a_V1=float(-A[v, v]), a_V2=float(B[v, th] * FT),
        a_V3=float(-A[v, theta] * FT) if theta is not None else 9.81,
        a_beta1=float(-A[be, be]), a_beta2=float(B[be, dr]),
        airspeed=float(airspeed)), float(B[r, dr])


_CACHE: dict[tuple[Any, ...], AircraftDesign] = {}


def design_autopilot(aircraft: Aircraft | str, airspeed: float, altitude: float,
                     design: JSBSimAutopilotDesign = JSBSimAutopilotDesign()) -> AircraftDesign:
    """Trim, linearise and design the autopilot of ``aircraft`` at a true airspeed [m/s]
    and altitude [m] (cached: the same arguments give the same design object).

    Raises
    ------
    ScenarioError
        If the aircraft does not load, has no engine, or neither trims nor settles there.
    """
    if not isinstance(design, JSBSimAutopilotDesign):
        raise ScenarioError(f"design: expected a JSBSimAutopilotDesign, got "
                            f"{type(design).__name__}")
    ac = Aircraft.resolve(aircraft)
    key = (ac, round(float(airspeed), 3), round(float(altitude), 1), design)
    if key not in _CACHE:
        _CACHE[key] = _design(ac, float(airspeed), float(altitude), design)
    return _CACHE[key]


def _design(ac: Aircraft, airspeed: float, altitude: float,
            choice: JSBSimAutopilotDesign) -> AircraftDesign:
    jsbsim = import_jsbsim()
    fdm = started(ac, DESIGN_DT, airspeed, altitude, spin_up=5)   # spun up for the trim
    tr = trim(fdm, airspeed, altitude)
    if tr is None:
        set_initial(fdm, airspeed, altitude)
        set_throttle(fdm, 0.6)
    trim_controls = {k: float(fdm[k]) for k in TRIM_CONTROLS} if tr is not None else {}
    lin = jsbsim.FGLinearization(fdm)
    coeffs, n_dr = coefficients_from_linearisation(
        list(lin.x_names), list(lin.u_names), np.asarray(lin.system_matrix),
        np.asarray(lin.input_matrix), airspeed)
    # the altitude loop is checked in a turn flown on the model itself: the short-period
    # coefficients are approximate, and a loop too close to the pitch loop rings there
    tried: list[tuple[float, float, float]] = []
    seps = [choice.altitude_separation] + [v for v in TURN_CHECK_SEPARATIONS
                                           if v > choice.altitude_separation]
    for sep in seps:
        ap_design = _bandwidths(coeffs, n_dr, dataclasses.replace(choice, altitude_separation=sep))
        gains = AutopilotGains.from_coefficients(coeffs, ap_design, surface_limit=1.0)
        # the damper opposes the yaw rate: δr = k_r r with k_r ∂ṙ/∂δr < 0, whatever the
        # sign convention of the rudder (AutopilotDesign holds magnitudes only)
        gains = dataclasses.replace(gains, k_r=-math.copysign(gains.k_r, n_dr)
                                    if abs(n_dr) > 1e-6 else 0.0)
        if tr is None:
            tr = _settle(ac, airspeed, altitude, gains)
        dh, dv = _turn_check(ac, airspeed, altitude, tr, trim_controls, gains)
        tried.append((sep, dh, dv))
        if dh <= TURN_CHECK_ALTITUDE_M and dv <= TURN_CHECK_AIRSPEED_MPS:
            break
    return AircraftDesign(aircraft=ac, airspeed=airspeed, altitude=altitude, trim=tr,
                          trimmed=bool(trim_controls), trim_controls=trim_controls,
                          coefficients=coeffs, design=ap_design, gains=gains,
                          turn_check=tuple(tried))


def _bandwidths(c: TransferFunctions, n_dr: float, d: JSBSimAutopilotDesign) -> AutopilotDesign:
    """The loop frequencies and damping by the surfaces' authority (module docstring)."""
    for name, value in (("a_phi2 (roll authority)", c.a_phi2),
                        ("a_theta3 (pitch authority)", c.a_theta3),
                        ("a_V2 (throttle authority)", c.a_V2)):
        if not math.isfinite(value) or abs(value) < 1e-6:
            raise ScenarioError(f"simulation.aircraft: the linearisation gives {name} = {value}: "
                                f"the autopilot cannot be designed")
    omega_phi = math.sqrt(abs(c.a_phi2) / d.roll_error_full_aileron)
    omega_theta = math.sqrt(max(c.a_theta2 + abs(c.a_theta3) / d.pitch_error_full_elevator,
                                abs(c.a_theta3) / d.pitch_error_full_elevator))
    # where the airframe alone damps more than asked, keep its damping (no negative gain)
    zeta_phi = max(d.zeta_phi, c.a_phi1 / (2.0 * omega_phi))
    zeta_theta = max(d.zeta_theta, c.a_theta1 / (2.0 * omega_theta))
    zeta_v = max(d.zeta_V, c.a_V1 / (2.0 * d.omega_V))
    return AutopilotDesign(omega_phi=omega_phi, zeta_phi=zeta_phi, omega_theta=omega_theta,
                           zeta_theta=zeta_theta, altitude_separation=d.altitude_separation,
                           zeta_h=d.zeta_h, omega_V=d.omega_V, zeta_V=zeta_v,
                           k_r=d.yaw_damping / abs(n_dr) if abs(n_dr) > 1e-6 else 1e-9,
                           p_wo=d.p_wo, theta_limit=d.theta_limit,
                           altitude_zone=d.altitude_zone)


def _fly(fdm: Any, ap: Autopilot, airspeed: float, altitude: float, bank: float,
         seconds: float) -> np.ndarray:
    """Fly ``fdm`` under ``ap`` holding ``airspeed`` and ``altitude``, the bank command
    ramping to ``bank`` at 0.15 rad/s; rows ``(h, v_a, δe, δa, δr, δt, θ, α)`` per step."""
    throttles = throttle_names(fdm)
    steps = int(round(seconds / DESIGN_DT))
    out = np.empty((steps, 8))
    for k in range(steps):
        h = fdm["position/h-sl-meters"]
        x = (0.0, 0.0, -h, 0.0, 0.0, 0.0, fdm["attitude/phi-rad"], fdm["attitude/theta-rad"], 0.0,
             fdm["velocities/p-rad_sec"], fdm["velocities/q-rad_sec"], fdm["velocities/r-rad_sec"])
        va = fdm["velocities/vt-fps"] * FT
        phi_c = math.copysign(min(abs(bank), 0.15 * k * DESIGN_DT), bank)
        de, da, dr, dt = ap.step(airspeed, phi_c, altitude, x, va)
        apply_controls(fdm, de, da, dr, dt, throttles)
        fdm.run()
        out[k] = (h, va, de, da, dr, dt, fdm["attitude/theta-rad"], fdm["aero/alpha-rad"])
    return out


def _turn_check(ac: Aircraft, airspeed: float, altitude: float, tr: TrimResult,
                trim_controls: dict[str, float], gains: AutopilotGains) -> tuple[float, float]:
    """Fly a turn at :data:`TURN_CHECK_BANK` from the trim for :data:`TURN_CHECK_S`
    seconds; the peak-to-peak altitude [m] and airspeed [m/s] over its last 10 s."""
    fdm = started(ac, DESIGN_DT, airspeed, altitude)
    if trim_controls:
        trim(fdm, airspeed, altitude)
    else:
        set_throttle(fdm, tr.throttle)
    rows = _fly(fdm, Autopilot(gains, tr, DESIGN_DT), airspeed, altitude, TURN_CHECK_BANK,
                TURN_CHECK_S)
    tail = rows[-int(round(10.0 / DESIGN_DT)):]
    if not np.all(np.isfinite(tail)):
        return math.inf, math.inf
    return float(np.ptp(tail[:, 0])), float(np.ptp(tail[:, 1]))


def _settle(ac: Aircraft, airspeed: float, altitude: float, gains: AutopilotGains) -> TrimResult:
    """Fly wings level at ``airspeed`` and ``altitude`` for :data:`SETTLE_S` seconds and
    return the controls and attitude at the end as the feed-forward."""
    fdm = started(ac, DESIGN_DT, airspeed, altitude)
    guess = TrimResult(airspeed=airspeed, alpha=0.0, beta=0.0, theta=0.0, elevator=0.0,
                       aileron=0.0, rudder=0.0, throttle=0.6, residual=float("nan"))
    set_throttle(fdm, guess.throttle)
    rows = _fly(fdm, Autopilot(gains, guess, DESIGN_DT), airspeed, altitude, 0.0, SETTLE_S)
    acc = rows[-int(round(5.0 / DESIGN_DT)):].mean(axis=0)
    h_err = fdm["position/h-sl-meters"] - altitude
    v_err = fdm["velocities/vt-fps"] * FT - airspeed
    if not (math.isfinite(h_err) and abs(h_err) < 5.0 and abs(v_err) < 2.0):
        raise ScenarioError(f"simulation.aircraft: {ac.label} neither trims nor settles at "
                            f"{airspeed:.1f} m/s and {altitude:.0f} m (after {SETTLE_S:.0f} s "
                            f"its altitude is off by {h_err:.1f} m, its airspeed by {v_err:.1f} "
                            f"m/s) {log_tail()}".strip())
    return TrimResult(airspeed=airspeed, alpha=float(acc[7]), beta=0.0, theta=float(acc[6]),
                      elevator=float(acc[2]), aileron=float(acc[3]), rudder=float(acc[4]),
                      throttle=float(acc[5]), residual=float(abs(v_err) + abs(h_err)))
