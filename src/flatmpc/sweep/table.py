"""The runs table ``DIR/runs.csv``: one row per finished run, resumable.

Runs table
    One row per run, the columns :data:`COLUMNS`: the run's parameters
    (:data:`PARAM_COLUMNS`), ``status`` (``"ok"`` or ``"failed"``), ``error`` (the
    exception of a failed run, one line), the metrics of :mod:`flatmpc.sim.metrics`
    (``waypoint_miss_m`` as a JSON list), the replanning columns (:data:`REPLAN_COLUMNS`),
    ``run_wall_s`` and ``run_cpu_s`` (wall and CPU time of building the controller and
    flying; CPU below wall means the core was shared). Floats are written exactly
    (``repr``), an empty field is a missing value, booleans are ``true``/``false``; one
    physical line per row. Every row is written
    with one ``write``, then flushed and ``fsync``-ed, so an interrupted sweep leaves at
    most one torn last line: :class:`RunTable` drops it on opening, and a sweep started
    again skips the run ids already in the table.

Every error is a :class:`~flatmpc.errors.SweepError` with ``field = "runs_table"``.
"""

from __future__ import annotations

import csv
import io as _io
import json
import os
from collections.abc import Iterable
from dataclasses import fields
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from flatmpc.errors import SweepError
from flatmpc.sim.metrics import Metrics

if TYPE_CHECKING:
    from flatmpc.sweep.spec import Run

__all__ = ["PARAM_COLUMNS", "METRIC_COLUMNS", "REPLAN_COLUMNS", "COLUMNS", "TIMING_COLUMNS",
           "RunTable", "read_runs", "select_rows"]

#: Parameter columns of the runs table (``start_*`` empty for ``ref``; ``duration_s``
#: empty for the whole reference).
PARAM_COLUMNS = ("run_id", "scenario", "scenario_digest", "mode", "plant", "wind_speed_mps",
                 "wind_from_deg", "gusts", "seed", "start", "start_x_m", "start_y_m",
                 "start_z_m", "start_heading_deg", "duration_s")

#: Metric columns, the fields of :class:`flatmpc.sim.metrics.Metrics`.
METRIC_COLUMNS = tuple(f.name for f in fields(Metrics))

#: Replanning columns, empty unless the scenario replans (``[[events]]`` or a
#: ``[moving_target]``): ``replans_ok`` and ``replans_rejected`` count the attempts
#: (:func:`flatmpc.sim.runner.replan_attempts`) that found a verified trajectory and that
#: the planner rejected, ``replan_rejection`` is the reason of the first rejected one
#: (one line; empty if none was rejected).
REPLAN_COLUMNS = ("replans_ok", "replans_rejected", "replan_rejection")

#: Every column of the runs table, in order.
COLUMNS = (PARAM_COLUMNS + ("status", "error") + METRIC_COLUMNS + REPLAN_COLUMNS
           + ("run_wall_s", "run_cpu_s"))

#: Columns that measure wall time (they differ between two runs of the same parameters).
TIMING_COLUMNS = ("solve_ms_median", "solve_ms_p99", "wall_s", "run_wall_s", "run_cpu_s")

_FIELD = "runs_table"

#: Text columns written on one line (whitespace runs, newlines included, become a space).
_ONE_LINE = ("error", "replan_rejection")

_TYPES: dict[str, str] = {
    "run_id": "str", "scenario": "str", "scenario_digest": "str", "mode": "str",
    "plant": "str", "wind_speed_mps": "float", "wind_from_deg": "float", "gusts": "str",
    "seed": "int", "start": "str", "start_x_m": "float", "start_y_m": "float",
    "start_z_m": "float", "start_heading_deg": "float", "duration_s": "float",
    "status": "str", "error": "str", "run_wall_s": "float", "run_cpu_s": "float",
    "replans_ok": "int", "replans_rejected": "int", "replan_rejection": "str",
}
for _f in fields(Metrics):
    _TYPES[_f.name] = {"bool": "bool", "str": "str", "int": "int", "float": "float"}.get(
        str(_f.type), "json")


def _fmt(col: str, v: Any) -> str:
    """The CSV cell of value ``v`` in column ``col``."""
    if v is None:
        return ""
    kind = _TYPES[col]
    if kind == "float":
        return repr(float(v))
    if kind == "int":
        return str(int(v))
    if kind == "bool":
        return "true" if v else "false"
    if kind == "json":
        return json.dumps(v, separators=(",", ":"))
    return " ".join(str(v).split()) if col in _ONE_LINE else str(v)


def _parse(col: str, s: str) -> Any:
    """The value of CSV cell ``s`` in column ``col`` (``ValueError`` if malformed)."""
    kind = _TYPES.get(col, "str")
    if kind == "str":
        return s if s or col == "error" else None
    if s == "":
        return None
    if kind == "float":
        return float(s)
    if kind == "int":
        return int(s)
    if kind == "bool":
        if s not in ("true", "false"):
            raise ValueError(f"{col}: expected true or false, got {s!r}")
        return s == "true"
    return json.loads(s)


class RunTable:
    """``runs.csv`` opened for appending: reads what is there, drops a torn tail, appends.

    Opening takes an exclusive lock (``fcntl.flock``), so two sweeps cannot write the
    same table; it reads the existing rows (:attr:`rows`), and rewrites the file
    atomically without the rows that cannot be trusted: a torn last line (the file does
    not end with a newline), a line that does not parse, or, with ``drop_failed``, the
    failed runs (to retry them). :meth:`append` writes one complete line, flushes and
    ``fsync``-s.

    Parameters
    ----------
    path : path
        The CSV file (created with its header if missing).
    drop_failed : bool
        Remove failed rows on opening (their runs are then flown again).

    Attributes
    ----------
    path : Path
        The CSV file.
    rows : list of dict
        The rows read on opening and those appended since (typed values).
    dropped : int
        Lines removed on opening (torn, unreadable or, with ``drop_failed``, failed).

    Raises
    ------
    SweepError
        With ``field = "runs_table"``, if the file's header is not :data:`COLUMNS`
        (written by another version), or another sweep holds the file.
    """

    def __init__(self, path: str | os.PathLike[str], *, drop_failed: bool = False) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.dropped = 0
        self._f: IO[str] = open(self.path, "a+", encoding="utf-8", newline="")
        try:
            self._lock()
            self.rows = self._load(drop_failed)
        except BaseException:
            self._f.close()
            raise

    def _lock(self) -> None:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            return
        try:
            fcntl.flock(self._f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise SweepError(_FIELD, f"{self.path} is being written by another sweep") from None

    def _load(self, drop_failed: bool) -> list[dict[str, Any]]:
        self._f.seek(0)
        text = self._f.read()
        lines = text.split("\n")
        torn = lines.pop()          # "" when the file ends with a newline
        header = ",".join(COLUMNS)
        rows: list[dict[str, Any]] = []
        keep: list[str] = []
        bad = 1 if torn else 0
        if lines:
            if lines[0] != header:
                raise SweepError(_FIELD, f"{self.path} has other columns than this version of "
                                         f"flatmpc writes; use another output directory")
            for line in lines[1:]:
                try:
                    vals = next(csv.reader([line]))
                    if len(vals) != len(COLUMNS):
                        raise ValueError("field count")
                    row = {c: _parse(c, v) for c, v in zip(COLUMNS, vals)}
                    if row["status"] not in ("ok", "failed") or len(row["run_id"]) != 16:
                        raise ValueError("status or run id")
                except (ValueError, StopIteration, csv.Error):
                    bad += 1
                    continue
                if drop_failed and row["status"] == "failed":
                    bad += 1
                    continue
                rows.append(row)
                keep.append(line)
        elif torn:
            bad = 1   # a torn header: start afresh
        if bad or not lines:
            self._rewrite([header] + keep)
        self.dropped = bad
        return rows

    def _rewrite(self, lines: list[str]) -> None:
        from flatmpc.formats.results import atomic_write

        with atomic_write(self.path, "w") as f:
            f.write("".join(line + "\n" for line in lines))
        # the lock is on the old inode: reopen the new file and lock it
        self._f.close()
        self._f = open(self.path, "a", encoding="utf-8", newline="")
        self._lock()

    @property
    def done(self) -> set[str]:
        """Run ids in the table."""
        return {r["run_id"] for r in self.rows}

    def append(self, row: dict[str, Any]) -> None:
        """Write ``row`` (column → value; a missing column is empty) as one line, then
        flush and ``fsync``."""
        buf = _io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow([_fmt(c, row.get(c)) for c in COLUMNS])
        self._f.write(buf.getvalue())
        self._f.flush()
        os.fsync(self._f.fileno())
        self.rows.append(row)

    def close(self) -> None:
        """Close the file (releases the lock)."""
        self._f.close()

    def __enter__(self) -> RunTable:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_runs(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Rows of a runs table; a torn last line is ignored and the file left untouched.

    Parameters
    ----------
    path : path
        The CSV file.

    Returns
    -------
    list of dict
        One dict per row, column → typed value (``None`` for an empty cell).

    Raises
    ------
    SweepError
        With ``field = "runs_table"``, if the file cannot be read or its header is not
        :data:`COLUMNS`.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise SweepError(_FIELD, f"{p}: cannot read the file ({e.strerror})") from None
    lines = text.split("\n")[:-1]
    if not lines or lines[0] != ",".join(COLUMNS):
        raise SweepError(_FIELD, f"{p}: not a flatmpc runs table of this version (header differs)")
    out = []
    for line in lines[1:]:
        try:
            vals = next(csv.reader([line]))
            if len(vals) == len(COLUMNS):
                out.append({c: _parse(c, v) for c, v in zip(COLUMNS, vals)})
        except (ValueError, StopIteration, csv.Error):
            continue
    return out


def select_rows(rows: Iterable[dict[str, Any]], runs: Iterable[Run]) -> list[dict[str, Any]]:
    """The rows of ``runs``, in the order of ``runs``.

    Parameters
    ----------
    rows : iterable of dict
        Rows of a runs table (of any sweeps).
    runs : iterable of Run

    Returns
    -------
    list of dict
        The last row of each run id of ``runs``; runs without a row are left out.
    """
    by_id = {r["run_id"]: r for r in rows}
    return [by_id[r.run_id] for r in runs if r.run_id in by_id]
