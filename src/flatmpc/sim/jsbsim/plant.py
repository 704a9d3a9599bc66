"""A JSBSim aircraft as a :class:`~flatmpc.sim.plant.Plant`, under an autopilot designed
from the model.

Each :meth:`JSBSimPlant.reset` loads a fresh model (so that a seed gives the same
turbulence at every reset), trims it in calm air at the reset airspeed, altitude and
heading (JSBSim's full trim; where it fails, the settled controls of
:func:`~flatmpc.sim.jsbsim.design.design_autopilot`), and starts it with the air moving
at the steady wind, so that the air data start at the trim. Each control period runs
``rate_hz · dt`` JSBSim steps, the autopilot (:class:`~flatmpc.sim.autopilot.Autopilot`
with the designed gains) before each.

The autopilot is designed once per plant, at ``design_airspeed`` and ``design_altitude``
(:func:`~flatmpc.sim.jsbsim.design.design_autopilot`), so that identification flights and
the mission fly the same gains.

Frames: x north and y east [m] on the plane tangent at the start (JSBSim's
``position/from-start-neu-*``), altitude above the terrain at 0 m. The heading is that of
the air velocity over the steady wind (unwrapped), the model's Ψ of (8.35): the nose's
heading differs from it by the sideslip, which a roll's adverse yaw swings the wrong way
first. The airspeed is JSBSim's true airspeed (gusts included).
The steady wind is JSBSim's ``atmosphere/wind-north/east-fps``; turbulence is its
MIL-F-8785C Dryden model (``atmosphere/turb-type`` 3) at :data:`TURBULENCE`'s wind speed
at 20 ft and probability-of-exceedance index, seeded by ``simulation/randomseed``.
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from typing import Any

import numpy as np

from flatmpc.errors import ScenarioError
from flatmpc.sim.autopilot import Autopilot, climb_feedforward
from flatmpc.sim.jsbsim.design import AircraftDesign, JSBSimAutopilotDesign, design_autopilot
from flatmpc.sim.jsbsim.envelope import check_envelope, check_roll_rate, check_vertical
from flatmpc.sim.jsbsim.fdm import (FT, KT, Aircraft, apply_controls, set_initial, set_throttle,
                                    start_engines, throttle_names, trim)
from flatmpc.sim.plant import (Plant, attitude_envelope, command_limits, reset_arguments,
                               saturated_command)
from flatmpc.settings.wind import Wind
from flatmpc.validate import number

__all__ = ["JSBSimPlant", "TURBULENCE"]

#: Turbulence presets: (wind speed at 20 ft [kt], MIL-F-8785C probability-of-exceedance
#: index) — light 15 kt / 3 (10⁻²), moderate 30 kt / 4 (10⁻³).
TURBULENCE = {"none": (0.0, 0), "light": (15.0, 3), "moderate": (30.0, 4)}

_READ = ("position/from-start-neu-n-ft", "position/from-start-neu-e-ft", "position/h-sl-meters",
         "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad", "velocities/p-rad_sec",
         "velocities/q-rad_sec", "velocities/r-rad_sec", "velocities/vt-fps", "position/h-agl-ft",
         "velocities/v-north-fps", "velocities/v-east-fps")


class JSBSimPlant(Plant):
    """A JSBSim aircraft under its designed autopilot, in JSBSim's atmosphere.

    Parameters
    ----------
    aircraft : str, path or Aircraft
        One of JSBSim's shipped aircraft (``"c172p"``) or a user's aircraft folder.
    wind : Wind
        Steady wind.
    gusts : {"none", "light", "moderate"}
        Turbulence preset (:data:`TURBULENCE`).
    seed : int
        Seed of JSBSim's random generator (the same seed, the same turbulence).
    airspeed : (float, float)
        Saturation of the airspeed command [m/s]; checked against the aircraft at the
        first reset (:func:`~flatmpc.sim.jsbsim.envelope.check_envelope`).
    bank : float
        Saturation of the bank command [rad] (±).
    design : JSBSimAutopilotDesign
        Autopilot design choices.
    rate_hz : float
        JSBSim's rate [Hz]; a control period must hold a whole number of its steps.
    check : bool
        Check the limits against the aircraft before the first flight.
    design_airspeed : float or None
        Airspeed [m/s] at which the autopilot is designed (default: the middle of
        ``airspeed``). The gains are the plant's, whatever its resets: an identification
        flight and the mission fly the same autopilot.
    design_altitude : float
        Altitude [m] of the design (and of the envelope check's trims).
    bank_rate : float or None
        The scenario's bank-rate limit [rad/s], checked against the aircraft's roll at
        full aileron (:func:`~flatmpc.sim.jsbsim.envelope.check_roll_rate`); ``None``: not
        checked.
    min_airspeed : float or None
        Envelope: the run stops below this airspeed [m/s] (default 0.7 × the minimum).
    max_bank, max_pitch : float
        Envelope: the run stops beyond these attitude angles [rad].

    Attributes
    ----------
    design_report : AircraftDesign or None
        The autopilot's design for the last reset.
    """

    name = "jsbsim"

    def __init__(self, aircraft: str | Aircraft = "c172p", wind: Wind = Wind(),
                 gusts: str = "none", seed: int = 0, airspeed: tuple[float, float] = (30.0, 55.0),
                 bank: float = math.radians(30.0),
                 design: JSBSimAutopilotDesign = JSBSimAutopilotDesign(), rate_hz: float = 200.0,
                 check: bool = True, min_airspeed: float | None = None,
                 max_bank: float = math.radians(80.0),
                 max_pitch: float = math.radians(60.0), design_airspeed: float | None = None,
                 design_altitude: float = 300.0, bank_rate: float | None = None) -> None:
        self.aircraft = Aircraft.resolve(aircraft)
        if not isinstance(wind, Wind):
            raise ScenarioError(f"wind: expected a Wind, got {type(wind).__name__}")
        if gusts not in TURBULENCE:
            raise ScenarioError(f"gusts: expected one of {tuple(TURBULENCE)}, got {gusts!r}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ScenarioError(f"seed: expected an integer >= 0, got {seed!r}")
        if not isinstance(design, JSBSimAutopilotDesign):
            raise ScenarioError(f"design: expected a JSBSimAutopilotDesign, got "
                                f"{type(design).__name__}")
        lo, hi, bank = command_limits(airspeed, bank)
        rate_hz = number("rate_hz", rate_hz)
        if not 50.0 <= rate_hz <= 2000.0:
            raise ScenarioError(f"rate_hz: expected a rate in [50, 2000] Hz, got {rate_hz}")
        self.wind = wind
        self.gusts = gusts
        self.seed = int(seed)
        self.va_lim = (lo, hi)
        self.bank_lim = bank
        self.design = design
        self.rate_hz = rate_hz
        self.check = bool(check)
        self.min_airspeed = 0.7 * lo if min_airspeed is None else number("min_airspeed",
                                                                          min_airspeed)
        self.max_bank = number("max_bank", max_bank)
        self.max_pitch = number("max_pitch", max_pitch)
        self.design_airspeed = 0.5 * (lo + hi) if design_airspeed is None else \
            number("design_airspeed", design_airspeed)
        self.design_altitude = number("design_altitude", design_altitude)
        if self.design_altitude <= 0.0:
            raise ScenarioError(f"design_altitude: expected a value > 0 m, got {design_altitude}")
        self.bank_rate = None if bank_rate is None else number("bank_rate", bank_rate)
        self.design_report: AircraftDesign | None = None
        self._checked = False
        self._fdm: Any = None
        self.u = np.zeros(2)
        self.altitude_command = 0.0
        self.climb_command = 0.0
        self.t = 0.0
        self.status = "not reset"

    # ------------------------------------------------------------------ Plant interface
    def reset(self, position: np.ndarray, heading: float, airspeed: float) -> None:
        """Trimmed, wings-level flight at ``position (x, y, h)``, heading and airspeed.

        Raises
        ------
        ScenarioError
            If the position is not 3 finite numbers with ``h > 0``, the limits ask the
            aircraft for what it cannot fly, or it neither trims nor settles.
        """
        pos, heading, airspeed = reset_arguments(position, heading, airspeed, "the JSBSim plant")
        altitude = float(pos[2])
        if self.check and not self._checked:   # the speeds first: a design needs them
            check_envelope(self.aircraft, self.va_lim, self.bank_lim, self.design_altitude)
        report = design_autopilot(self.aircraft, self.design_airspeed, self.design_altitude,
                                  self.design)
        if self.check and not self._checked:
            if self.bank_rate is not None:
                check_roll_rate(report, self.bank_rate)
            self._checked = True
        self.design_report = report
        fdm = self.aircraft.new_fdm(1.0 / self.rate_hz)
        fdm["simulation/randomseed"] = self.seed
        set_initial(fdm, airspeed, altitude, heading)
        start_engines(fdm)
        tr = trim(fdm, airspeed, altitude, heading=heading)
        if tr is None:        # the design's settled controls, then the same start
            tr = report.trim
            for k, v in report.trim_controls.items():
                fdm[k] = v
            set_throttle(fdm, tr.throttle)
        theta = tr.theta
        # the same attitude, the air moving at the trim airspeed relative to the wind
        wn, we = float(self.wind.dx), float(self.wind.dy)
        fdm["ic/phi-rad"] = 0.0
        fdm["ic/theta-rad"] = theta
        fdm["ic/psi-true-rad"] = heading % (2.0 * math.pi)
        fdm["ic/vn-fps"] = (airspeed * math.cos(heading) * math.cos(tr.alpha - theta) + wn) / FT
        fdm["ic/ve-fps"] = (airspeed * math.sin(heading) * math.cos(tr.alpha - theta) + we) / FT
        fdm["ic/vd-fps"] = airspeed * math.sin(tr.alpha - theta) / FT
        fdm["ic/h-sl-ft"] = altitude / FT
        for name in ("ic/p-rad_sec", "ic/q-rad_sec", "ic/r-rad_sec"):
            fdm[name] = 0.0
        fdm.run_ic()
        self._fdm = fdm
        self._apply_atmosphere()
        self._nodes = [fdm.get_property_manager().get_node(p) for p in _READ]
        self._throttles = throttle_names(fdm)
        self.autopilot = Autopilot(report.gains, tr, 1.0 / self.rate_hz)
        self.trim_result = tr
        self._x0 = (float(pos[0]), float(pos[1]))
        self._psi = heading
        self._psi_wrapped = math.atan2(math.sin(heading), math.cos(heading))
        self.altitude_command = altitude
        self.climb_command = 0.0
        self.u = np.array([airspeed, 0.0])
        self.t = 0.0
        self.status = "ok"
        self._read()
        self._va = airspeed        # JSBSim updates its air data at the first step

    def command_altitude(self, altitude: float, climb_rate: float = 0.0) -> None:
        """Altitude reference: ``h_ref`` [m] at the start of the next period and its rate
        [m/s] (feed-forward as in :func:`~flatmpc.sim.autopilot.climb_feedforward`)."""
        self.altitude_command = number("altitude", altitude)
        self.climb_command = number("climb_rate", climb_rate)

    def step(self, u_cmd: np.ndarray, dt: float) -> None:
        """Advance ``dt`` [s] holding the saturated command ``(v_a, Φ)``; does nothing once
        :attr:`status` is not ``"ok"``.

        Raises
        ------
        ScenarioError
            If ``dt`` is not a whole number of JSBSim steps or the plant was never reset.
        """
        if self.status == "not reset":
            raise ScenarioError("JSBSimPlant.step: call reset(position, heading, airspeed) first")
        n = int(round(dt * self.rate_hz))
        if n < 1 or abs(n - dt * self.rate_hz) > 1e-6:
            raise ScenarioError(f"dt: expected a whole number of JSBSim steps of "
                                f"{1.0 / self.rate_hz:g} s, got {dt!r}")
        if self.status != "ok":
            return
        cmd = saturated_command(u_cmd, self.va_lim, self.bank_lim)
        if cmd is None:
            self.status = f"invalid command: u_cmd = ({float(u_cmd[0])}, {float(u_cmd[1])})"
            return
        va_c, phi_c = cmd
        self.u = np.array([va_c, phi_c])
        hd_c = self.climb_command
        va_c, gamma_c = climb_feedforward(va_c, hd_c)
        h_c = self.altitude_command
        h = 1.0 / self.rate_hz
        fdm = self._fdm
        ap = self.autopilot
        throttles = self._throttles
        for _ in range(n):
            de, da, dr, dth = ap.step(va_c, phi_c, h_c, self._state, self._va, gamma_c)
            h_c += hd_c * h
            apply_controls(fdm, de, da, dr, dth, throttles)
            fdm.run()
            self.t += h
            self._read()
            reason = self._envelope()
            if reason:
                self.status = reason
                break

    def output(self) -> np.ndarray:
        """Measurement ``(x north, y east, ψ unwrapped, h, v_a true airspeed, φ)``."""
        s = self._state
        return np.array([self._pos[0], self._pos[1], self._psi, -s[2], self._va, s[6]])

    def set_wind(self, wind: Wind) -> None:
        if not isinstance(wind, Wind):
            raise ScenarioError(f"wind: expected a Wind, got {type(wind).__name__}")
        self.wind = wind
        if self._fdm is not None:
            self._apply_atmosphere()

    def calm_copy(self) -> Plant:
        """The same aircraft and autopilot in calm air (no wind, no turbulence)."""
        return JSBSimPlant(self.aircraft, Wind(), "none", self.seed, self.va_lim, self.bank_lim,
                           self.design, self.rate_hz, self.check, self.min_airspeed,
                           self.max_bank, self.max_pitch, self.design_airspeed,
                           self.design_altitude, self.bank_rate)

    @property
    def identification_key(self) -> Hashable | None:
        if type(self) is not JSBSimPlant:
            return None
        return ("jsbsim", self.aircraft, self.va_lim, self.bank_lim, self.design, self.rate_hz,
                self.min_airspeed, self.max_bank, self.max_pitch, self.design_airspeed,
                self.design_altitude)

    def check_reference(self, trajectory: Any) -> None:
        """Refuse a reference whose steepest climb or sink the aircraft cannot hold
        (:func:`~flatmpc.sim.jsbsim.envelope.check_vertical`, at the reference's mean
        airspeed and altitude)."""
        if not self.check or trajectory.is_level:
            return
        t = np.linspace(trajectory.t0, trajectory.t0 + trajectory.duration, 400)
        hd = trajectory.climb_rate(t)
        speed = float(np.mean(trajectory.speed(t)))
        altitude = float(np.mean(trajectory.altitude_at(t)))
        check_vertical(self.aircraft, speed, altitude, max(float(hd.max()), 0.0),
                       max(float(-hd.min()), 0.0))

    # ------------------------------------------------------------------ extras
    @property
    def fdm(self) -> Any:
        """The JSBSim ``FGFDMExec`` of the current flight (for reading any property)."""
        return self._fdm

    @property
    def delta(self) -> np.ndarray:
        """Commands of the last step ``(δe, δa, δr, δt)`` (normalised)."""
        f = self._fdm
        return np.array([f["fcs/elevator-cmd-norm"], f["fcs/aileron-cmd-norm"],
                         f["fcs/rudder-cmd-norm"], f["fcs/throttle-cmd-norm[0]"]])

    def _apply_atmosphere(self) -> None:
        fdm = self._fdm
        fdm["atmosphere/wind-north-fps"] = float(self.wind.dx) / FT
        fdm["atmosphere/wind-east-fps"] = float(self.wind.dy) / FT
        w20_kt, severity = TURBULENCE[self.gusts]
        fdm["atmosphere/turb-type"] = 3 if severity else 0
        fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = w20_kt * KT / FT
        fdm["atmosphere/turbulence/milspec/severity"] = severity

    def _read(self) -> None:
        n, e, h, phi, theta, psi_body, p, q, r, vt, agl, vn, ve = \
            (nd.get_double_value() for nd in self._nodes)
        # the model's heading is the air velocity's (over the steady wind), not the nose's:
        # they differ by the sideslip, which a roll's adverse yaw swings the wrong way
        vn_a, ve_a = vn * FT - self.wind.dx, ve * FT - self.wind.dy
        psi = math.atan2(ve_a, vn_a) if vn_a * vn_a + ve_a * ve_a > 1.0 else psi_body
        d = psi - self._psi_wrapped
        d = (d + math.pi) % (2.0 * math.pi) - math.pi
        self._psi += d
        self._psi_wrapped = psi
        self._pos = (self._x0[0] + n * FT, self._x0[1] + e * FT)
        self._state = (0.0, 0.0, -h, 0.0, 0.0, 0.0, phi, theta, psi_body, p, q, r)
        self._va = vt * FT
        self._agl = agl * FT

    def _envelope(self) -> str:
        s = self._state
        if not all(math.isfinite(v) for v in s) or not math.isfinite(self._va):
            return "diverged: non-finite state"
        reason = attitude_envelope(self._va, s[6], s[7], self.min_airspeed, self.max_bank,
                                   self.max_pitch)
        if reason:
            return reason
        if self._agl <= 0.0:
            return f"ground impact: altitude {-s[2]:.1f} m"
        return ""
