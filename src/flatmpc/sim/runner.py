"""One closed-loop case, end to end: controller of a mode, plant, start, simulation, metrics.

:func:`run_case` is what ``flatmpc simulate``, ``flatmpc paper`` and ``flatmpc sweep``
fly. A scenario with ``[[events]]`` or a ``[moving_target]`` is flown with the mode's
controller wrapped in a :class:`~flatmpc.control.replan.ReplanningController`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from flatmpc.errors import ScenarioError
from flatmpc.sim.metrics import Metrics, compute_metrics
from flatmpc.sim.plant import Plant
from flatmpc.settings.scenario import Scenario
from flatmpc.sim.loop import SimResult, simulate
from flatmpc.planning.trajectory import Trajectory

__all__ = ["MAX_START_DISTANCE_M", "join_state", "make_plant", "references_from_meta",
           "replan_attempts", "run_case"]

#: A start farther than this from every point of the reference is refused [m].
MAX_START_DISTANCE_M = 5000.0


def make_plant(scenario: Scenario) -> Plant:
    """The plant of ``scenario.simulation`` (the 6-DOF plant is imported only when asked for),
    wrapped in :class:`~flatmpc.sim.sensors.SensorFaults` when sensor faults are configured."""
    sim, lim = scenario.simulation, scenario.limits
    plant: Plant
    if sim.plant == "jsbsim":
        from flatmpc.sim.jsbsim.plant import JSBSimPlant

        plant = JSBSimPlant(sim.aircraft, wind=sim.wind, gusts=sim.gusts, seed=sim.seed,
                            airspeed=(lim.airspeed_min, lim.airspeed_max), bank=lim.bank,
                            design_altitude=max(float(scenario.mission.start[2]), 50.0),
                            bank_rate=lim.bank_rate)
    elif sim.plant == "6dof":
        from flatmpc.sim.fixedwing import FixedWingPlant

        plant = FixedWingPlant(wind=sim.wind, gusts=sim.gusts, seed=sim.seed,
                               airspeed=(lim.airspeed_min, lim.airspeed_max), bank=lim.bank)
    else:
        from flatmpc.sim.plant import UAV3DOFPlant

        plant = UAV3DOFPlant(wind=sim.wind, airspeed=(lim.airspeed_min, lim.airspeed_max),
                             bank=lim.bank)
    return _with_sensor_faults(scenario, plant)


def _with_sensor_faults(scenario: Scenario, plant: Plant) -> Plant:
    """``plant`` wrapped in the scenario's :class:`~flatmpc.sim.sensors.SensorFaults`, or
    as it is where the scenario has none."""
    sim = scenario.simulation
    if sim.noise_std is None and not (sim.delay_steps or sim.nan_rate or sim.outlier_rate):
        return plant
    from flatmpc.sim.sensors import SensorFaults

    return SensorFaults(plant, noise_std=sim.noise_std, delay_steps=sim.delay_steps,
                        nan_rate=sim.nan_rate, outlier_rate=sim.outlier_rate, seed=sim.seed)


def _scenario_conditions(scenario: Scenario, plant: Plant) -> Plant:
    """A user's ``plant`` in the scenario's conditions: its steady wind, and its sensor
    faults (a :class:`~flatmpc.sim.sensors.SensorFaults` around the plant) if it has any."""
    if not isinstance(plant, Plant):
        raise ScenarioError(f"plant: expected a flatmpc.Plant, got {type(plant).__name__}")
    plant.set_wind(scenario.simulation.wind)
    return _with_sensor_faults(scenario, plant)


def references_from_meta(meta: dict[str, Any]) -> list[tuple[float, Trajectory, float]]:
    """Rebuild the references of a replanned run from ``SimResult.meta["replan"]``."""
    out = []
    for r in meta.get("replan", {}).get("references", []):
        d = {k: np.asarray(v) for k, v in r["trajectory"].items()}
        out.append((float(r["t_switch"]), Trajectory.from_dict(d), float(r["tau_switch"])))
    return out


def replan_attempts(meta: Mapping[str, Any]) -> list[dict[str, Any]] | None:
    """The replanning attempts of a run, from ``SimResult.meta["replan"]``, in time order.

    Returns
    -------
    list of dict or None
        One ``{"t", "ok", "reason", "plan_s"}`` per attempt (event time [s], whether a
        verified trajectory was found, why not (``""`` if ok), planning wall time [s];
        the fields of :class:`~flatmpc.control.replan.ReplanRecord`); an empty list for a run
        that replans but had no attempt; ``None`` for a run without replanning (its
        scenario has neither ``events`` nor a ``moving_target``).
    """
    if "replan" not in meta:
        return None
    recs = sorted(meta["replan"]["records"], key=lambda r: float(r["t"]))
    return [{"t": float(r["t"]), "ok": bool(r["ok"]), "reason": str(r["reason"]),
             "plan_s": float(r["plan_s"])} for r in recs]


def _jsonable(d: dict[str, Any]) -> dict[str, Any]:
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items()}


def join_state(scenario: Scenario, trajectory: Trajectory, t_join: float) -> tuple[float, float]:
    """``(heading, airspeed)`` of a vehicle joining the reference at ``t_join``: those of the
    wind-aware flat maps under the scenario's wind (at the wind-feasible rate σ of the
    reference when the controllers re-time it), the airspeed within its limits."""
    from flatmpc.control.mpc.discretize import air_relative_reference

    tj = np.array([t_join])
    flags = trajectory.flags(tj, trajectory.system.q)
    cs = scenario.controller
    if cs.timing == "wind-feasible" and cs.wind_reference and trajectory.system.q <= 2:
        # the controllers fly the path at the wind-feasible rate σ: start at its
        # airspeed and crab angle, not at the (possibly infeasible) nominal ones
        from flatmpc.control.mpc import WindTiming, controller_sampler, retime_flags

        timing = WindTiming(controller_sampler(trajectory, cs), scenario.limits)
        timing.update(scenario.simulation.wind.vector)
        flags = retime_flags(flags, *timing.rate(tj))
    xw, uw = air_relative_reference(trajectory.system, flags,
                                    scenario.simulation.wind.vector, trajectory.state(tj))
    lim = scenario.limits
    return float(xw[0, 2]), float(np.clip(uw[0, 0], lim.airspeed_min, lim.airspeed_max))


def run_case(scenario: Scenario, trajectory: Trajectory, mode: str = "tracking",
             start: np.ndarray | None = None,
             heading: float | None = None, *, plant: Plant | None = None,
             controller_factory: Any = None) -> tuple[SimResult, Metrics]:
    """Fly one case; returns ``(SimResult, Metrics)``.

    Parameters
    ----------
    scenario : Scenario
        Limits, controller settings, and ``simulation`` (plant, wind, gusts, sensors,
        seed, margin); its ``events`` / ``moving_target`` turn on replanning.
    trajectory : Trajectory
        The planned reference.
    mode : str
        A name in :data:`flatmpc.control.modes.MODES`.
    start : array_like (3,), optional
        Start ``(x, y, h)``; default on the reference, crabbed into the wind (heading and
        airspeed of the wind-aware flat maps, at the wind-feasible rate of the reference
        when the controller re-times it). An off-reference start (more than 1 m from the
        reference's start) takes the heading and airspeed of the same maps at the
        *closest point* of the path (the vehicle starts parallel to the path, in its
        direction of travel), unless a heading is given.
    heading : float, optional
        Initial heading [rad] (from north toward east); default
        ``simulation.path_start_heading`` for a given ``start``, else as described there.
    plant : Plant, optional
        The vehicle to fly, instead of the scenario's own (``simulation.plant``,
        :func:`make_plant`). The case is the scenario's all the same: the plant is given
        the scenario's steady wind (:meth:`~flatmpc.sim.plant.Plant.set_wind`) and, where
        the scenario has sensor faults, wrapped in them
        (:class:`~flatmpc.sim.sensors.SensorFaults`); the controller is identified on it
        (:func:`~flatmpc.control.modes.make_controller`). Turbulence is the plant's own
        (``simulation.gusts`` is the built-in 6-DOF plant's).
    controller_factory : callable, optional
        ``controller_factory(scenario, trajectory) -> Controller`` to fly instead of the
        mode's Python controller (e.g. a compiled one,
        :class:`~flatmpc.codegen.CompiledController`); it is given the scenario with its
        identified settings resolved; not with replanning.

    Raises
    ------
    ScenarioError
        Unknown mode, or a start farther than :data:`MAX_START_DISTANCE_M` from the reference.
    """
    from flatmpc.control.identify import identify
    from flatmpc.control.modes import check_mode, make_controller, plant_label

    if controller_factory is None:
        check_mode(mode)
    if plant is None:
        plant = make_plant(scenario)
    else:
        plant = _scenario_conditions(scenario, plant)
    plant.check_reference(trajectory)
    # identified once, on the plant flown: the controller (and every controller a
    # replanning flight builds) takes the resolved settings
    scenario = identify(scenario, trajectory, plant)
    replanning = bool(scenario.events) or scenario.moving_target is not None
    if controller_factory is not None:
        if replanning:
            raise ScenarioError("--controller: a compiled controller flies one reference; "
                                "this scenario replans (events or a moving target)")
        controller: Any = controller_factory(scenario, trajectory)
    elif replanning:
        from flatmpc.control.replan import ReplanningController

        controller = ReplanningController(
            scenario, trajectory, lambda sc, tr: make_controller(mode, sc, tr, plant=plant),
            moving_target=scenario.moving_target)
    else:
        controller = make_controller(mode, scenario, trajectory, plant=plant)
    controller.identified_on = plant_label(plant)
    # every measurement passes the guard: a NaN or out-of-range one never reaches a QP
    from flatmpc.control.guard import MeasurementGuard

    inner = controller
    controller = MeasurementGuard(controller, scenario.limits)
    if heading is None and start is not None:
        heading = scenario.simulation.path_start_heading
    if heading is not None and not math.isfinite(heading):
        raise ScenarioError(f"start heading: expected a finite angle, got {heading!r}")
    t_join = trajectory.t0
    if start is not None:
        from flatmpc.control.closest_point import ClosestPoint

        start = np.asarray(start, float)
        closest = ClosestPoint(trajectory)      # one global search (8.20): distance and time
        t_closest = closest.reset(start[:2])
        d = closest.distance if np.all(np.isfinite(start)) else math.inf
        if not d <= MAX_START_DISTANCE_M:
            raise ScenarioError(f"--start: {start.tolist()} is {d:.0f} m from the reference path; "
                                f"expected a start within {MAX_START_DISTANCE_M:.0f} m of the mission area")
        p0 = trajectory.flat(trajectory.t0)[0]
        if math.hypot(p0[0] - start[0], p0[1] - start[1]) > 1.0:
            t_join = t_closest
    h0, airspeed = join_state(scenario, trajectory, t_join)
    if heading is None:
        heading = h0
    w = scenario.simulation.wind
    meta: dict[str, Any] = {"scenario": scenario.name, "mode": mode, "wind": [w.dx, w.dy],
                            "wind_label": w.label()}
    if trajectory.origin is not None:
        meta["origin"] = trajectory.origin.as_dict()
    res = simulate(trajectory, controller, plant, scenario.controller.Te,
                   margin_s=scenario.simulation.margin_s, start=start, heading=heading,
                   airspeed=airspeed, meta=meta)
    report = getattr(getattr(plant, "plant", plant), "design_report", None)
    if report is not None:       # a plant whose autopilot was designed for the flight
        res.meta["autopilot"] = report.summary()
    if replanning:
        switches = inner.switches
        res.meta["replan"] = {
            "records": [dict(r.__dict__) for r in inner.records],
            "references": [{"t_switch": t if math.isfinite(t) else -1e300, "tau_switch": tau,
                            "trajectory": _jsonable(tr.to_dict())} for t, tr, tau in switches],
        }
        return res, compute_metrics(res, trajectory, scenario.limits, switches)
    return res, compute_metrics(res, trajectory, scenario.limits)
