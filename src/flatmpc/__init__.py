"""flatmpc: flat B-spline trajectories and MPC path following for fixed-wing UAVs."""

from .errors import (FlatMPCError, InfeasibleTrajectoryError, ResultFileError, ScenarioError,
                     SimulationError, SolverError, TrajectoryFileError)
from .flat import FlatSystem
from .limits import Limits
from .models.uav3dof import UAV3DOF
from .scenario import Scenario, load_scenario
from .trajectory import Trajectory
from .wind import Wind

__version__ = "0.1.0"

__all__ = [
    "FlatMPCError", "InfeasibleTrajectoryError", "ResultFileError", "ScenarioError",
    "SimulationError", "SolverError", "TrajectoryFileError",
    "FlatSystem", "Limits", "UAV3DOF", "Scenario", "load_scenario", "Trajectory", "Wind",
    "__version__",
]
