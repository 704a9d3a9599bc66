"""Sub-commands of the ``flatmpc`` CLI, one module each (``add_parser`` + ``run``)."""

from __future__ import annotations

import sys
from typing import Any

__all__ = ["add_profile_argument", "print_warnings"]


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
