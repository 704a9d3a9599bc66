"""flatmpc: flat B-spline trajectories and MPC path following for fixed-wing UAVs.

The public API is re-exported here; heavy modules (the 6-DOF model, plotting, sweeps)
stay in their own modules (``flatmpc.sim.fixedwing``, ``flatmpc.plots``, ``flatmpc.sweep``).
"""

from flatmpc.control.base import Controller, SolverStatus, StepInfo
from flatmpc.errors import (FlatMPCError, InfeasibleTrajectoryError, ResultFileError, ScenarioError,
                     SimulationError, SolverError, SweepError, TrajectoryFileError)
from flatmpc.control.guard import MeasurementGuard
from flatmpc.sim.sensors import SensorFaults
from flatmpc.models.flat import FlatSystem
from flatmpc.geo import DEFAULT_ORIGIN, Origin, to_geodetic, to_local
from flatmpc.control.l1 import L1Guidance
from flatmpc.settings.limits import Limits
from flatmpc.control.mpc.linearization import LinearizationTable
from flatmpc.sim.metrics import Metrics, compute_metrics
from flatmpc.formats.missions import MissionFile, read_mission_file
from flatmpc.models.uav3dof import UAV3DOF
from flatmpc.control.modes import MODES, make_controller
from flatmpc.control.mpc import LinearMPC, TrackingMPC
from flatmpc.control.closest_point import ClosestPoint
from flatmpc.planning.planner import Plan, plan, plan_scenario, plan_trajectory, verify
from flatmpc.sim.plant import Plant, UAV3DOFPlant
from flatmpc.control.replan import ReplanningController
from flatmpc.sim.runner import run_case
from flatmpc.settings.scenario import Event, Mission, MovingTarget, Scenario
from flatmpc.formats.scenario_file import load_scenario
from flatmpc.sim.loop import SimResult, simulate
from flatmpc.planning.trajectory import Trajectory
from flatmpc.settings.wind import Wind

__version__ = "0.1.0"

__all__ = [
    "FlatMPCError", "InfeasibleTrajectoryError", "ResultFileError", "ScenarioError",
    "SimulationError", "SolverError", "SweepError", "TrajectoryFileError",
    "Controller", "SolverStatus", "StepInfo", "FlatSystem", "UAV3DOF", "Limits", "Wind",
    "Mission", "Event", "MovingTarget", "Scenario", "load_scenario",
    "Trajectory", "Plan", "plan", "plan_trajectory", "plan_scenario", "verify",
    "LinearizationTable", "LinearMPC", "TrackingMPC", "ClosestPoint", "L1Guidance",
    "MODES", "make_controller", "Plant", "UAV3DOFPlant", "SensorFaults", "MeasurementGuard",
    "ReplanningController", "SimResult", "simulate", "Metrics", "compute_metrics", "run_case",
    "Origin", "DEFAULT_ORIGIN", "to_local", "to_geodetic", "MissionFile", "read_mission_file",
    "__version__",
]
