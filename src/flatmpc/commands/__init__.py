"""Sub-commands of the ``flatmpc`` CLI, one module each (``add_parser`` + ``run``)."""

from __future__ import annotations

import sys
from typing import Any

__all__ = ["add_plant_arguments", "add_profile_argument", "plant_settings", "print_warnings"]


def add_plant_arguments(p: Any, help: str = "simulation plant (default: the scenario's, 3dof)") -> None:
    """``--plant 3dof|6dof|jsbsim`` and ``--aircraft NAME|DIR`` (the JSBSim aircraft)."""
    from flatmpc.settings.scenario import PLANTS

    p.add_argument("--plant", choices=PLANTS, default=None, help=help)
    p.add_argument("--aircraft", metavar="NAME|DIR", default=None,
                   help="the aircraft of --plant jsbsim: one of JSBSim's shipped aircraft "
                        "(c172p, J3Cub, ...) or the path of a JSBSim aircraft folder (default: "
                        "the scenario's simulation.aircraft, c172p)")


def plant_settings(sim: Any, args: Any) -> Any:
    """``sim`` (a :class:`~flatmpc.settings.scenario.SimulationSettings`) with the plant
    and aircraft of ``--plant`` / ``--aircraft``; ``--aircraft`` alone implies jsbsim."""
    import dataclasses

    from flatmpc.errors import ScenarioError

    if args.aircraft is not None and args.plant not in (None, "jsbsim"):
        raise ScenarioError(f"--aircraft: a JSBSim aircraft flies only with --plant jsbsim, got "
                            f"--plant {args.plant}")
    if args.aircraft is not None:
        return dataclasses.replace(sim, aircraft=args.aircraft, plant="jsbsim")
    if args.plant is not None:
        return dataclasses.replace(sim, plant=args.plant)
    return sim


def print_warnings(command: str, scenario: Any) -> None:
    """Each of ``scenario.warnings`` (what its mission file asks for and is not flown as
    written) as one stderr line ``flatmpc <command>: warning: ...``."""
    for w in getattr(scenario, "warnings", ()):
        print(f"flatmpc {command}: warning: {w}", file=sys.stderr)


def add_profile_argument(p: Any) -> None:
    """``--profile NAME``: the vehicle profile whose limits the scenario flies."""
    from flatmpc.settings.profiles import PROFILES

    p.add_argument("--profile", choices=sorted(PROFILES), default=None,
                   help="vehicle profile: its limits replace the defaults (the scenario's own "
                        "[limits] keys still override them; default: the scenario's profile, "
                        "else aerosonde)")
