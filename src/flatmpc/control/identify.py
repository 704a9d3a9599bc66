"""Identification: what the MPC needs to know of the vehicle it flies, measured on it.

The prediction model is the coordinated turn (8.35); a real airframe under its autopilot
differs from it in three ways the controller compensates, each measured here by a short
flight of the plant in calm air:

* its turn-rate gain ``k`` (:func:`identify_turn_gain`, two steady turns), mapped away by
  :class:`~flatmpc.control.mpc.turn_gain.TurnGain`;
* the delay of its turn behind the bank command (:func:`identify_response_delay`, bank
  reversals at the rate limit);
* the lag of its drift behind a side gust (:func:`identify_gust_lag`, a side-wind step).

The QP plans from the state the sum of the last two ahead. :func:`identify` resolves the
settings a scenario leaves to identification (``controller.turn_gain``,
``response_delay_s`` and ``gust_lag_s`` = ``"identify"``, and ``gust_filter_s =
"auto"``, designed from the sensors' noise by :func:`design_gust_time_constant`) on the
plant it is given; :func:`flatmpc.control.modes.make_controller` calls it, so a controller
built from Python and one the command line flies are the same controller on the same
plant.

Identification flies :meth:`~flatmpc.sim.plant.Plant.calm_copy` of the plant (its own
state is never touched). Results are cached per process by the plant's
:attr:`~flatmpc.sim.plant.Plant.identification_key` (a plant whose key is ``None`` is
identified every time).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Hashable
from typing import TYPE_CHECKING, Any

import numpy as np

from flatmpc.errors import ScenarioError
from flatmpc.planning.trajectory import Trajectory
from flatmpc.settings import Scenario, Wind

if TYPE_CHECKING:                      # the plant contract lives with the simulation
    from flatmpc.sim.plant import Plant

__all__ = ["design_gust_time_constant", "identify", "identify_gust_lag",
           "identify_response_delay", "identify_turn_gain", "needs_identification"]

#: The identified value of each (plant key, limits, Te, airspeed, quantity) in this process.
_CACHE: dict[tuple[Any, ...], float] = {}


def needs_identification(scenario: Scenario) -> bool:
    """Whether ``scenario.controller`` leaves a setting to :func:`identify`."""
    cs = scenario.controller
    return (cs.turn_gain == "identify" or cs.response_delay_s == "identify"
            or cs.gust_lag_s == "identify" or cs.gust_filter_s == "auto")


def design_gust_time_constant(scenario: Scenario, trajectory: Trajectory, airspeed: float) -> float:
    """``controller.gust_filter_s = "auto"`` of a scenario: the Kalman time constant
    (:func:`~flatmpc.control.wind_estimator.kalman_gust_time_constant`) for its horizontal
    position noise (``simulation.noise_std``, the larger of north and east; 0 without)
    and Dryden *light* turbulence in the reference's altitude band, flown at
    ``airspeed``. Light, not the envelope's moderate, because the controller holds the
    gust over its horizon and so wants a smoother estimate than the best one."""
    from flatmpc.control.wind_estimator import kalman_gust_time_constant
    from flatmpc.sim.turbulence import DRYDEN_TABLE, altitude_band_for

    noise = scenario.simulation.noise_std
    sp = 0.0 if noise is None else float(max(noise[0], noise[1]))
    cond = DRYDEN_TABLE[(altitude_band_for(trajectory.altitude), "light")]
    return kalman_gust_time_constant(sp, scenario.controller.Te, cond.sigma_v, cond.L_v, airspeed)


def identify(scenario: Scenario, trajectory: Trajectory, plant: Plant | None = None) -> Scenario:
    """``scenario`` with the settings it leaves to identification resolved on ``plant``.

    Parameters
    ----------
    scenario : Scenario
        Its controller settings say what to identify; its limits and control period set
        the experiments; ``simulation.delay_steps`` is the sensors' delay, added to the
        identified response delay (the lead then predicts the state from the old
        measurement to the time the vehicle answers the command).
    trajectory : Trajectory
        The reference: the experiments fly at its initial airspeed (within the limits).
    plant : Plant, optional
        The vehicle. Its :meth:`~flatmpc.sim.plant.Plant.calm_copy` is flown, one copy
        for every experiment of the call. Default: the scenario's own plant
        (:func:`flatmpc.sim.runner.make_plant`, ``simulation.plant``).

    Returns
    -------
    Scenario
        A copy whose ``controller`` has ``turn_gain`` (to three decimals),
        ``response_delay_s`` and ``gust_lag_s`` identified where they were
        ``"identify"``, and ``gust_filter_s`` designed where it was ``"auto"``; the
        scenario itself where nothing is left to identify.

    Raises
    ------
    ScenarioError
        If an experiment cannot identify its quantity (the message names the setting).
    """
    if not needs_identification(scenario):
        return scenario
    if plant is None:
        from flatmpc.sim.runner import make_plant

        plant = make_plant(scenario)
    cs, sim, lim = scenario.controller, scenario.simulation, scenario.limits
    va = float(np.clip(trajectory.input(np.array([trajectory.t0]))[0, 0],
                       lim.airspeed_min, lim.airspeed_max))
    pkey: Hashable | None = plant.identification_key
    calm: list[Plant] = []              # made on first use, shared by the experiments

    def cached(what: tuple[Any, ...], run: Callable[[Plant], float]) -> float:
        key = None if pkey is None else (pkey, lim, cs.Te, round(va, 3), *what)
        if key is not None and key in _CACHE:
            return _CACHE[key]
        if not calm:
            calm.append(plant.calm_copy())
        v = run(calm[0])
        if key is not None:
            _CACHE[key] = v
        return v

    changes: dict[str, float] = {}
    k = cs.turn_gain
    if k == "identify":
        k = changes["turn_gain"] = cached(
            ("turn_gain",), lambda p: round(identify_turn_gain(p, va, Te=cs.Te), 3))
    if cs.response_delay_s == "identify":
        gain = float(k) if not isinstance(k, str) else 1.0
        d = cached(("response_delay", gain),
                   lambda p: identify_response_delay(p, va, gain, Te=cs.Te, bank=min(0.3, lim.bank),
                                                     bank_rate=lim.bank_rate))
        changes["response_delay_s"] = d + sim.delay_steps * cs.Te
    if cs.gust_lag_s == "identify":
        changes["gust_lag_s"] = cached(("gust_lag",), lambda p: identify_gust_lag(p, va, Te=cs.Te))
    if cs.gust_filter_s == "auto":
        changes["gust_filter_s"] = design_gust_time_constant(scenario, trajectory, va)
    return scenario.with_(controller=dataclasses.replace(cs, **changes))


def identify_turn_gain(plant: Plant, airspeed: float, bank: float = 0.2, Te: float = 0.01,
                       settle_s: float = 10.0, measure_s: float = 10.0, g: float = 9.81) -> float:
    """Turn-rate gain ``k`` of a plant under its inner loops, from two steady turns.

    The plant (give it calm air) is flown at ``airspeed`` with the bank command ``±bank``
    held for ``settle_s + measure_s``; over the last ``measure_s`` the heading change is
    compared with ``∫ g tan Φ / v_a`` of the measured bank and airspeed. Returns the mean
    ratio of the two turns (1 for the 3-DOF plant, whose turn is the model's).
    """
    ratios = []
    n_settle = int(round(settle_s / Te))
    n_meas = int(round(measure_s / Te))
    for sign in (1.0, -1.0):
        plant.reset(np.array([0.0, 0.0, 150.0]), 0.0, airspeed)
        u = np.array([airspeed, sign * bank])
        for _ in range(n_settle):
            plant.step(u, Te)
        model = turned = 0.0
        y = plant.output()
        for _ in range(n_meas):
            plant.step(u, Te)
            y1 = plant.output()
            model += 0.5 * Te * g * (math.tan(y[5]) / y[4] + math.tan(y1[5]) / y1[4])
            turned += math.remainder(y1[2] - y[2], 2.0 * math.pi)
            y = y1
        ratios.append(turned / model)
    k = float(np.mean(ratios))
    if not (math.isfinite(k) and 0.5 <= k <= 2.0):
        raise ScenarioError(f"controller.turn_gain: the plant's identified turn gain {k!r} is "
                            f"outside [0.5, 2]; give a number instead of 'identify'")
    return k


def identify_response_delay(plant: Plant, airspeed: float, k: float = 1.0, Te: float = 0.01,
                            bank: float = 0.3, bank_rate: float = 0.04, max_delay: float = 1.0,
                            g: float = 9.81) -> float:
    """Delay of a plant's turn behind its bank command [s], under its inner loops.

    The plant (give it calm air) is flown at ``airspeed`` through bank reversals at the
    rate limit (0 → ``bank`` → −``bank`` → 0 at ``bank_rate``); the delay is the shift
    ``d`` (a multiple of ``Te`` up to ``max_delay``) that best fits, in least squares,
    the measured heading rate by the model's ``k g tan Φ_c(t − d) / v_a`` of the
    commanded bank. The 6-DOF Aerosonde under its autopilot turns 0.2 s behind its
    command (the roll loop's 0.07 s and the airframe's yaw response); the 3-DOF plant,
    whose turn is the model's, 0.
    """
    ramp = bank / bank_rate
    t = np.arange(0.0, 4.0 * ramp + 20.0, Te)
    phi = (np.clip(bank_rate * (t - 5.0), 0.0, bank)
           - np.clip(bank_rate * (t - 10.0 - ramp), 0.0, 2.0 * bank)
           + np.clip(bank_rate * (t - 15.0 - 3.0 * ramp), 0.0, bank))
    plant.reset(np.array([0.0, 0.0, 150.0]), 0.0, airspeed)
    psi = np.empty(t.size + 1)
    psi[0] = plant.output()[2]
    u = np.array([airspeed, 0.0])
    for i, p in enumerate(phi):
        u[1] = p
        plant.step(u, Te)
        psi[i + 1] = plant.output()[2]
    rate = np.diff(np.unwrap(psi)) / Te            # over each step, under the command phi[i]
    model = k * g * np.tan(phi) / airspeed
    n_max = int(round(max_delay / Te))
    skip = int(round(5.0 / Te))                    # the start, wings level
    errs = [np.mean((rate[skip + s:] - model[skip:model.size - s]) ** 2) for s in range(n_max + 1)]
    best = int(np.argmin(errs))
    if not math.isfinite(errs[best]):
        raise ScenarioError("controller.response_delay_s: the plant's turn could not be "
                            "identified (non-finite heading); give a number instead of 'identify'")
    return best * Te


def identify_gust_lag(plant: Plant, airspeed: float, Te: float = 0.01, gust: float = 1.0,
                      settle_s: float = 1.0, max_lag: float = 2.0) -> float:
    """Lag of a plant's drift behind a side gust [s], under its inner loops.

    The plant (give it calm air; it is left in calm air) is flown straight north at
    ``airspeed``, wings level; after ``settle_s`` the wind steps to ``gust`` m/s toward
    the east (:meth:`~flatmpc.sim.plant.Plant.set_wind`). The wind the prediction model sees
    in the vehicle's motion, ``ṗ − v_a (cos Ψ, sin Ψ)`` over each step (what the wind
    observer differences), is compared with the step: the lag is the time it stays below
    ``1 − e⁻¹`` of it (the time constant of a first-order answer; a multiple of ``Te``,
    at most ``max_lag``). The 6-DOF Aerosonde weathercocks into a side gust: its nose
    takes about 0.3 s to turn into the new relative wind, and until then the vehicle
    neither drifts nor turns as the model of a drift ``ṗ = v_a (cos Ψ, sin Ψ) + w``
    says; the 3-DOF plant, whose drift is the model's, answers within the step (0).
    """
    n_settle = int(round(settle_s / Te))
    n_max = int(round(max_lag / Te))
    plant.set_wind(Wind())
    plant.reset(np.array([0.0, 0.0, 150.0]), 0.0, airspeed)
    u = np.array([airspeed, 0.0])
    for _ in range(n_settle):
        plant.step(u, Te)
    y = plant.output()
    plant.set_wind(Wind(0.0, gust))
    try:
        for i in range(n_max + 1):
            plant.step(u, Te)
            y1 = plant.output()
            seen = (y1[1] - y[1]) / Te - y1[4] * math.sin(y1[2])
            if not math.isfinite(seen):
                break
            if seen >= (1.0 - math.exp(-1.0)) * gust:
                return i * Te
            y = y1
    finally:
        plant.set_wind(Wind())
    raise ScenarioError(f"controller.gust_lag_s: the plant's drift did not answer a side gust "
                        f"within {max_lag} s; give a number instead of 'identify'")
