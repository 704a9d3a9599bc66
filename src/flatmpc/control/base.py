"""The controller interface shared by every mode (MPC tracking / path following, L1).

A controller is built once (all expensive structure in the constructor), then driven by
one verb, :meth:`Controller.step`, once per control period ``Te``. After each step,
:attr:`Controller.info` describes what it did, for the simulator to record.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

__all__ = ["Controller", "StepInfo", "SolverStatus"]


class SolverStatus:
    """Codes recorded per step in :attr:`StepInfo.status`."""

    OK = 0            #: solved to tolerance
    INACCURATE = 1    #: solved inaccurately but usable
    FALLBACK_SHIFT = 2    #: solver failed; the shifted previous solution was applied
    FALLBACK_REF = 3      #: solver failed and nothing to shift; the (rate-limited) reference input
    NO_SOLVER = 4     #: controller without an optimiser (e.g. L1)
    BAD_MEASUREMENT = 5   #: measurement rejected (non-finite / out of range); fallback applied
    MAX_ITER = 6      #: iteration limit reached; OSQP's last iterate applied (projected onto the bounds)


@dataclass
class StepInfo:
    """What one controller step did.

    Attributes
    ----------
    tau : float
        Virtual time of the reference used at this step [s] (``t`` in tracking mode).
    tau_c : float
        Closest-point time (8.20) [s] (``nan`` where not computed).
    alpha : float
        Speed-profile factor (1 where not used).
    cell : int
        Index of the active linearization point / Voronoi cell (-1 where not used).
    solve_s : float
        Wall time of the optimisation [s].
    status : int
        A :class:`SolverStatus` code.
    horizon : int
        Prediction horizon used at this step.
    """

    tau: float = 0.0
    tau_c: float = float("nan")
    alpha: float = 1.0
    cell: int = -1
    solve_s: float = 0.0
    status: int = SolverStatus.OK
    horizon: int = 0


class Controller(ABC):
    """A feedback law ``u = step(t, y)`` for ``y = (x, y, Ψ, h, v_a, Φ)``.

    Besides :meth:`reset` and :meth:`step`, a controller declares what else it offers
    (the simulator and the wrappers read these instead of probing for attributes):

    * :attr:`name` — its label in results;
    * :attr:`record` — per-step values the simulator stores in ``SimResult.extras``;
    * :attr:`wind_estimate` — its current wind estimate, ``None`` if it has none, and
      :meth:`carry_wind` to continue from another controller's estimate;
    * :attr:`replans` — whether it switches references during a flight (then it has
      ``trajectory``, ``references``, ``reference_index``, ``time_offset`` and
      ``switches``, see :class:`~flatmpc.control.replan.ReplanningController`).
    """

    info: StepInfo
    #: Label of the controller in results.
    name: str = "controller"
    #: Per-step values for ``SimResult.extras`` (name → number or array); none by default.
    record: Mapping[str, Any] = MappingProxyType({})
    #: Current wind estimate ``(2,)`` [m/s], or ``None`` for a controller without one.
    wind_estimate: np.ndarray | None = None
    #: Whether the controller switches references during a flight.
    replans: bool = False
    #: The vehicle its settings were identified on (:func:`flatmpc.control.modes.plant_label`),
    #: ``None`` where nothing was identified.
    identified_on: str | None = None

    def carry_wind(self, estimate: np.ndarray) -> None:
        """Continue from a wind estimate (a controller taking over mid-flight); call after
        :meth:`reset`. The default ignores it (a controller without an estimator)."""

    @abstractmethod
    def reset(self, t0: float, y0: np.ndarray, u0: np.ndarray) -> None:
        """Prepare a run starting at ``t0`` with measurement ``y0`` and applied input ``u0``."""

    @abstractmethod
    def step(self, t: float, y: np.ndarray) -> np.ndarray:
        """Return the command ``(v_a, Φ)`` of shape (2,) for measurement ``y`` at time ``t``."""
