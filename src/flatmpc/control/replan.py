"""Online replanning: new waypoints or a moving target mid-flight, without a jump.

The chapter plans offline but notes that the flat reference "can be updated in real-time
in order to allow rescheduling and target moves" (Sect. 8.2.2). :class:`ReplanningController`
wraps the controller of any mode. When an event is due (new waypoints at a given time, or
a replanning instant of a moving target) it plans a new flat trajectory that **starts at a
point of the current reference** a short look-ahead ``latency_s`` (virtual time) ahead,
with that point's flat flags ``(z, ż, z̈, z⃛)``: position, heading, airspeed, bank and their
rates are continuous, so the reference inputs stay within their rate limits across the
switch. The new reference takes over at the step boundary where the current controller's
virtual time reaches that point; its controller is built then (linearization table and QP
set up once) and started from the last applied input, so the command rate limits hold.
The planning itself happens at the event; in a real system it runs in the background
during the look-ahead, which must therefore exceed the planning time (both are recorded).

An infeasible replan keeps the vehicle on its current reference; the reason is recorded
and the next event or replanning instant tries again.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flatmpc.control.base import Controller, StepInfo
from flatmpc.errors import DetourWarning, InfeasibleTrajectoryError, ScenarioError
from flatmpc.planning.planner import plan
from flatmpc.settings.scenario import Mission, MovingTarget, Scenario
from flatmpc.planning.trajectory import Trajectory

__all__ = ["MovingTarget", "ReplanRecord", "ReplanningController", "replan_from"]


@dataclass(frozen=True)
class ReplanRecord:
    """One replanning attempt.

    Attributes
    ----------
    t : float
        Time of the event [s].
    kind : str
        ``"event"`` (new waypoints) or ``"target"`` (moving-target replanning instant).
    ok : bool
        Whether a verified trajectory was found.
    reason : str
        Empty if ok, else why the replan was refused (the vehicle kept its reference).
    plan_s : float
        Wall time of planning [s].
    tau_switch : float
        Virtual time on the old reference where the new one starts (nan if not ok).
    t_switch : float
        Time at which the new reference took over [s] (nan until then / if not ok).
    """

    t: float
    kind: str
    ok: bool
    reason: str
    plan_s: float
    tau_switch: float = float("nan")
    t_switch: float = float("nan")


def replan_from(trajectory: Trajectory, tau: float, waypoints: np.ndarray, scenario: Scenario):
    """Plan a new reference that starts at ``trajectory``'s point at virtual time ``tau``
    (continuing its flat flags) and passes through ``waypoints (n, 3)``.

    Returns the :class:`~flatmpc.planning.planner.Plan`; raises :class:`InfeasibleTrajectoryError`
    or :class:`ScenarioError` as :func:`~flatmpc.planning.planner.plan` does.
    """
    fl = trajectory.flags(tau, 3)[:, 0]
    h = [float(trajectory.altitude_at(tau, nu)[0]) for nu in (0, 1, 2)]
    start = np.array([fl[0, 0], fl[0, 1], h[0]])
    wps = np.asarray(waypoints, float)
    mission = Mission(start, wps)
    with warnings.catch_warnings():
        # a replan runs every few seconds: its detours are not a warning each time
        warnings.simplefilter("ignore", DetourWarning)
        return plan(mission, scenario.limits, scenario.planner, start_flags=fl[1:],
                    start_climb=(h[1], h[2]))


class ReplanningController(Controller):
    """Wraps a mode's controller and switches references at events (see module docstring).

    Parameters
    ----------
    scenario : Scenario
        Limits, planner and controller settings (``scenario.events`` are used unless
        ``events`` is given).
    trajectory : Trajectory
        The initial reference.
    factory : callable
        ``factory(scenario, trajectory) -> Controller`` building the mode's controller.
    events : sequence of Event, optional
        Timed waypoint replacements (default ``scenario.events``).
    moving_target : MovingTarget, optional
        A target replacing the mission's last waypoint, replanned every ``replan_period``.
    latency_s : float
        Look-ahead in virtual time from the event to the start of the new reference [s].

    Attributes
    ----------
    references : list of (float, Trajectory)
        ``(t_switch, trajectory)`` of every reference flown, the initial one at ``-inf``.
    records : list of ReplanRecord
        Every replanning attempt.
    """

    #: It switches references during a flight (:class:`~flatmpc.control.base.Controller`).
    replans = True

    def __init__(self, scenario: Scenario, trajectory: Trajectory,
                 factory: Callable[[Scenario, Trajectory], Controller],
                 events: Sequence | None = None, moving_target: MovingTarget | None = None,
                 latency_s: float = 1.0) -> None:
        if not (math.isfinite(latency_s) and latency_s >= 0):
            raise ScenarioError(f"latency_s: expected a finite look-ahead >= 0 s, got {latency_s!r}")
        self.scenario = scenario
        self.factory = factory
        self.events = sorted(scenario.events if events is None else events, key=lambda e: e.at)
        self.target = moving_target
        self.latency_s = float(latency_s)
        self._initial = trajectory
        self.inner = factory(scenario, trajectory)
        self.references: list[tuple[float, Trajectory]] = [(-math.inf, trajectory)]
        self.records: list[ReplanRecord] = []
        self.info = StepInfo()
        self.name = f"{self.inner.name}+replan"

    @property
    def wind_estimate(self) -> np.ndarray | None:  # type: ignore[override]
        """The current controller's wind estimate."""
        return self.inner.wind_estimate

    @property
    def trajectory(self) -> Trajectory:
        """The reference currently flown."""
        return self.references[-1][1]

    def reset(self, t0: float, y0: np.ndarray, u0: np.ndarray) -> None:
        if len(self.references) > 1 or self.records:
            self.inner = self.factory(self.scenario, self._initial)
            self.references = [(-math.inf, self._initial)]
            self.records = []
        self._offset = 0.0        # absolute time of the current reference's t0
        self._next_event = 0
        self._next_target = (t0 + self.target.replan_period) if self.target is not None else math.inf
        self._pending: tuple[Trajectory, float, int] | None = None
        self._u_last = np.asarray(u0, float)[:2].copy()
        self.inner.reset(t0, y0, u0)
        self.info = self.inner.info

    # ------------------------------------------------------------------ events
    def _remaining_waypoints(self, tau: float) -> np.ndarray:
        tr = self.trajectory
        wps = tr.waypoints[1:]
        left = wps[tr.waypoint_times[1:] > tau + 1e-9]
        if left.shape[1] < 3:
            left = np.hstack([left, np.full((left.shape[0], 1), tr.altitude)])
        return left[:, :3] if left.size else np.zeros((0, 3))

    def _try(self, t: float, kind: str, waypoints: np.ndarray) -> None:
        tr = self.trajectory
        tau_now = self.inner.info.tau
        tau_s = min(tau_now + self.latency_s, tr.tf)
        t0 = time.perf_counter()
        try:
            if waypoints.shape[0] < 1:
                raise ScenarioError("no waypoint left to replan to")
            p = replan_from(tr, tau_s, waypoints, self.scenario)
        except (InfeasibleTrajectoryError, ScenarioError) as e:
            self.records.append(ReplanRecord(t, kind, False, str(e), time.perf_counter() - t0))
            return
        self.records.append(ReplanRecord(t, kind, True, "", time.perf_counter() - t0, tau_s))
        self._pending = (p.trajectory, tau_s, len(self.records) - 1)

    def _handle_events(self, t: float) -> None:
        while self._next_event < len(self.events) and self.events[self._next_event].at <= t + 1e-9:
            ev = self.events[self._next_event]
            self._next_event += 1
            self._try(t, "event", np.asarray(ev.waypoints, float))
        if self.target is not None and t >= self._next_target - 1e-9:
            self._next_target += self.target.replan_period
            tau = self.inner.info.tau + self.latency_s
            wps = self._remaining_waypoints(tau)
            tgt = self.target.at(t)
            wps = np.vstack([wps[:-1], tgt[None, :]]) if wps.shape[0] else tgt[None, :]
            if self.trajectory.waypoint_times[-1] > tau:   # target not reached yet
                self._try(t, "target", wps)

    def _switch_if_due(self, t: float, y: np.ndarray) -> None:
        if self._pending is None:
            return
        new, tau_s, k = self._pending
        tau_pred = self.inner.info.tau + self.scenario.controller.Te   # τ at this step
        if tau_pred + 1e-9 < tau_s:
            return
        self._pending = None
        w_prev = self.inner.wind_estimate
        self.inner = self.factory(self.scenario, new)
        lead = max(0.0, tau_pred - tau_s)       # < one step: where on the new reference we are
        self._offset = t - lead
        # reset at exactly the local time the next call to step passes (t − offset, not
        # lead: the two differ by rounding, and a 1e-15 s step is not a measurement period)
        self.inner.reset(t - self._offset, y, self._u_last)
        if w_prev is not None:
            self.inner.carry_wind(w_prev)       # the wind does not change at a switch
        self.references.append((t, new))
        r = self.records[k]
        self.records[k] = ReplanRecord(r.t, r.kind, r.ok, r.reason, r.plan_s, r.tau_switch, t)

    # ------------------------------------------------------------------ the step
    def step(self, t: float, y: np.ndarray) -> np.ndarray:
        self._handle_events(t)
        self._switch_if_due(t, y)
        u = self.inner.step(t - self._offset, y)
        self._u_last = np.asarray(u, float)[:2].copy()
        self.info = self.inner.info
        return u

    @property
    def time_offset(self) -> float:
        """Absolute time of the current reference's ``t0`` [s]."""
        return self._offset

    @property  # type: ignore[override]
    def record(self) -> Mapping[str, Any]:
        """The wrapped controller's per-step record (for ``SimResult.extras``)."""
        return self.inner.record

    @property
    def switches(self) -> list[tuple[float, Trajectory, float]]:
        """``(t_switch, trajectory, tau_switch)`` of every reference flown (for metrics)."""
        taus = [math.nan] + [r.tau_switch for r in self.records if r.ok and math.isfinite(r.t_switch)]
        return [(t, tr, tau) for (t, tr), tau in zip(self.references, taus)]

    @property
    def reference_index(self) -> int:
        """Index into :attr:`references` of the reference flown at the last step."""
        return len(self.references) - 1
