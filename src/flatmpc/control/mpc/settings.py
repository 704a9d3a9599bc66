"""Settings of the path-following clock and the α strategies beyond
:class:`~flatmpc.settings.controller.ControllerSettings`."""

from __future__ import annotations

import math
from dataclasses import dataclass

from flatmpc.errors import ScenarioError
from flatmpc.validate import number

__all__ = ["PathSettings"]


def _num(name: str, v: object, *, lo: float = 0.0, open_lo: bool = True) -> float:
    return number(f"path.{name}", v, lo=lo, lo_open=open_lo)


@dataclass(frozen=True)
class PathSettings:
    """Settings of the path-following modes beyond :class:`~flatmpc.settings.controller.ControllerSettings`.

    Attributes
    ----------
    max_advance : float
        τ advances at most ``max_advance · Te`` per step: the look-ahead window of the
        forward closest-point search (8.20), > 0 (see the module notes).
    capture_distance : float
        Position error shown to the QP unchanged [m]; farther away the measured position
        is moved toward the path (module notes). ``inf`` turns the capture off.
    capture_max : float
        Largest position error shown to the QP [m], >= ``capture_distance``.
    capture_gain : float
        ``γ`` of the offset ``γ d^(2/3)`` shown at a distance ``d`` [m^(1/3)], > 0.
    table_dt : float
        Step of the closest-point table [s] (capped at the window).
    alpha_step : float
        ``speed``: offset ``h`` of the two probes around the previous α, > 0.
    alpha_trust : float
        ``speed``: largest change of α in one step, >= ``alpha_step``.
    alpha_tol : float
        ``speed``: resolution of the search — the parabola's vertex is solved only when it
        is farther than this from every probe (otherwise the nearest probe is taken),
        in ``[0, alpha_step)``.
    alpha_search : {"probes", "gradient"}
        ``speed``: how α is chosen each step. ``"probes"`` (default): the scalar search on
        the exact cost, 3–4 QPs a step. ``"gradient"``: one QP at the step's α and a
        Newton step on α for the next from the envelope-theorem gradient of its optimal
        cost (the curvature re-measured every ``alpha_curvature_s`` by one more QP) — a
        real-time step (see :mod:`flatmpc.control.mpc.plans` for the trade).
    alpha_curvature_s : float
        ``speed``, ``"gradient"``: period of the curvature probe [s], > 0.
    alpha_deadband : float
        ``speed``, ``"gradient"``: α moves only by a Newton step longer than this, >= 0.
        0 (default) follows every step; the probes' ``alpha_tol`` (0.01) flies closer to
        the probes in turbulence for a longer tail of the step.
    b2_form : {"taylor", "chapter"}
        ``speed-linear``: the α column, ``∂f_d/∂α`` (Taylor, default) or the chapter's
        printed (8.32).
    horizon_rule : {"cumulative", "mean"}
        Reading of Remark 8.8 used by the adaptive horizon
        (:func:`~flatmpc.control.mpc.varsampling.adaptive_horizon`).
    """

    max_advance: float = 3.0
    capture_distance: float = 30.0
    capture_max: float = 60.0
    capture_gain: float = 1.1
    table_dt: float = 0.05
    alpha_step: float = 0.05
    alpha_trust: float = 0.1
    alpha_tol: float = 0.01
    alpha_search: str = "probes"
    alpha_curvature_s: float = 2.0
    alpha_deadband: float = 0.0
    b2_form: str = "taylor"
    horizon_rule: str = "cumulative"

    def __post_init__(self) -> None:
        _num("max_advance", self.max_advance)
        if not (isinstance(self.capture_distance, (int, float))
                and not isinstance(self.capture_distance, bool)
                and self.capture_distance > 0 and not math.isnan(self.capture_distance)):
            raise ScenarioError(f"path.capture_distance: expected a number > 0 m (inf for "
                                f"no capture), got {self.capture_distance!r}")
        if not (isinstance(self.capture_max, (int, float)) and not isinstance(self.capture_max, bool)
                and self.capture_max >= self.capture_distance):
            raise ScenarioError(f"path.capture_max: expected a number >= capture_distance = "
                                f"{self.capture_distance} m, got {self.capture_max!r}")
        _num("capture_gain", self.capture_gain)
        _num("table_dt", self.table_dt)
        _num("alpha_step", self.alpha_step)
        _num("alpha_trust", self.alpha_trust)
        if self.alpha_trust < self.alpha_step:
            raise ScenarioError(f"path.alpha_trust: expected a value >= alpha_step = "
                                f"{self.alpha_step}, got {self.alpha_trust!r}")
        if not (isinstance(self.alpha_tol, (int, float)) and not isinstance(self.alpha_tol, bool)
                and 0.0 <= self.alpha_tol < self.alpha_step):
            raise ScenarioError(f"path.alpha_tol: expected a number in [0, alpha_step = "
                                f"{self.alpha_step}), got {self.alpha_tol!r}")
        if self.alpha_search not in ("probes", "gradient"):
            raise ScenarioError(f"path.alpha_search: expected 'probes' or 'gradient', "
                                f"got {self.alpha_search!r}")
        _num("alpha_curvature_s", self.alpha_curvature_s)
        _num("alpha_deadband", self.alpha_deadband, open_lo=False)
        if self.b2_form not in ("taylor", "chapter"):
            raise ScenarioError(f"path.b2_form: expected 'taylor' or 'chapter', got {self.b2_form!r}")
        if self.horizon_rule not in ("cumulative", "mean"):
            raise ScenarioError(f"path.horizon_rule: expected 'cumulative' or 'mean', "
                                f"got {self.horizon_rule!r}")
