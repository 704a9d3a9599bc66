"""Registry of control modes: name → ``factory(scenario, trajectory) -> Controller``.

Adding a mode is one entry in :data:`MODES`. :data:`MODE_NAMES` lists every mode the CLI
accepts; a name without a registry entry yet is reported as "not available yet".
"""

from __future__ import annotations

from collections.abc import Callable

from .controller import Controller
from .errors import ScenarioError
from .scenario import Scenario
from .trajectory import Trajectory

__all__ = ["MODES", "MODE_NAMES", "ModeFactory", "make_controller"]

#: A mode's constructor: builds the controller of a scenario along its reference.
ModeFactory = Callable[[Scenario, Trajectory], Controller]

#: Every mode name the command line accepts (implemented or planned).
MODE_NAMES = ("tracking", "path", "speed", "speed-linear", "l1")


def _tracking(scenario: Scenario, trajectory: Trajectory) -> Controller:
    from .mpc import TrackingMPC

    return TrackingMPC(trajectory, scenario.limits, scenario.controller)


#: Implemented modes.
MODES: dict[str, ModeFactory] = {
    "tracking": _tracking,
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
