"""Sensor faults of a simulated vehicle.

:class:`SensorFaults` wraps a :class:`~flatmpc.sim.plant.Plant` and corrupts what its
:meth:`~flatmpc.sim.plant.Plant.output` returns (Gaussian noise, a delay of whole control
steps, NaN entries, out-of-range outliers), seeded for repeatable runs. The controller's
side of the same faults is :class:`~flatmpc.control.guard.MeasurementGuard`; both compose
with :func:`flatmpc.sim.loop.simulate`::

    plant = SensorFaults(UAV3DOFPlant(), nan_rate=0.05, delay_steps=3, seed=1)
    res = simulate(traj, MeasurementGuard(ctrl, limits), plant, Te)
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Hashable
from typing import Any

import numpy as np

from flatmpc.errors import ScenarioError
from flatmpc.sim.plant import OUTPUT_NAMES, Plant
from flatmpc.settings.wind import Wind

__all__ = ["OUTLIER_AIRSPEED", "OUTLIER_JUMP_M", "SensorFaults"]

#: Position jump of an injected outlier [m].
OUTLIER_JUMP_M = 10_000.0
#: Airspeed of an injected outlier [m/s].
OUTLIER_AIRSPEED = 500.0

_N_Y = len(OUTPUT_NAMES)


def _rate(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v <= 1.0:
        raise ScenarioError(f"{name}: expected a probability in [0, 1], got {v!r}")
    return float(v)


class SensorFaults(Plant):
    """A plant whose measurements are noisy, late, sometimes NaN or wildly wrong.

    The initial fix (the measurement before the first :meth:`step`) is clean; afterwards
    each call to :meth:`output` returns the true output of ``delay_steps`` control steps
    ago, plus noise, with probability ``nan_rate`` one entry set to NaN and with
    probability ``outlier_rate`` an outlier (a position jump of
    :data:`OUTLIER_JUMP_M` or an airspeed of :data:`OUTLIER_AIRSPEED`).

    Parameters
    ----------
    plant : Plant
        The true vehicle (stepped unchanged).
    noise_std : array_like (6,), optional
        Standard deviation of ``(x, y, Ψ, h, v_a, Φ)`` noise (m, rad, m/s); default none.
    delay_steps : int
        Measurement delay in control steps, >= 0.
    nan_rate, outlier_rate : float
        Probability per measurement, in ``[0, 1]``.
    seed : int
        Seed of :func:`numpy.random.default_rng`.

    Attributes
    ----------
    injected : dict of str → int
        Faults injected so far (``"nan"``, ``"outlier"``).
    """

    def __init__(self, plant: Plant, *, noise_std: Any = None, delay_steps: int = 0,
                 nan_rate: float = 0.0, outlier_rate: float = 0.0, seed: int = 0) -> None:
        if not isinstance(plant, Plant):
            raise ScenarioError(f"plant: expected a Plant, got {type(plant).__name__}")
        if noise_std is None:
            sd = np.zeros(_N_Y)
        else:
            sd = np.asarray(noise_std, float)
            if sd.shape != (_N_Y,) or not np.all(np.isfinite(sd)) or np.any(sd < 0):
                raise ScenarioError(f"noise_std: expected {_N_Y} finite values >= 0 "
                                    f"(x, y, psi, h, v_a, phi), got {noise_std!r}")
        if isinstance(delay_steps, bool) or not isinstance(delay_steps, (int, np.integer)) or delay_steps < 0:
            raise ScenarioError(f"delay_steps: expected an integer >= 0, got {delay_steps!r}")
        self.plant = plant
        self.noise_std = sd
        self.delay_steps = int(delay_steps)
        self.nan_rate = _rate("nan_rate", nan_rate)
        self.outlier_rate = _rate("outlier_rate", outlier_rate)
        self.seed = seed
        self.name = f"{getattr(plant, 'name', type(plant).__name__)}+faults"
        self.injected: dict[str, int] = {"nan": 0, "outlier": 0}
        self._rng = np.random.default_rng(seed)
        self._fifo: deque[np.ndarray] = deque(maxlen=self.delay_steps + 1)
        self._steps = 0

    @property  # type: ignore[override]
    def t(self) -> float:
        """Simulated time of the wrapped plant [s]."""
        return self.plant.t

    @property  # type: ignore[override]
    def status(self) -> str:
        """Envelope status of the wrapped plant."""
        return self.plant.status

    def reset(self, position: np.ndarray, heading: float, airspeed: float) -> None:
        self.plant.reset(position, heading, airspeed)
        self._rng = np.random.default_rng(self.seed)
        self._fifo.clear()
        self._fifo.append(np.asarray(self.plant.output(), float).copy())
        self._steps = 0
        self.injected = {"nan": 0, "outlier": 0}

    def step(self, u_cmd: np.ndarray, dt: float) -> None:
        self.plant.step(u_cmd, dt)
        self._fifo.append(np.asarray(self.plant.output(), float).copy())
        self._steps += 1

    def set_wind(self, wind: Wind) -> None:
        self.plant.set_wind(wind)

    @property
    def wind(self) -> Wind | None:   # type: ignore[override]
        return self.plant.wind

    def check_reference(self, trajectory: Any) -> None:
        self.plant.check_reference(trajectory)

    def command_altitude(self, altitude: float, climb_rate: float = 0.0) -> None:
        # the vehicle, not the sensors, follows the vertical reference
        self.plant.command_altitude(altitude, climb_rate)

    def calm_copy(self) -> Plant:
        """The wrapped vehicle's calm copy, with exact sensors."""
        return self.plant.calm_copy()

    @property
    def identification_key(self) -> Hashable | None:
        return self.plant.identification_key

    def output(self) -> np.ndarray:
        y = self._fifo[0].copy()        # the oldest kept: delay_steps steps old once full
        if self._steps == 0:
            return y
        rng = self._rng
        y += self.noise_std * rng.standard_normal(_N_Y)
        if rng.random() < self.nan_rate:
            y[rng.integers(_N_Y)] = np.nan
            self.injected["nan"] += 1
        if rng.random() < self.outlier_rate:
            if rng.random() < 0.5:
                a = rng.uniform(0.0, 2 * math.pi)
                y[0] += OUTLIER_JUMP_M * math.cos(a)
                y[1] += OUTLIER_JUMP_M * math.sin(a)
            else:
                y[4] = OUTLIER_AIRSPEED
            self.injected["outlier"] += 1
        return y
