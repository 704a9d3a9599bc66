"""The control modes by name, and :func:`make_controller`, the one way to build a mode's
controller for a scenario on a plant.

:data:`MODES` maps a name to ``factory(scenario, trajectory) -> Controller``; the MPC
modes are :mod:`flatmpc.control.mpc.modes`' configurations, ``l1`` is
:class:`~flatmpc.control.l1.L1Guidance`. Adding a mode is one entry in :data:`MODES`.
:data:`MODE_NAMES` lists every mode the CLI accepts.

A factory takes the scenario as it is; :func:`make_controller` first resolves what the
scenario leaves to identification (:func:`flatmpc.control.identify.identify`) on the plant
the controller will fly, so that a script and the command line build the same controller.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from flatmpc.control.base import Controller
from flatmpc.errors import ScenarioError
from flatmpc.planning.trajectory import Trajectory
from flatmpc.settings.scenario import Scenario

if TYPE_CHECKING:
    from flatmpc.sim.plant import Plant

__all__ = ["MODES", "MODE_NAMES", "ModeFactory", "check_mode", "make_controller", "plant_label"]

#: A mode's constructor: builds the controller of a scenario along its reference.
ModeFactory = Callable[[Scenario, Trajectory], Controller]

#: Every mode name the command line accepts.
MODE_NAMES = ("tracking", "path", "speed", "speed-linear", "l1")


def _mpc(name: str) -> ModeFactory:
    def factory(scenario: Scenario, trajectory: Trajectory) -> Controller:
        from flatmpc.control.mpc import modes    # imported on first use: the CLI starts fast

        cls = {"tracking": modes.TrackingMPC, "path": modes.PathMPC, "speed": modes.SpeedMPC,
               "speed-linear": modes.SpeedLinearMPC}[name]
        return cls(trajectory, scenario.limits, scenario.controller)

    factory.__doc__ = f"The ``{name}`` MPC of a scenario (its limits and controller settings)."
    return factory


def _l1(scenario: Scenario, trajectory: Trajectory) -> Controller:
    """The ``l1`` baseline: L1 guidance under the scenario's limits at its control period."""
    from flatmpc.control.l1 import L1Guidance

    return L1Guidance(trajectory, scenario.limits, scenario.controller.Te)


#: Implemented modes: name → factory.
MODES: dict[str, ModeFactory] = {
    "tracking": _mpc("tracking"),
    "path": _mpc("path"),
    "speed": _mpc("speed"),
    "speed-linear": _mpc("speed-linear"),
    "l1": _l1,
}


def make_controller(mode: str, scenario: Scenario, trajectory: Trajectory, *,
                    plant: Plant | None = None) -> Controller:
    """Build the controller of ``mode`` for ``scenario`` along ``trajectory``.

    What the scenario's controller settings leave to identification (``turn_gain``,
    ``response_delay_s``, ``gust_lag_s`` = ``"identify"``; ``gust_filter_s = "auto"``)
    is resolved first, by :func:`flatmpc.control.identify.identify`, on ``plant``.

    Parameters
    ----------
    mode : str
        A name in :data:`MODES`.
    scenario : Scenario
        Limits and controller settings (and the sensors' delay and noise, which the
        identification and the gust filter take into account).
    trajectory : Trajectory
        The reference.
    plant : Plant, optional
        The vehicle the controller will fly: identification flies its
        :meth:`~flatmpc.sim.plant.Plant.calm_copy`. Default: the scenario's own plant
        (:func:`flatmpc.sim.runner.make_plant`, ``simulation.plant``), as the command
        line flies. Give your plant here when you fly your own.

    Returns
    -------
    Controller
        ``controller.identified_on`` names the plant identification flew (``None``
        where nothing was identified).

    Raises
    ------
    ScenarioError
        If ``mode`` is unknown, or identification fails on the plant.
    """
    check_mode(mode)
    from flatmpc.control.identify import identify, needs_identification

    on = None
    if needs_identification(scenario):
        if plant is None:
            from flatmpc.sim.runner import make_plant

            plant = make_plant(scenario)
        scenario = identify(scenario, trajectory, plant)
        on = plant_label(plant)
    controller = MODES[mode](scenario, trajectory)
    controller.identified_on = on
    return controller


def check_mode(mode: str) -> str:
    """``mode`` if :data:`MODES` has it; else :class:`~flatmpc.errors.ScenarioError` (a name
    of :data:`MODE_NAMES` without an entry in :data:`MODES` is "not available yet")."""
    if mode in MODES:
        return mode
    if mode in MODE_NAMES:
        raise ScenarioError(f"--mode: {mode!r} is not available yet (available: "
                            f"{', '.join(sorted(MODES))})")
    raise ScenarioError(f"--mode: expected one of {', '.join(MODE_NAMES)}, got {mode!r}")


def plant_label(plant: Plant) -> str:
    """How results and warnings name a vehicle: the ``name`` and class of the plant, or of
    the plant a wrapper (such as :class:`~flatmpc.sim.sensors.SensorFaults`, which has
    the vehicle as ``plant``) flies."""
    from flatmpc.sim.plant import Plant

    inner = getattr(plant, "plant", None)
    if isinstance(inner, Plant):
        plant = inner
    return f"{getattr(plant, 'name', 'plant')} ({type(plant).__qualname__})"
