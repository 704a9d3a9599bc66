"""What a scenario says: the vehicle's limits, the wind, and the settings of the planner,
the controller and the simulation (frozen dataclasses, validated on construction)."""

from flatmpc.settings.controller import ControllerSettings
from flatmpc.settings.limits import Limits
from flatmpc.settings.scenario import (Event, Mission, MovingTarget, PlannerSettings, Scenario,
                                       SimulationSettings)
from flatmpc.settings.wind import Wind, parse_wind

__all__ = ["ControllerSettings", "Event", "Limits", "Mission", "MovingTarget", "PlannerSettings",
           "Scenario", "SimulationSettings", "Wind", "parse_wind"]
