"""Controller settings for the tests that build an MPC class directly on the 3-DOF plant:
what identification finds there (gain 1, no delay, no lag), given as numbers, so the
controller has nothing left to identify (flatmpc warns otherwise)."""

from __future__ import annotations

import dataclasses

from flatmpc.settings import ControllerSettings

#: What :func:`flatmpc.identify` finds on the 3-DOF plant.
MODEL_3DOF = {"turn_gain": 1.0, "response_delay_s": 0.0, "gust_lag_s": 0.0}


def on_3dof(settings: ControllerSettings | None = None) -> ControllerSettings:
    """``settings`` (default: the defaults) with the 3-DOF plant's identified values."""
    return dataclasses.replace(settings or ControllerSettings(), **MODEL_3DOF)
