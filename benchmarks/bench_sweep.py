"""Sweep throughput: runs per second in this process, with 1 and 2 local workers, and on a
Dask ``LocalCluster`` of 2 single-threaded worker processes.

Run: ``python benchmarks/bench_sweep.py [--duration S] [--starts N] [--repeat R]``. The
sweep is the paper scenario, tracking mode, 3-DOF plant, winds ``0:6:3`` from
``0:360:90`` (9 winds) times ``N`` starts of ``--starts grid`` (default 2: 18 runs), each
flight cut to ``S`` seconds (default 10). Every back end flies the same runs into a fresh
directory; the wall time includes starting the workers (the local pool) but not starting
the cluster (reported apart: it is paid once per cluster, not per sweep). Prints the best
of ``R`` repetitions, the mean wall time of one run inside its worker (it grows when the
cores are shared) and the load average, since on a shared machine other processes take
cores. Checks that every back end produced the same metrics. No assertion on speed.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

from flatmpc import sweep as S
from flatmpc.planning.planner import plan
from flatmpc.formats.scenario_file import load_scenario


def timed(spec, traj, out: Path, **kw) -> tuple[float, list[dict]]:
    shutil.rmtree(out, ignore_errors=True)
    t = time.perf_counter()
    res = S.run_sweep(spec, out, trajectory=traj, **kw)
    wall = time.perf_counter() - t
    if res.failed or res.lost or res.ran != spec.n_runs:
        raise SystemExit(f"benchmark sweep incomplete: {res}")
    return wall, S.read_runs(out / "runs.csv")


def metrics_of(rows: list[dict]) -> dict:
    """Rows by run id without the wall-time columns; NaN as a string so that it equals itself."""
    def same(v):
        return "nan" if isinstance(v, float) and math.isnan(v) else v

    return {r["run_id"]: {c: same(r[c]) for c in S.COLUMNS if c not in S.TIMING_COLUMNS}
            for r in rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=10.0, help="flight length [s]")
    ap.add_argument("--starts", type=int, default=2, help="starts of the grid used (1-5)")
    ap.add_argument("--repeat", type=int, default=1, help="repetitions (best is printed)")
    args = ap.parse_args()
    sc = load_scenario("paper")
    with threadpool_limits(limits=1, user_api="blas"):
        spec = S.SweepSpec(sc, modes=("tracking",), wind_speeds=S.parse_grid("0:6:3"),
                           wind_from_deg=S.parse_directions("0:360:90"),
                           starts=S.grid_starts()[: args.starts], duration_s=args.duration)
        traj = S.truncate_reference(plan(sc.mission, sc.limits, sc.planner).trajectory,
                                    args.duration)
        n = spec.n_runs
        tmp = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
        print(f"{n} runs of {args.duration:g} s flights (paper, tracking, 3dof); "
              f"{os.cpu_count()} cores; load average {os.getloadavg()[0]:.2f} before")
        results: dict[str, tuple[float, list[dict]]] = {}
        cases = [("this process (workers=0)", {"workers": 0}),
                 ("local pool, 1 worker", {"workers": 1}),
                 ("local pool, 2 workers", {"workers": 2})]
        for name, kw in cases:
            best = min((timed(spec, traj, tmp / "run", **kw) for _ in range(args.repeat)),
                       key=lambda x: x[0])
            results[name] = best
        import distributed

        t = time.perf_counter()
        with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                      dashboard_address=None) as cluster, \
                distributed.Client(cluster) as client:
            up = time.perf_counter() - t
            name = "Dask LocalCluster, 2 workers"
            results[name] = min((timed(spec, traj, tmp / "run", scheduler=client)
                                 for _ in range(args.repeat)), key=lambda x: x[0])
        shutil.rmtree(tmp, ignore_errors=True)
    base = results["local pool, 1 worker"][0]
    pool2 = results["local pool, 2 workers"][0]
    print(f"{'back end':<30} {'wall [s]':>9} {'runs/s':>8} {'vs 1 worker':>12} "
          f"{'run wall [s]':>13} {'run CPU [s]':>12} {'CPU/wall':>9}")
    for name, (wall, rows) in results.items():
        per_run = statistics.mean(r["run_wall_s"] for r in rows)
        cpu = statistics.mean(r["run_cpu_s"] for r in rows)
        print(f"{name:<30} {wall:9.2f} {n / wall:8.2f} {base / wall:11.2f}x {per_run:13.2f} "
              f"{cpu:12.2f} {cpu / per_run:9.2f}")
    print("(run wall/CPU: mean per run inside its worker; CPU/wall below 1 means the worker "
          "waited for a core other processes held)")
    dask = results["Dask LocalCluster, 2 workers"][0]
    print(f"Dask overhead against the 2-worker pool: {dask - pool2:+.2f} s "
          f"({100 * (dask / pool2 - 1):+.0f} %), {(dask - pool2) / n * 1e3:+.0f} ms per run; "
          f"cluster start {up:.2f} s (not included)")
    ref = metrics_of(results["this process (workers=0)"][1])
    diffs = [(name, rid, c) for name, (_, rows) in results.items()
             for rid, row in metrics_of(rows).items() for c, v in row.items() if v != ref[rid][c]]
    print(f"identical metrics on every back end: {not diffs}; load average "
          f"{os.getloadavg()[0]:.2f} after")
    for name, rid, c in diffs[:10]:
        print(f"  differs: {name}, run {rid}, {c}")


if __name__ == "__main__":
    main()
