"""flatmpc: flat B-spline trajectories and MPC path following for fixed-wing UAVs.

The scheme of the book chapter on flat trajectory generation and MPC path following of a
fixed-wing UAV (Springer, chapter 8, doi:10.1007/978-3-319-26687-9_8), end to end::

    import flatmpc as fm

    sc = fm.load_scenario("paper")                       # mission, limits, settings
    traj = fm.plan_scenario(sc)                          # flat B-spline reference
    plant = fm.make_plant(sc)                            # or a Plant of your own
    ctrl = fm.make_controller("path", sc, traj, plant=plant)   # identified on the plant
    res = fm.simulate(traj, ctrl, plant, sc.controller.Te)
    print(fm.compute_metrics(res, traj, sc.limits))
    fig = fm.plot_flight_3d(res, traj)

or the whole case in one call, as the command line flies it:
``res, metrics = fm.run_case(sc, traj, "path", plant=plant)``.

The packages draw the layers: :mod:`flatmpc.settings` (what a scenario says),
:mod:`flatmpc.models` (the vehicle models), :mod:`flatmpc.planning` (trajectories),
:mod:`flatmpc.control` (controllers, with :mod:`flatmpc.control.mpc`),
:mod:`flatmpc.sim` (plants, the loop, metrics), :mod:`flatmpc.formats` (files), then
:mod:`flatmpc.sweep`, :mod:`flatmpc.codegen`, :mod:`flatmpc.plots` and the command line.
The 6-DOF plant and the plot functions are imported on first use.
"""

from __future__ import annotations

import importlib
from typing import Any

from flatmpc.control.base import Controller, SolverStatus, StepInfo
from flatmpc.control.closest_point import ClosestPoint
from flatmpc.control.guard import MeasurementGuard
from flatmpc.control.identify import identify
from flatmpc.control.l1 import L1Guidance
from flatmpc.control.modes import MODES, make_controller
from flatmpc.control.mpc import LinearMPC, PathMPC, SpeedLinearMPC, SpeedMPC, TrackingMPC
from flatmpc.control.mpc.linearization import LinearizationTable
from flatmpc.control.replan import ReplanningController
from flatmpc.errors import (DetourWarning, FlatMPCError, FlatMPCWarning, IdentificationWarning,
                            InfeasibleTrajectoryError, ResultFileError, ScenarioError,
                            SimulationError, SolverError, SweepError, TrajectoryFileError)
from flatmpc.formats.missions import MissionFile, read_mission_file
from flatmpc.formats.results import load_result, load_trajectory, save_result, save_trajectory
from flatmpc.formats.scenario_file import load_scenario, parse_scenario
from flatmpc.geo import DEFAULT_ORIGIN, Origin, to_geodetic, to_local
from flatmpc.models.flat import FlatSystem
from flatmpc.models.uav3dof import UAV3DOF
from flatmpc.planning.planner import Plan, plan, plan_scenario, plan_trajectory, verify
from flatmpc.planning.trajectory import Trajectory
from flatmpc.settings import (ControllerSettings, Event, Limits, Mission, MovingTarget,
                              PlannerSettings, Scenario, SimulationSettings, Wind)
from flatmpc.sim.loop import SimResult, simulate
from flatmpc.sim.metrics import Metrics, compute_metrics
from flatmpc.sim.plant import Plant, UAV3DOFPlant
from flatmpc.sim.runner import make_plant, run_case
from flatmpc.sim.sensors import SensorFaults

__version__ = "0.1.0"

#: Public names imported on first use: name → module.
_LAZY = {
    "FixedWingPlant": "flatmpc.sim.fixedwing",
    "JSBSimPlant": "flatmpc.sim.jsbsim.plant",
    "plot_altitude": "flatmpc.plots.flight",
    "plot_errors_inputs": "flatmpc.plots.flight",
    "plot_flight_3d": "flatmpc.plots.flight",
    "plot_flights_3d": "flatmpc.plots.flight",
    "plot_flight_map": "flatmpc.plots.geo",
    "plot_retiming": "flatmpc.plots.pathfollow",
    "plot_replanned_flight": "flatmpc.plots.replan",
    "plot_reference_altitude": "flatmpc.plots.trajectory",
    "plot_reference_inputs": "flatmpc.plots.trajectory",
    "plot_reference_path": "flatmpc.plots.trajectory",
}

__all__ = [
    # errors and warnings
    "FlatMPCError", "InfeasibleTrajectoryError", "ResultFileError", "ScenarioError",
    "SimulationError", "SolverError", "SweepError", "TrajectoryFileError", "FlatMPCWarning",
    "IdentificationWarning",
    "DetourWarning",
    # settings and scenarios
    "Limits", "Wind", "Mission", "Event", "MovingTarget", "ControllerSettings",
    "PlannerSettings", "SimulationSettings", "Scenario", "load_scenario", "parse_scenario",
    "Origin", "DEFAULT_ORIGIN", "to_local", "to_geodetic", "MissionFile", "read_mission_file",
    # models and planning
    "FlatSystem", "UAV3DOF", "Trajectory", "Plan", "plan", "plan_trajectory", "plan_scenario",
    "verify",
    # control
    "Controller", "SolverStatus", "StepInfo", "MODES", "make_controller", "identify",
    "LinearizationTable", "LinearMPC", "TrackingMPC", "PathMPC", "SpeedMPC", "SpeedLinearMPC",
    "ClosestPoint", "L1Guidance", "MeasurementGuard", "ReplanningController",
    # simulation
    "Plant", "UAV3DOFPlant", "FixedWingPlant", "JSBSimPlant", "SensorFaults", "make_plant", "SimResult",
    "simulate", "Metrics", "compute_metrics", "run_case",
    # files
    "save_trajectory", "load_trajectory", "save_result", "load_result",
    # figures
    *sorted(k for k in _LAZY if k.startswith("plot_")),
    "__version__",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'flatmpc' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
