"""A whole sweep: fly every run not yet in the table, append rows, report progress."""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flatmpc.errors import SweepError
from flatmpc.planning.trajectory import Trajectory
from flatmpc.sweep.backends import _dask, _local_pool, _serial, check_scheduler
from flatmpc.sweep.flight import _one_line
from flatmpc.sweep.spec import SweepSpec, expand_runs, plan_reference
from flatmpc.sweep.table import RunTable

__all__ = ["SweepProgress", "SweepOutcome", "default_workers", "run_sweep"]

_MAX_LOST_ERRORS = 5           # infrastructure errors kept in SweepOutcome.lost_errors


@dataclass(frozen=True)
class SweepProgress:
    """State of a running sweep, passed to the progress callback after every run.

    Attributes
    ----------
    total : int
        Runs of the sweep.
    done : int
        Runs in the table (including those done before this start).
    failed : int
        Failed runs among ``done``.
    lost : int
        Runs whose worker raised an infrastructure error (not recorded, retried on restart).
    skipped : int
        Runs found done when the sweep started.
    elapsed_s : float
        Wall time since this start [s].
    eta_s : float or None
        Estimated time left [s] (from this start's rate); ``None`` before the first run.
    """

    total: int
    done: int
    failed: int
    lost: int
    skipped: int
    elapsed_s: float
    eta_s: float | None


@dataclass(frozen=True)
class SweepOutcome:
    """Summary of :func:`run_sweep`.

    Attributes
    ----------
    path : Path
        The runs table.
    total, skipped, ran, failed, lost : int
        Runs of the sweep; found done; flown now; failed (of all in the table); lost
        (worker errors, not recorded).
    wall_s : float
        Wall time of this start [s].
    backend : str
        ``"serial"``, ``"pool"`` or ``"dask"``.
    workers : int
        Local worker processes (0 for serial, the cluster's worker count for Dask).
    lost_errors : tuple of str
        The first few infrastructure errors.
    """

    path: Path
    total: int
    skipped: int
    ran: int
    failed: int
    lost: int
    wall_s: float
    backend: str
    workers: int
    lost_errors: tuple[str, ...] = ()


def default_workers() -> int:
    """All cores available to this process.

    Returns
    -------
    int
        The size of the CPU affinity set (Linux), else the CPU count.
    """
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def run_sweep(spec: SweepSpec, out_dir: str | os.PathLike[str], *,
              trajectory: Trajectory | None = None, workers: int | None = None,
              scheduler: Any = None, retry_failed: bool = False,
              progress: Callable[[SweepProgress], None] | None = None) -> SweepOutcome:
    """Fly every run of ``spec`` not yet in ``out_dir/runs.csv``, appending rows as runs finish.

    Parameters
    ----------
    spec : SweepSpec
    out_dir : path
        Directory of the runs table (created if missing).
    trajectory : Trajectory, optional
        The reference (already cut to ``spec.duration_s``); default
        :func:`~flatmpc.sweep.plan_reference`. Planned once, shipped to the workers as
        :meth:`~flatmpc.planning.trajectory.Trajectory.to_dict`.
    workers : int, optional
        Local worker processes (default all cores); 0 flies the runs in this process.
    scheduler : str or distributed.Client, optional
        Submit the runs to this Dask scheduler address (or client) instead of the local
        pool; the scenario and reference are scattered to every worker once.
    retry_failed : bool
        Fly again the runs recorded as failed.
    progress : callable, optional
        Called with a :class:`SweepProgress` at the start and after every run.

    Returns
    -------
    SweepOutcome

    Raises
    ------
    SweepError
        ``field = "workers"``: not an integer >= 0; ``"trajectory"``: longer than
        ``spec.duration_s``; ``"scheduler"``: Dask missing or the scheduler unreachable;
        ``"runs_table"``: a table of another version, or held by another sweep.
    SimulationError
        If a local worker process dies (the finished runs are kept).
    """
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 0):
        raise SweepError("workers", f"expected an integer >= 0, got {workers!r}")
    t_start = time.perf_counter()
    traj = plan_reference(spec) if trajectory is None else trajectory
    if spec.duration_s is not None and traj.duration > spec.duration_s + 1e-6:
        raise SweepError("trajectory", f"{traj.duration:.1f} s long but the sweep flies "
                                       f"{spec.duration_s:g} s; pass "
                                       f"truncate_reference(trajectory, {spec.duration_s:g})")
    runs = expand_runs(spec, traj)
    ids = {r.run_id for r in runs}
    payload = (spec.scenario, traj.to_dict())
    if scheduler is not None:
        check_scheduler(scheduler)          # before anything is written to out_dir
    table = RunTable(Path(out_dir) / "runs.csv", drop_failed=retry_failed)
    with table:
        done_ids = table.done & ids
        failed = sum(1 for r in table.rows if r["run_id"] in ids and r["status"] == "failed")
        todo = [r for r in runs if r.run_id not in done_ids]
        skipped = len(runs) - len(todo)
        n_done, lost, lost_errors = skipped, 0, []

        def report() -> None:
            if progress is None:
                return
            el = time.perf_counter() - t_start
            now = n_done - skipped + lost
            eta = None if now == 0 else el / now * (len(todo) - now)
            progress(SweepProgress(len(runs), n_done, failed, lost, skipped, el, eta))

        report()
        info: dict[str, Any] = {}
        if scheduler is not None:
            backend, nw = "dask", 0
            source = _dask(todo, payload, scheduler, info)
        elif workers == 0 or not todo:
            backend, nw = "serial", 0
            source = _serial(todo, payload)
        else:
            backend, nw = "pool", min(workers or default_workers(), len(todo))
            source = _local_pool(todo, payload, nw)
        with contextlib.closing(source):
            for run, out in source:
                if isinstance(out, BaseException):
                    lost += 1
                    if len(lost_errors) < _MAX_LOST_ERRORS:
                        lost_errors.append(f"{run.run_id}: {_one_line(out)}")
                else:
                    table.append(out)
                    n_done += 1
                    failed += out["status"] == "failed"
                report()
        nw = info.get("workers", nw)
    return SweepOutcome(table.path, len(runs), skipped, n_done - skipped, failed, lost,
                        time.perf_counter() - t_start, backend, nw, tuple(lost_errors))
