"""Linear MPC of the chapter's scheme: one controller core shared by every MPC mode.

=====================  ==================================================================
module                 concept
=====================  ==================================================================
:mod:`.discretize`     the model discretised (Euler (8.7), RK4), its Jacobians (8.11), the
                       wind-aware reference (flat maps with ``ż − w``), batch Riccati
:mod:`.linearization`  the linearization table (8.9)–(8.14) with Voronoi cells (8.15)–(8.17)
:mod:`.varsampling`    the variable-sampling model (8.23)–(8.34), the adaptive horizon
:mod:`.qp`             the sparse OSQP QP (8.18)–(8.19) of a time-varying affine model, its
                       fallback and its objective
:mod:`.reference`      reference sampling (flat maps with wind), wind-feasible timing
:mod:`.horizon`        the problem description and a horizon that discretises and solves
:mod:`.clock`          how the virtual time advances: nominal, or re-timed by (8.20)
:mod:`.plans`          how a step chooses its plan: α = 1, α search (8.22), α input
:mod:`.turn_gain`      the vehicle's turn-rate gain (identified or estimated), the bank map
:mod:`.settings`       the path-following settings (re-timing window, capture, α search)
:mod:`.controller`     the one controller: wind → clock → horizon → plan → record
:mod:`.modes`          the modes as configurations (a clock and a plan strategy)
=====================  ==================================================================

What the controller needs to know of the vehicle is identified on it by
:mod:`flatmpc.control.identify`; the modes are built by :func:`flatmpc.make_controller`.
"""

from flatmpc.control.mpc.clock import Clock, NominalClock, RetimedClock
from flatmpc.control.mpc.controller import MPCController
from flatmpc.control.mpc.horizon import Horizon, Models, Problem
from flatmpc.control.mpc.modes import (
    PathMPC,
    SpeedLinearMPC,
    SpeedMPC,
    TrackingMPC,
)
from flatmpc.control.mpc.plans import FixedSpeed, PlanResult, PlanStrategy, SpeedInput, SpeedSearch
from flatmpc.control.mpc.qp import DEFAULT_OSQP, SOLVED_STATUSES, LinearMPC, MPCSolution
from flatmpc.control.mpc.reference import ReferenceSampler, WindTiming, controller_sampler, retime_flags
from flatmpc.control.mpc.settings import PathSettings
from flatmpc.control.mpc.turn_gain import TurnGain
from flatmpc.control.wind_estimator import WindEstimator

__all__ = [
    "DEFAULT_OSQP",
    "SOLVED_STATUSES",
    "Clock",
    "FixedSpeed",
    "Horizon",
    "LinearMPC",
    "MPCController",
    "MPCSolution",
    "Models",
    "NominalClock",
    "PathMPC",
    "PathSettings",
    "PlanResult",
    "PlanStrategy",
    "Problem",
    "ReferenceSampler",
    "RetimedClock",
    "SpeedInput",
    "SpeedLinearMPC",
    "SpeedMPC",
    "SpeedSearch",
    "TrackingMPC",
    "TurnGain",
    "WindEstimator",
    "WindTiming",
    "controller_sampler",
    "retime_flags",
]
