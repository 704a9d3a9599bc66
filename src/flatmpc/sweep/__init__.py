"""Campaigns: one closed-loop flight per combination of mode, wind, gusts, seed and start.

A :class:`SweepSpec` names the scenario and the values of every swept parameter;
:func:`expand_runs` turns it into :class:`Run` objects, each with a stable
:attr:`Run.run_id`; :func:`run_sweep` flies them in parallel (a local process pool, or
a Dask distributed cluster) and appends one row per finished run to ``DIR/runs.csv``.
The numerical core: no printing, no plotting (see :mod:`flatmpc.commands.sweep` and
:mod:`flatmpc.sweep.report`).

One concept per module, each documenting its part:

:mod:`~flatmpc.sweep.grid`
    Grid syntax of swept values (``0:10:2,15``), wind directions modulo 360, name lists.
:mod:`~flatmpc.sweep.starts`
    Initial conditions: ``ref``, the ``grid`` of starts around it, start files.
:mod:`~flatmpc.sweep.spec`
    :class:`SweepSpec` (what varies and what collapses: a calm wind is flown once, gust
    presets ``"none"`` once), :class:`Run` and its id, the reference cut short for
    quick sweeps.
:mod:`~flatmpc.sweep.table`
    The resumable runs table ``DIR/runs.csv``.
:mod:`~flatmpc.sweep.flight`
    One run flown, and turned into its row.
:mod:`~flatmpc.sweep.backends`
    This process, a local process pool, or a Dask cluster.
:mod:`~flatmpc.sweep.orchestrate`
    :func:`run_sweep`: the runs not yet in the table, flown and appended, with progress.

Errors are :class:`~flatmpc.errors.SweepError` (a :class:`~flatmpc.errors.ScenarioError`)
with a ``field`` naming the setting at fault as the library names it (a field of
:class:`SweepSpec`, a parameter of :func:`run_sweep`, or ``"runs_table"``); a front end
maps the field to its own name for it (the CLI: to its option).
"""

from __future__ import annotations

from flatmpc.sweep.flight import execute, fly, replan_columns
from flatmpc.sweep.grid import GUST_PRESETS, parse_directions, parse_grid, parse_names
from flatmpc.sweep.orchestrate import SweepOutcome, SweepProgress, default_workers, run_sweep
from flatmpc.sweep.spec import Run, SweepSpec, expand_runs, plan_reference, scenario_digest, truncate_reference
from flatmpc.sweep.starts import GRID_OFFSETS, Start, grid_starts, load_starts, parse_starts
from flatmpc.sweep.table import (
    COLUMNS,
    METRIC_COLUMNS,
    PARAM_COLUMNS,
    REPLAN_COLUMNS,
    TIMING_COLUMNS,
    RunTable,
    read_runs,
    select_rows,
)

__all__ = [
    "GUST_PRESETS", "GRID_OFFSETS", "PARAM_COLUMNS", "METRIC_COLUMNS", "REPLAN_COLUMNS", "COLUMNS",
    "TIMING_COLUMNS", "Start", "Run", "SweepSpec", "SweepProgress", "SweepOutcome",
    "RunTable", "parse_grid", "parse_directions", "parse_names", "parse_starts",
    "grid_starts", "load_starts", "scenario_digest", "truncate_reference",
    "plan_reference", "expand_runs", "fly", "execute", "replan_columns", "run_sweep", "read_runs",
    "select_rows", "default_workers",
]
