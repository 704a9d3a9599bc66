"""The plant contract, and the 3-DOF plant (8.35).

A plant is a simulated vehicle under its own inner loops. It takes the MPC's
pseudo-controls ``u_cmd = (v_a, Φ)`` (airspeed [m/s] and bank [rad] commands), holds them
over one control period (zero-order hold) and integrates its own dynamics at a finer
step. :meth:`Plant.output` returns the measurement the controller sees::

    (x [m north], y [m east], Ψ [rad, unwrapped], h [m altitude], v_a [m/s], Φ [rad])

The contract, in full (every flight of :func:`flatmpc.sim.loop.simulate`, every
identification flight of :func:`flatmpc.control.identify.identify` uses only this):

* :meth:`Plant.reset`, :meth:`Plant.step`, :meth:`Plant.output` and
  :meth:`Plant.set_wind` must be implemented;
* :attr:`Plant.status` is ``"ok"`` while the vehicle is in its envelope, else a reason
  (the loop stops the flight then); :attr:`Plant.t` is the time since the reset;
* the heading in :meth:`Plant.output` is *unwrapped* (continuous, not wrapped to ±π);
* :meth:`Plant.command_altitude` receives the vertical reference every step of a 3-D
  mission (the default stores it in ``altitude_ref``);
* :meth:`Plant.check_reference` may refuse a reference before the flight (default:
  accept);
* :meth:`Plant.calm_copy` gives the vehicle in calm air for identification (default: a
  deep copy with :meth:`Plant.set_wind` of no wind; override it where the plant cannot be
  deep-copied or has turbulence of its own), :attr:`Plant.identification_key` lets
  identification results be cached (default ``None``: not cached), and :attr:`Plant.wind`
  is the steady wind if the plant knows it (used to start a flight crabbed into it).
"""

from __future__ import annotations

import copy
import math
from abc import ABC, abstractmethod
from collections.abc import Hashable
from typing import Any

import numpy as np

from flatmpc.errors import ScenarioError
from flatmpc.models.uav3dof import UAV3DOF
from flatmpc.settings.wind import Wind

__all__ = ["Plant", "UAV3DOFPlant", "OUTPUT_NAMES", "ALTITUDE_TIME_CONSTANT", "attitude_envelope",
           "command_limits", "reset_arguments", "saturated_command"]

#: Time constant of the 3-DOF plant's altitude following [s].
ALTITUDE_TIME_CONSTANT = 1.0

#: Names of the entries of :meth:`Plant.output`.
OUTPUT_NAMES = ("x", "y", "psi", "h", "v_a", "phi")


def command_limits(airspeed: object, bank: object) -> tuple[float, float, float]:
    """``(min, max, bank)`` of a plant's command saturation, checked: ``0 < min < max``
    [m/s] and ``0 < bank < π/2`` [rad].

    Raises
    ------
    ScenarioError
        Naming ``airspeed`` or ``bank`` and the value.
    """
    from flatmpc.validate import number

    try:
        lo, hi = (number(f"airspeed[{i}]", v) for i, v in enumerate(airspeed))  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ScenarioError):
            raise
        raise ScenarioError(f"airspeed: expected (min, max) in m/s, got {airspeed!r}") from None
    if not 0.0 < lo < hi:
        raise ScenarioError(f"airspeed: expected 0 < min < max m/s, got {airspeed!r}")
    b = number("bank", bank)
    if not 0.0 < b < 0.5 * math.pi:
        raise ScenarioError(f"bank: expected a value in (0, pi/2) rad, got {b}")
    return lo, hi, b


def reset_arguments(position: object, heading: object, airspeed: object,
                    plant: str) -> tuple[np.ndarray, float, float]:
    """The arguments of an airborne plant's :meth:`Plant.reset`, checked: ``position``
    three finite numbers with an altitude > 0 m, ``heading`` and ``airspeed`` finite.

    Raises
    ------
    ScenarioError
        Naming the argument and the value, and ``plant`` (e.g. "the 6-DOF plant").
    """
    from flatmpc.validate import number

    pos = np.asarray(position, dtype=float)
    if pos.shape != (3,) or not np.all(np.isfinite(pos)):
        raise ScenarioError(f"position: expected finite (north, east, altitude) in m for "
                            f"{plant}, got {position!r}")
    if pos[2] <= 0.0:
        raise ScenarioError(f"position: altitude must be > 0 m for {plant}, got {pos[2]}")
    return pos, number("heading", heading), number("airspeed", airspeed)


def attitude_envelope(airspeed: float, phi: float, theta: float, min_airspeed: float,
                      max_bank: float, max_pitch: float) -> str:
    """Why an airborne vehicle is out of its envelope (stall, bank, pitch), or ``""``."""
    if airspeed < min_airspeed:
        return f"stall: airspeed {airspeed:.1f} m/s below {min_airspeed:.1f} m/s"
    if abs(phi) > max_bank:
        return (f"bank out of envelope: phi {math.degrees(phi):.0f} deg beyond "
                f"±{math.degrees(max_bank):.0f} deg")
    if abs(theta) > max_pitch:
        return (f"pitch out of envelope: theta {math.degrees(theta):.0f} deg beyond "
                f"±{math.degrees(max_pitch):.0f} deg")
    return ""


def saturated_command(u_cmd: np.ndarray, va_lim: tuple[float, float],
                      bank_lim: float) -> tuple[float, float] | None:
    """The command ``(v_a, Φ)`` saturated to ``va_lim`` and ``±bank_lim``, or ``None``
    where it is not finite (the plant then stops with an ``invalid command`` status)."""
    va_c, phi_c = float(u_cmd[0]), float(u_cmd[1])
    if not (math.isfinite(va_c) and math.isfinite(phi_c)):
        return None
    lo, hi = va_lim
    va_c = lo if va_c < lo else hi if va_c > hi else va_c
    phi_c = -bank_lim if phi_c < -bank_lim else bank_lim if phi_c > bank_lim else phi_c
    return va_c, phi_c


class Plant(ABC):
    """A simulated vehicle driven by ``(v_a, Φ)`` commands.

    Attributes
    ----------
    t : float
        Simulated time [s] since :meth:`reset`.
    status : str
        ``"ok"`` while the vehicle is inside its envelope, otherwise a short reason
        (e.g. ``"stall: airspeed 9.1 m/s"``); a simulator stops the run then.
    """

    name: str = "plant"
    t: float = 0.0
    status: str = "ok"
    #: The steady wind the plant flies in, ``None`` where it does not say.
    wind: Wind | None = None

    @abstractmethod
    def reset(self, position: np.ndarray, heading: float, airspeed: float) -> None:
        """Place the vehicle at ``position (x, y, h)`` with a heading and airspeed, wings level."""

    @abstractmethod
    def step(self, u_cmd: np.ndarray, dt: float) -> None:
        """Advance by ``dt`` seconds holding the command ``(v_a, Φ)``."""

    @abstractmethod
    def output(self) -> np.ndarray:
        """Measurement ``(x, y, Ψ, h, v_a, Φ)`` of shape (6,)."""

    @abstractmethod
    def set_wind(self, wind: Wind) -> None:
        """Change the steady wind from the next step on (and for later resets): the vehicle
        keeps its state, so it meets the change as a step gust."""

    def command_altitude(self, altitude: float, climb_rate: float = 0.0) -> None:
        """Set the vertical reference: altitude ``h_ref`` [m] and its rate [m/s], held
        until the next call. A plant starts holding its reset altitude; a simulator calls
        this every step for a reference that changes altitude (``h_ref(τ)``, ``ḣ_ref(τ)``
        at the controller's virtual time)."""
        self.altitude_ref = (float(altitude), float(climb_rate))

    def calm_copy(self) -> Plant:
        """The same vehicle in calm air, for identification flights: no steady wind, no
        turbulence, exact measurements. The default is a deep copy given no wind by
        :meth:`set_wind`; a plant with turbulence or sensor models of its own, or one
        that cannot be deep-copied, overrides it."""
        plant = copy.deepcopy(self)
        plant.set_wind(Wind())
        return plant

    def check_reference(self, trajectory: Any) -> None:
        """Refuse, before the flight, a reference this vehicle cannot fly (raise a
        :class:`~flatmpc.errors.ScenarioError` saying why). The default accepts every
        reference; a model with an envelope of its own (e.g. a JSBSim aircraft's climb)
        checks it here."""

    @property
    def identification_key(self) -> Hashable | None:
        """A hashable description of the vehicle's dynamics: two plants with equal keys
        have the same turn gain, response delay and gust lag, so identification results
        are cached by it. ``None`` (the default): identified on every call."""
        return None


class UAV3DOFPlant(Plant):
    """The coordinated-turn model (8.35) with steady wind, RK4 at ``substeps`` per period.

    Inputs are saturated at the plant to ``airspeed`` and ``±bank``. The altitude is
    carried kinematically: it holds the reset altitude until :meth:`command_altitude`
    gives a reference, then ``ḣ = ḣ_ref + (h_ref − h) / T_h`` with ``T_h`` =
    :data:`ALTITUDE_TIME_CONSTANT` (1 s; integrated exactly over each period).

    Parameters
    ----------
    wind : Wind
        Steady wind.
    airspeed : (float, float)
        Saturation of the airspeed input [m/s].
    bank : float
        Saturation of the bank input [rad].
    substeps : int
        RK4 steps per call to :meth:`step`.
    """

    name = "3dof"

    def __init__(self, wind: Wind = Wind(), airspeed: tuple[float, float] = (1.0, 1e3),
                 bank: float = 1.5, substeps: int = 4) -> None:
        if substeps < 1:
            raise ScenarioError(f"substeps: expected an integer >= 1, got {substeps!r}")
        self.model = UAV3DOF()
        self.wind = wind
        self._d = wind.vector
        self.va_lim = (float(airspeed[0]), float(airspeed[1]))
        self.bank_lim = float(bank)
        self.substeps = int(substeps)
        self.x = np.zeros(3)
        self.h = 0.0
        self.altitude_ref = (0.0, 0.0)
        self.u = np.zeros(2)

    def reset(self, position: np.ndarray, heading: float, airspeed: float) -> None:
        self.x = np.array([position[0], position[1], heading], float)
        self.h = float(position[2]) if len(position) > 2 else 0.0
        self.altitude_ref = (self.h, 0.0)
        self.u = np.array([airspeed, 0.0])
        self.t = 0.0
        self.status = "ok"

    def step(self, u_cmd: np.ndarray, dt: float) -> None:
        u = np.array([np.clip(u_cmd[0], *self.va_lim),
                      np.clip(u_cmd[1], -self.bank_lim, self.bank_lim)])
        self.u = u
        h = dt / self.substeps
        f = self.model.dynamics
        x = self.x
        d = self._d
        for _ in range(self.substeps):
            k1 = f(x, u, d)
            k2 = f(x + 0.5 * h * k1, u, d)
            k3 = f(x + 0.5 * h * k2, u, d)
            k4 = f(x + h * k3, u, d)
            x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        self.x = x
        h_ref, hd_ref = self.altitude_ref
        if hd_ref != 0.0 or h_ref != self.h:
            # dh/dt = hd + (h_ref + hd s - h) / T over the period (h_ref at its start), exact
            a = np.exp(-dt / ALTITUDE_TIME_CONSTANT)
            self.h = h_ref + hd_ref * dt + (self.h - h_ref) * a
        self.t += dt
        if not np.all(np.isfinite(x)):
            self.status = "diverged: non-finite state"

    def output(self) -> np.ndarray:
        return np.array([self.x[0], self.x[1], self.x[2], self.h, self.u[0], self.u[1]])

    def set_wind(self, wind: Wind) -> None:
        if not isinstance(wind, Wind):
            raise ScenarioError(f"wind: expected a Wind, got {type(wind).__name__}")
        self.wind = wind
        self._d = wind.vector

    def calm_copy(self) -> Plant:
        if type(self) is not UAV3DOFPlant:     # a subclass may fly otherwise: copy it
            return super().calm_copy()
        return UAV3DOFPlant(Wind(), self.va_lim, self.bank_lim, self.substeps)

    @property
    def identification_key(self) -> Hashable | None:
        if type(self) is not UAV3DOFPlant:
            return None
        return ("3dof", self.va_lim, self.bank_lim, self.substeps)
