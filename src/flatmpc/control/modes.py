"""Registry of control modes: name → ``factory(scenario, trajectory) -> Controller``.

Adding a mode is one entry in :data:`MODES`. :data:`MODE_NAMES` lists every mode the CLI
accepts; a name without a registry entry yet is reported as "not available yet".
"""

from __future__ import annotations

from collections.abc import Callable

from flatmpc.control.base import Controller
from flatmpc.errors import ScenarioError
from flatmpc.settings.scenario import Scenario
from flatmpc.planning.trajectory import Trajectory

__all__ = ["MODES", "MODE_NAMES", "ModeFactory", "make_controller"]

#: A mode's constructor: builds the controller of a scenario along its reference.
ModeFactory = Callable[[Scenario, Trajectory], Controller]

#: Every mode name the command line accepts (implemented or planned).
MODE_NAMES = ("tracking", "path", "speed", "speed-linear", "l1")


def _tracking(scenario: Scenario, trajectory: Trajectory) -> Controller:
    """Time-based tracking (8.18), re-timed by (8.20) past ``controller.tracking_retime``."""
    from flatmpc.control.mpc import make_tracking

    return make_tracking(scenario, trajectory)


def _path(scenario: Scenario, trajectory: Trajectory) -> Controller:
    from flatmpc.control.mpc import make_path

    return make_path(scenario, trajectory)


def _speed(scenario: Scenario, trajectory: Trajectory) -> Controller:
    from flatmpc.control.mpc import make_speed

    return make_speed(scenario, trajectory)


def _speed_linear(scenario: Scenario, trajectory: Trajectory) -> Controller:
    from flatmpc.control.mpc import make_speed_linear

    return make_speed_linear(scenario, trajectory)


def _l1(scenario: Scenario, trajectory: Trajectory) -> Controller:
    from flatmpc.control.mpc import make_l1

    return make_l1(scenario, trajectory)


#: Implemented modes (the path-following ones are :mod:`flatmpc.control.mpc`'s factories,
#: imported on first use so that the command line starts fast).
MODES: dict[str, ModeFactory] = {
    "tracking": _tracking,
    "path": _path,
    "speed": _speed,
    "speed-linear": _speed_linear,
    "l1": _l1,
}


def make_controller(mode: str, scenario: Scenario, trajectory: Trajectory) -> Controller:
    """Build the controller of ``mode``.

    Raises
    ------
    ScenarioError
        If ``mode`` is unknown or not available yet.
    """
    if mode in MODES:
        return MODES[mode](scenario, trajectory)
    if mode in MODE_NAMES:
        raise ScenarioError(f"--mode: {mode!r} is not available yet (available: "
                            f"{', '.join(sorted(MODES))})")
    raise ScenarioError(f"--mode: expected one of {', '.join(MODE_NAMES)}, got {mode!r}")
