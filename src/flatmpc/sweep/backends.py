"""Where the runs of a sweep are flown: this process, a local process pool, or Dask.

Back ends
    ``workers = 0``: this process (:func:`_serial`). Default: a
    :class:`concurrent.futures.ProcessPoolExecutor` of all cores (:func:`_local_pool`;
    ``forkserver`` start method: a script calling :func:`~flatmpc.sweep.run_sweep` needs
    the usual ``if __name__ == "__main__":`` guard). With a Dask scheduler address or
    ``distributed.Client`` (:func:`_dask`): the scenario and the reference are scattered
    to every worker once and each run is one ``client.submit`` task; the workers must
    import the same flatmpc. Every back end flies a run the same way
    (:func:`~flatmpc.sweep.flight.execute`, BLAS limited to one thread), so the metrics
    are identical (only the wall-time columns :data:`~flatmpc.sweep.TIMING_COLUMNS`
    differ).

Each back end is a generator of ``(run, outcome)`` pairs in the order runs finish:
``outcome`` is the run's row, or the exception that kept a worker from returning one
(an infrastructure error, not a failed run: failed runs are rows). The task functions
(:func:`_pool_task`, :func:`_dask_task`) are module-level, so workers import them by
name.
"""

from __future__ import annotations

import socket
from collections.abc import Iterator, Sequence
from typing import Any

from flatmpc.errors import SimulationError, SweepError
from flatmpc.settings.scenario import Scenario
from flatmpc.planning.trajectory import Trajectory
from flatmpc.sweep.flight import execute
from flatmpc.sweep.spec import Run

__all__: list[str] = []

#: What a worker needs besides the run: the scenario and the reference as a dict.
Payload = tuple[Scenario, dict[str, Any]]

#: A run's row, or the infrastructure error that lost it.
Outcome = dict[str, Any] | BaseException

_WORKER_PAYLOAD: Payload | None = None


def _init_worker(payload: Payload) -> None:
    """Pool initializer: keep the payload for the tasks of this worker process."""
    global _WORKER_PAYLOAD
    _WORKER_PAYLOAD = payload


def _pool_task(run: Run) -> dict[str, Any]:
    """Fly ``run`` in a pool worker on the payload of :func:`_init_worker`."""
    if _WORKER_PAYLOAD is None:  # pragma: no cover - initializer always ran
        raise SimulationError("worker started without its scenario and reference")
    return execute(run, *_WORKER_PAYLOAD)


def _dask_task(run: Run, payload: Payload) -> dict[str, Any]:
    """Fly ``run`` on a Dask worker on the scattered ``payload``."""
    return execute(run, *payload)


def _serial(runs: Sequence[Run], payload: Payload) -> Iterator[tuple[Run, Outcome]]:
    """Fly ``runs`` one after the other in this process."""
    scenario, data = payload
    traj = Trajectory.from_dict(data)
    for r in runs:
        yield r, execute(r, scenario, traj)


def _local_pool(runs: Sequence[Run], payload: Payload,
                workers: int) -> Iterator[tuple[Run, Outcome]]:
    """Fly ``runs`` on ``workers`` local processes.

    Raises
    ------
    SimulationError
        If a worker process dies (the runs yielded so far are kept by the caller).
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    # forkserver: workers fork from a clean server process that imported flatmpc once
    # (fork from a threaded parent, e.g. one holding a Dask client, can deadlock)
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload([__name__, execute.__module__, "flatmpc.sim.runner", "flatmpc.control.mpc",
                                "flatmpc.sim.metrics"])
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                             initargs=(payload,))
    try:
        futs = {ex.submit(_pool_task, r): r for r in runs}
        for f in as_completed(futs):
            try:
                yield futs[f], f.result()
            except BrokenProcessPool as e:
                raise SimulationError(f"a worker process died ({e}); the finished runs are saved, "
                                      f"start the sweep again to fly the others") from None
            except Exception as e:  # noqa: BLE001 - e.g. a run that cannot be pickled
                yield futs[f], e
    finally:
        ex.shutdown(wait=False, cancel_futures=True)


def check_scheduler(scheduler: Any, timeout_s: float = 3.0) -> None:
    """Fail fast, before any output is written, if the Dask scheduler cannot be used.

    ``scheduler`` is an address (``tcp://host:port`` or ``host:port``; a TCP connection is
    opened and closed within ``timeout_s``) or a ``distributed.Client`` (accepted as is).

    Raises
    ------
    SweepError
        With ``field = "scheduler"``: Dask distributed is not installed, the address is
        malformed, or nothing answers there.
    """
    try:
        from distributed import Client
    except ImportError:
        raise SweepError("scheduler", "Dask distributed is not installed "
                                      "(pip install 'flatmpc[cluster]')") from None
    if isinstance(scheduler, Client):
        return
    addr = str(scheduler)
    hostport = addr.split("://", 1)[1] if "://" in addr else addr
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise SweepError("scheduler", f"expected an address tcp://HOST:PORT, got {addr!r}")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as e:
        raise SweepError("scheduler", f"cannot connect to {addr!r} ({e})") from None


def _dask(runs: Sequence[Run], payload: Payload, scheduler: Any,
          info: dict[str, Any]) -> Iterator[tuple[Run, Outcome]]:
    """Fly ``runs`` on a Dask cluster; sets ``info["workers"]`` to its worker count.

    Parameters
    ----------
    runs : sequence of Run
    payload : tuple
        Scattered to every worker once.
    scheduler : str or distributed.Client
        A scheduler address (a client is opened and closed here) or a client (left open).
    info : dict
        Receives ``"workers"``.

    Raises
    ------
    SweepError
        With ``field = "scheduler"``, if Dask distributed is not installed or the
        scheduler cannot be reached.
    """
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise SweepError("scheduler", "Dask distributed is not installed "
                                      "(pip install 'flatmpc[cluster]')") from None
    own = not isinstance(scheduler, Client)
    if own:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as e:
            raise SweepError("scheduler", f"cannot connect to {scheduler!r} ({e})") from None
    else:
        client = scheduler
    futs: list[Any] = []
    try:
        info["workers"] = len(client.scheduler_info().get("workers", {}))
        data = client.scatter(payload, broadcast=True, hash=False)
        futs = [client.submit(_dask_task, r, data, pure=False) for r in runs]
        by_key = {f.key: r for f, r in zip(futs, runs)}
        for f in as_completed(futs):
            r = by_key[f.key]
            if f.status == "finished":
                yield r, f.result()
            else:
                yield r, f.exception()
            f.release()
    finally:
        if futs:
            client.cancel([f for f in futs if not f.done()])
        if own:
            client.close()
