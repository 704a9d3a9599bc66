"""One run of a sweep: fly it (:func:`fly`) and turn the flight into its row (:func:`execute`).

Every back end flies a run through :func:`execute`, with BLAS limited to one thread, so
the metrics do not depend on where the run was flown.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np

from flatmpc.sim.metrics import Metrics
from flatmpc.sim.runner import replan_attempts
from flatmpc.sim.runner import run_case as _run_case  # the one place a case is flown
from flatmpc.settings.scenario import Scenario
from flatmpc.planning.trajectory import Trajectory
from flatmpc.sweep.spec import Run, _digest
from flatmpc.sweep.table import COLUMNS

__all__ = ["fly", "execute", "replan_columns"]

_MAX_ERROR_CHARS = 500

_TRAJ_CACHE: dict[str, Trajectory] = {}


def fly(run: Run, scenario: Scenario, trajectory: Trajectory) -> tuple[Any, Metrics]:
    """Fly ``run`` on ``scenario`` along ``trajectory``.

    Parameters
    ----------
    run : Run
        Sets the wind, plant, gusts, seed, start and mode.
    scenario : Scenario
        Everything else.
    trajectory : Trajectory
        The reference.

    Returns
    -------
    result : SimResult
    metrics : Metrics
    """
    sim = dataclasses.replace(
        scenario.simulation, wind=run.wind, plant=run.plant, gusts=run.gusts, seed=run.seed,
        path_start_heading=(None if run.start_heading_deg is None
                            else math.radians(run.start_heading_deg)))
    return _run_case(scenario.with_(simulation=sim), trajectory, run.mode, run.start_position)


def _trajectory(data: dict[str, Any]) -> Trajectory:
    """The trajectory of ``data`` (:meth:`Trajectory.to_dict`), rebuilt once per process."""
    key = _digest({"k": np.asarray(data["knots"]), "c": np.asarray(data["coefficients"]),
                   "w": np.asarray(data["waypoint_times"])}, 32)
    traj = _TRAJ_CACHE.get(key)
    if traj is None:
        _TRAJ_CACHE.clear()
        # own, writeable, contiguous copies: Dask may hand over read-only buffers, which
        # SciPy's B-spline routines reject
        own = {k: (np.array(v, copy=True, order="C") if isinstance(v, np.ndarray) else v)
               for k, v in data.items()}
        traj = _TRAJ_CACHE[key] = Trajectory.from_dict(own)
    return traj


def _clip(text: str) -> str:
    """``text`` on one line, at most ``_MAX_ERROR_CHARS`` characters."""
    msg = " ".join(text.split())
    return msg if len(msg) <= _MAX_ERROR_CHARS else msg[: _MAX_ERROR_CHARS - 3] + "..."


def _one_line(e: BaseException) -> str:
    """``"Type: message"`` on one line, at most ``_MAX_ERROR_CHARS`` characters."""
    return _clip(f"{type(e).__name__}: {e}")


def replan_columns(attempts: list[dict[str, Any]] | None) -> dict[str, Any]:
    """The replanning columns (:data:`~flatmpc.sweep.REPLAN_COLUMNS`) of a run's attempts
    (:func:`~flatmpc.sim.runner.replan_attempts`); all ``None`` for a run without replanning."""
    if attempts is None:
        return {"replans_ok": None, "replans_rejected": None, "replan_rejection": None}
    rejected = [a for a in attempts if not a["ok"]]
    return {"replans_ok": len(attempts) - len(rejected), "replans_rejected": len(rejected),
            "replan_rejection": _clip(rejected[0]["reason"]) if rejected else None}


def execute(run: Run, scenario: Scenario, trajectory: dict[str, Any] | Trajectory) -> dict[str, Any]:
    """Fly one run and return its row of the runs table; never raises for a failed run.

    Parameters
    ----------
    run : Run
    scenario : Scenario
    trajectory : Trajectory or dict
        The reference, or its :meth:`~flatmpc.planning.trajectory.Trajectory.to_dict` (as shipped
        to workers; rebuilt once per process).

    Returns
    -------
    dict
        Column → value for every column of :data:`~flatmpc.sweep.COLUMNS` (the
        replanning ones from :func:`replan_columns`). An exception
        of the run (``Exception``, not ``KeyboardInterrupt``) gives ``status = "failed"``,
        the message in ``error`` and empty metrics.

    Notes
    -----
    BLAS is limited to one thread while flying.
    """
    from threadpoolctl import threadpool_limits

    t0, c0 = time.perf_counter(), time.thread_time()
    row: dict[str, Any] = {c: None for c in COLUMNS}
    row.update(run.params())
    try:
        traj = trajectory if isinstance(trajectory, Trajectory) else _trajectory(trajectory)
        with threadpool_limits(limits=1, user_api="blas"):
            res, met = fly(run, scenario, traj)
        row.update(met.to_dict())
        row.update(replan_columns(replan_attempts(res.meta)))
        row["status"], row["error"] = "ok", ""
    except Exception as e:  # noqa: BLE001 - a failed run is a result, not a crash
        row["status"], row["error"] = "failed", _one_line(e)
    row["run_wall_s"] = time.perf_counter() - t0
    row["run_cpu_s"] = time.thread_time() - c0
    return row
