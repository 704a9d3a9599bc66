"""``flatmpc sweep``: fly a scenario over grids of modes, winds, gusts, seeds and starts.

Plans the reference once, flies every combination in parallel (local processes, or a
Dask cluster with ``--scheduler``), appends one row per run to ``DIR/runs.csv`` as runs
finish, shows progress on stderr, then writes ``DIR/report.md`` with its figures.
Started again with the same ``--out``, it skips the runs already in the table. Grid
syntax, collapsing rules, start files and the table format: :mod:`flatmpc.sweep`.
"""

from __future__ import annotations

import argparse
import dataclasses
import contextlib
import shlex
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from flatmpc.errors import SweepError

__all__ = ["add_parser", "run", "ProgressLine", "OPTIONS"]

#: Field of a :class:`~flatmpc.errors.SweepError` (the library's name of a setting) →
#: the option that sets it.
OPTIONS = {
    "modes": "--modes",
    "plant": "--plant",
    "wind_speeds": "--wind-speed",
    "wind_from_deg": "--wind-from",
    "gusts": "--gusts",
    "seeds": "--seeds",
    "starts": "--starts",
    "duration_s": "--duration",
    "workers": "--workers",
    "scheduler": "--scheduler",
    "runs_table": "--out",
}


def add_parser(sub: argparse._SubParsersAction) -> None:
    from flatmpc.commands import add_plant_arguments, add_profile_argument

    from flatmpc.control.modes import MODE_NAMES

    p = sub.add_parser(
        "sweep", help="fly many winds, gusts, seeds and starts; table + report",
        description="Fly SCENARIO over every combination of the given modes, wind speeds and "
                    "directions, gust presets, seeds and starts; write DIR/runs.csv (one row per "
                    "run, resumable) and DIR/report.md. A grid is a comma list of numbers and "
                    "start:stop:step ranges (stop included when on the grid), e.g. 0:10:2 or "
                    "0,3,5.5.")
    p.add_argument("scenario", nargs="?", default="paper",
                   help="TOML file, mission file (.plan, .waypoints, .txt) or built-in name "
                        "(default: paper)")
    add_profile_argument(p)
    p.add_argument("--modes", default="tracking",
                   help=f"comma list of controllers from {', '.join(MODE_NAMES)} "
                        "(default: tracking)")
    add_plant_arguments(p, "simulation plant (default: the scenario's)")
    p.add_argument("--wind-speed", default="0", metavar="GRID",
                   help="steady wind speeds [m/s] (default: 0)")
    p.add_argument("--wind-from", default="0", metavar="GRID",
                   help="directions the wind blows FROM [deg, clockwise from north], modulo 360; "
                        "a wind speed of 0 is flown once (default: 0)")
    p.add_argument("--gusts", default="none",
                   help="comma list of Dryden presets none, light, moderate; other than none "
                        "needs --plant 6dof or jsbsim (default: none)")
    p.add_argument("--seeds", type=int, default=1,
                   help="gust realisations per gusty case, seeds s0, s0+1, ... from the "
                        "scenario's seed (gusts 'none' is flown once; default: 1)")
    p.add_argument("--starts", default="ref", metavar="ref|grid|FILE",
                   help="'ref' (on the reference start, crabbed into the wind), 'grid' (ref and "
                        "25 m ahead, behind, left and right of it) or a CSV (x,y[,z][,heading_deg]"
                        "[,name]) or TOML ([[start]] position=[x,y,z]) file (default: ref)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="fly only the first S seconds of the reference, its end point then "
                        "being the last waypoint (quick sweeps; default: the whole mission)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: all cores; 0: in this process)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="submit the runs to this Dask distributed scheduler (e.g. "
                        "tcp://host:8786) instead of local processes")
    p.add_argument("--retry-failed", action="store_true",
                   help="fly again the runs recorded as failed")
    p.add_argument("--no-report", action="store_true", help="write the table only")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--out", metavar="DIR", required=True, help="output directory")
    p.set_defaults(func=run)


def _clock(s: float) -> str:
    s = max(0, round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


class ProgressLine:
    """Progress on a stream: one ``\\r``-rewritten line on a terminal, else a line every
    ``every_s`` seconds and at the end.

    ``[#####.....] 120/400 runs (30 %), 2 failed, 0:01:23 elapsed, ~0:03:14 left``
    """

    def __init__(self, stream: IO[str] | None = None, every_s: float = 10.0, width: int = 24) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every_s = every_s
        self.width = width
        self._last = -1e9
        self._open = False

    def __call__(self, p: Any) -> None:
        frac = p.done / p.total if p.total else 1.0
        fill = round(self.width * frac)
        left = "?" if p.eta_s is None else "~" + _clock(p.eta_s)
        text = (f"[{'#' * fill}{'.' * (self.width - fill)}] {p.done}/{p.total} runs "
                f"({100 * frac:.0f} %), {p.failed} failed"
                + (f", {p.lost} lost" if p.lost else "")
                + f", {_clock(p.elapsed_s)} elapsed, {left} left")
        finished = p.done + p.lost >= p.total
        if self.tty:
            self.stream.write("\r" + text + "\x1b[K")
            self._open = True
            if finished:
                self.close()
        elif finished or time.monotonic() - self._last >= self.every_s:
            self.stream.write(text + "\n")
            self._last = time.monotonic()
        self.stream.flush()

    def close(self) -> None:
        """End the ``\\r`` line (terminal only)."""
        if self._open:
            self.stream.write("\n")
            self.stream.flush()
            self._open = False


@contextlib.contextmanager
def named_options() -> Iterator[None]:
    """Re-raise a :class:`~flatmpc.errors.SweepError` worded with the option of its field.

    ``wind_speeds: expected ...`` becomes ``--wind-speed: expected ...`` (same class and
    ``field``); an error of a field no option sets (see :data:`OPTIONS`) passes unchanged.
    """
    try:
        yield
    except SweepError as e:
        option = OPTIONS.get(e.field)
        if option is None:
            raise
        raise SweepError(e.field, e.detail, option) from None


def build_spec(args: argparse.Namespace) -> Any:
    """The :class:`~flatmpc.sweep.SweepSpec` of the parsed options.

    Errors are :class:`~flatmpc.errors.SweepError` naming the library's field; run this
    inside :func:`named_options` to have them name the option.
    """
    from flatmpc.control.modes import MODE_NAMES
    from flatmpc.formats.scenario_file import load_scenario
    from flatmpc.sweep import (
        GUST_PRESETS,
        SweepSpec,
        parse_directions,
        parse_grid,
        parse_names,
        parse_starts,
    )

    from flatmpc.commands import plant_settings, print_warnings

    sc = load_scenario(args.scenario, args.profile)
    if args.aircraft is not None:
        sc = dataclasses.replace(sc, simulation=plant_settings(sc.simulation, args))
    print_warnings("sweep", sc)
    return SweepSpec(
        scenario=sc,
        modes=parse_names(args.modes, "modes", MODE_NAMES),
        plant=args.plant or sc.simulation.plant,
        wind_speeds=parse_grid(args.wind_speed, "wind_speeds"),
        wind_from_deg=parse_directions(args.wind_from, "wind_from_deg"),
        gusts=parse_names(args.gusts, "gusts", GUST_PRESETS),
        seeds=args.seeds,
        starts=parse_starts(args.starts, float(sc.mission.start[2])),
        duration_s=args.duration,
    )


def run(args: argparse.Namespace) -> int:
    """Run ``flatmpc sweep``; errors of the sweep name the option at fault."""
    with named_options():
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    from flatmpc.errors import ScenarioError
    from flatmpc.formats.results import save_trajectory, write_json
    from flatmpc.sweep import plan_reference, run_sweep

    if args.workers is not None and args.workers < 0:
        raise ScenarioError(f"--workers: expected an integer >= 0, got {args.workers}")
    if args.workers is not None and args.scheduler is not None:
        raise ScenarioError("--workers: local workers and --scheduler exclude each other")
    spec = build_spec(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    command = "flatmpc sweep " + " ".join(shlex.quote(a) for a in sys.argv[2:]) \
        if len(sys.argv) > 1 and sys.argv[1] == "sweep" else None
    t0 = time.perf_counter()
    traj = plan_reference(spec)
    save_trajectory(out / "reference.npz", traj)
    write_json(out / "sweep.json", {**spec.describe(), "command": command})
    where = f"Dask scheduler {args.scheduler}" if args.scheduler else (
        "this process" if args.workers == 0 else f"{args.workers or 'all'} local workers")
    print(f"sweep {spec.scenario.name}: {spec.n_runs} runs ({', '.join(spec.modes)}; "
          f"{spec.plant}) on {where}; reference planned in {time.perf_counter() - t0:.1f} s",
          file=sys.stderr)
    bar = None if args.quiet else ProgressLine()
    try:
        res = run_sweep(spec, out, trajectory=traj, workers=args.workers,
                        scheduler=args.scheduler, retry_failed=args.retry_failed, progress=bar)
    finally:
        if bar is not None:
            bar.close()
    rate = res.ran / res.wall_s if res.wall_s > 0 else 0.0
    print(f"sweep {spec.scenario.name}: {res.total} runs: {res.skipped} already done, {res.ran} "
          f"flown in {res.wall_s:.1f} s ({rate:.2f} runs/s, {res.backend}"
          f"{'' if res.backend == 'serial' else f', {res.workers} workers'}), {res.failed} failed"
          + (f", {res.lost} lost" if res.lost else "") + f" -> {res.path}")
    for e in res.lost_errors:
        print(f"  lost: {e}", file=sys.stderr)
    if not args.no_report:
        from flatmpc.sweep.report import write_report

        rep = write_report(out, spec, traj, command=command)
        print(f"wrote {rep} and its figures")
    if res.lost:
        print(f"flatmpc sweep: {res.lost} runs were lost to worker errors; start the same "
              f"command again to fly them", file=sys.stderr)
        return 1
    return 0
