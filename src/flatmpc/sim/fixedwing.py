"""The 6-DOF fixed-wing plant: Aerosonde model + autopilot + steady wind + Dryden gusts.

The MPC's pseudo-controls ``(v_a, Φ)`` become the autopilot's airspeed and bank
commands; the altitude command is the altitude given at :meth:`FixedWingPlant.reset`
until :meth:`FixedWingPlant.command_altitude` sets ``h_ref`` and ``ḣ_ref`` (a reference
that changes altitude; the simulator sets them at the controller's virtual time).
Each call to :meth:`FixedWingPlant.step` holds the (saturated) command over ``dt`` and
runs ``ceil(dt / inner_dt)`` inner samples of: gust sample, autopilot, one RK4 step of the
12-state model with the actuators held. Everything per step is plain float arithmetic,
so a step of 0.01 s costs on the order of 0.1 ms.
"""

from __future__ import annotations

import math
from collections.abc import Hashable

import numpy as np

from flatmpc.sim.autopilot import Autopilot, AutopilotDesign, AutopilotGains, climb_feedforward
from flatmpc.errors import ScenarioError
from flatmpc.models.fixedwing import AEROSONDE, FixedWingParams, TrimResult, _core, trim
from flatmpc.sim.plant import (Plant, attitude_envelope, command_limits, reset_arguments,
                               saturated_command)
from flatmpc.sim.turbulence import PRESETS, DrydenTurbulence, altitude_band_for
from flatmpc.settings.wind import Wind
from flatmpc.validate import number

__all__ = ["FixedWingPlant"]


class FixedWingPlant(Plant):
    """12-state Beard & McLain fixed-wing (Aerosonde by default) under its autopilot.

    Parameters
    ----------
    wind : Wind
        Steady horizontal wind (``dx`` north, ``dy`` east [m/s]).
    gusts : {"none", "light", "moderate"}
        Dryden turbulence preset; the altitude band follows the altitude at reset.
    seed : int
        Seed of the gust generator (the same seed gives the same gusts at every reset).
    params : FixedWingParams
        Airframe.
    inner_dt : float
        Largest inner step [s] of the autopilot and the RK4 integrator (0.005 s: 2 inner
        steps per 0.01 s control period; see :class:`~flatmpc.sim.autopilot.AutopilotDesign`).
    airspeed : (float, float)
        Saturation of the airspeed command [m/s].
    bank : float
        Saturation of the bank command [rad] (±).
    design : AutopilotDesign
        Autopilot design choices; gains are computed from the trim at each reset.
    min_airspeed : float
        Envelope: the run stops below this airspeed [m/s].
    max_bank, max_pitch : float
        Envelope: the run stops beyond these attitude angles [rad].

    Attributes
    ----------
    t : float
        Time since reset [s].
    status : str
        ``"ok"`` or the reason the vehicle left its envelope (integration stops then).
    trim_result : TrimResult
        Trim at the reset airspeed (initial condition and autopilot feed-forward).
    gains : AutopilotGains
        Autopilot gains designed at that trim.
    altitude_command : float
        Altitude held by the autopilot [m] (the reset altitude).
    """

    name = "6dof"

    def __init__(self, wind: Wind = Wind(), gusts: str = "none", seed: int = 0,
                 params: FixedWingParams = AEROSONDE, inner_dt: float = 0.005,
                 airspeed: tuple[float, float] = (15.0, 35.0), bank: float = math.radians(45.0),
                 design: AutopilotDesign = AutopilotDesign(), min_airspeed: float = 10.0,
                 max_bank: float = math.radians(80.0),
                 max_pitch: float = math.radians(80.0)) -> None:
        if not isinstance(wind, Wind):
            raise ScenarioError(f"wind: expected a Wind, got {type(wind).__name__}")
        if gusts not in PRESETS:
            raise ScenarioError(f"gusts: expected one of {PRESETS}, got {gusts!r}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise ScenarioError(f"seed: expected an integer, got {seed!r}")
        if not isinstance(params, FixedWingParams):
            raise ScenarioError(f"params: expected a FixedWingParams, got {type(params).__name__}")
        if not isinstance(design, AutopilotDesign):
            raise ScenarioError(f"design: expected an AutopilotDesign, got {type(design).__name__}")
        inner_dt = number("inner_dt", inner_dt)
        if not 0.0 < inner_dt <= 0.02:
            raise ScenarioError(f"inner_dt: expected a value in (0, 0.02] s, got {inner_dt}")
        lo, hi, bank = command_limits(airspeed, bank)
        self.wind = wind
        self.gusts = gusts
        self.seed = int(seed)
        self.params = params
        self.design = design
        self.inner_dt = inner_dt
        self.va_lim = (lo, hi)
        self.bank_lim = bank
        self.min_airspeed = number("min_airspeed", min_airspeed)
        self.max_bank = number("max_bank", max_bank)
        self.max_pitch = number("max_pitch", max_pitch)
        self._core = _core(params)
        self._wind = (float(wind.dx), float(wind.dy), 0.0)
        self._trims: dict[float, tuple[TrimResult, AutopilotGains]] = {}
        self._x: list[float] = [0.0] * 12
        self._gust = (0.0, 0.0, 0.0)
        self._delta = (0.0, 0.0, 0.0, 0.0)
        self._va = 0.0
        self.u = np.zeros(2)
        self.altitude_command = 0.0
        self.climb_command = 0.0
        self.t = 0.0
        self.status = "not reset"

    # ------------------------------------------------------------------ Plant interface
    def reset(self, position: np.ndarray, heading: float, airspeed: float) -> None:
        """Straight-and-level, wings-level trim at ``position (x, y, h)``, heading, airspeed.

        The body velocity is the trim air-relative velocity plus the steady wind and the
        first gust sample, so the air data start exactly at trim.

        Raises
        ------
        ScenarioError
            If the position is not 3 finite numbers with ``h > 0``, the heading is not
            finite, or the airframe has no trim at ``airspeed``.
        """
        pos, heading, airspeed = reset_arguments(position, heading, airspeed, "the 6-DOF plant")
        key = round(airspeed, 9)
        if key not in self._trims:
            tr = trim(airspeed, self.params)
            self._trims[key] = (tr, AutopilotGains.from_trim(self.params, tr, self.design))
        self.trim_result, self.gains = self._trims[key]
        self.autopilot = Autopilot(self.gains, self.trim_result, self.inner_dt)
        self.turbulence = DrydenTurbulence(self.gusts, altitude_band_for(float(pos[2])),
                                           airspeed, self.inner_dt, self.seed)
        self._gust = self.turbulence.step_floats()
        x = self.trim_result.state(float(pos[0]), float(pos[1]), float(pos[2]), heading).tolist()
        ur, vr, wr, *_ = self._core.air(x, *self._wind, *self._gust)
        # air(x) = (u, v, w) - wind_body - gust, so adding back the difference gives
        # the ground-relative velocity whose air-relative part is the trim velocity
        x[3] += x[3] - ur
        x[4] += x[4] - vr
        x[5] += x[5] - wr
        self._x = x
        self._va = self._airspeed(x)
        self._delta = tuple(self.trim_result.delta.tolist())
        self.altitude_command = float(pos[2])
        self.climb_command = 0.0
        self.u = np.array([airspeed, 0.0])
        self.t = 0.0
        self.status = "ok"

    def command_altitude(self, altitude: float, climb_rate: float = 0.0) -> None:
        """Altitude reference for the autopilot: ``h_ref`` [m] at the start of the next
        period and its rate ``ḣ_ref`` [m/s]. Inside the period the altitude command moves at
        ``ḣ_ref``, the pitch command gets the flight-path angle ``asin(ḣ_ref / V_a)`` as
        feed-forward, and the airspeed command becomes ``sqrt(v_a² + ḣ_ref²)`` so that the
        horizontal airspeed is the commanded ``v_a`` of the planar model."""
        self.altitude_command = number("altitude", altitude)
        self.climb_command = number("climb_rate", climb_rate)

    def step(self, u_cmd: np.ndarray, dt: float) -> None:
        """Advance ``dt`` [s] holding the saturated command ``(v_a, Φ)``.

        Does nothing once :attr:`status` is not ``"ok"``.

        Raises
        ------
        ScenarioError
            If ``dt`` is not a positive finite number or the plant was never reset.
        """
        if self.status == "not reset":
            raise ScenarioError("FixedWingPlant.step: call reset(position, heading, airspeed) "
                                "first")
        dt = number("dt", dt)
        if dt <= 0.0:
            raise ScenarioError(f"dt: expected a value > 0 s, got {dt}")
        if self.status != "ok":
            return
        cmd = saturated_command(u_cmd, self.va_lim, self.bank_lim)
        if cmd is None:
            self.status = f"invalid command: u_cmd = ({float(u_cmd[0])}, {float(u_cmd[1])})"
            return
        va_c, phi_c = cmd
        self.u = np.array([va_c, phi_c])
        n = max(1, math.ceil(dt / self.inner_dt - 1e-9))
        h = dt / n
        ap = self.autopilot
        turb = self.turbulence
        if abs(h - ap.dt) > 1e-12:
            ap.set_dt(h)
            turb.set_dt(h)
        rhs = self._core.rhs
        wn, we, wd = self._wind
        h_c = self.altitude_command
        hd_c = self.climb_command
        va_c, gamma_c = climb_feedforward(va_c, hd_c)
        hh, h6 = 0.5 * h, h / 6.0
        x = self._x
        ug, vg, wg = self._gust
        va = self._va
        delta = self._delta
        for _ in range(n):
            delta = ap.step(va_c, phi_c, h_c, x, va, gamma_c)
            h_c += hd_c * h
            de, da, dr, dth = delta
            k1 = rhs(x, de, da, dr, dth, wn, we, wd, ug, vg, wg)
            k2 = rhs([a + hh * b for a, b in zip(x, k1)], de, da, dr, dth, wn, we, wd, ug, vg, wg)
            k3 = rhs([a + hh * b for a, b in zip(x, k2)], de, da, dr, dth, wn, we, wd, ug, vg, wg)
            k4 = rhs([a + h * b for a, b in zip(x, k3)], de, da, dr, dth, wn, we, wd, ug, vg, wg)
            x = [a + h6 * (b1 + 2.0 * (b2 + b3) + b4)
                 for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
            ug, vg, wg = turb.step_floats()
            self.t += h
            va = self._airspeed(x, ug, vg, wg)
            reason = self._envelope(x, va)
            if reason:
                self.status = reason
                break
        self._x = x
        self._gust = (ug, vg, wg)
        self._va = va
        self._delta = delta

    def output(self) -> np.ndarray:
        """Measurement ``(x north, y east, ψ unwrapped, h, v_a air-relative, φ)``, shape (6,)."""
        x = self._x
        return np.array([x[0], x[1], x[8], -x[2], self._va, x[6]])

    def set_wind(self, wind: Wind) -> None:
        if not isinstance(wind, Wind):
            raise ScenarioError(f"wind: expected a Wind, got {type(wind).__name__}")
        self.wind = wind
        self._wind = (float(wind.dx), float(wind.dy), 0.0)

    def calm_copy(self) -> Plant:
        """The same airframe and autopilot in calm air (no wind, no gusts)."""
        if type(self) is not FixedWingPlant:   # a subclass may fly otherwise: copy it
            plant = super().calm_copy()
            plant.gusts = "none"               # type: ignore[attr-defined]
            return plant
        return FixedWingPlant(Wind(), "none", self.seed, self.params, self.inner_dt, self.va_lim,
                              self.bank_lim, self.design, self.min_airspeed, self.max_bank,
                              self.max_pitch)

    @property
    def identification_key(self) -> Hashable | None:
        if type(self) is not FixedWingPlant:
            return None
        return ("6dof", self.params, self.design, self.inner_dt, self.va_lim, self.bank_lim,
                self.min_airspeed, self.max_bank, self.max_pitch)

    # ------------------------------------------------------------------ extras
    @property
    def state(self) -> np.ndarray:
        """The 12-state vector ``(pn, pe, pd, u, v, w, φ, θ, ψ, p, q, r)``, shape (12,)."""
        return np.array(self._x)

    @property
    def delta(self) -> np.ndarray:
        """Actuators of the last inner step ``(δe, δa, δr, δt)``, shape (4,)."""
        return np.array(self._delta)

    @property
    def gust(self) -> np.ndarray:
        """Current gust in body axes [m/s], shape (3,)."""
        return np.array(self._gust)

    def _airspeed(self, x: list[float], ug: float | None = None, vg: float = 0.0,
                  wg: float = 0.0) -> float:
        if ug is None:
            ug, vg, wg = self._gust
        ur, vr, wr, *_ = self._core.air(x, *self._wind, ug, vg, wg)
        return math.sqrt(ur * ur + vr * vr + wr * wr)

    def _envelope(self, x: list[float], va: float) -> str:
        if not math.isfinite(sum(x) + va):
            return "diverged: non-finite state"
        reason = attitude_envelope(va, x[6], x[7], self.min_airspeed, self.max_bank,
                                   self.max_pitch)
        if reason:
            return reason
        if x[2] > 0.0:
            return f"ground impact: altitude {-x[2]:.1f} m"
        return ""
