"""Replans are never silent: every attempt in ``simulate --json`` and ``metrics.json``, a
warning line on stderr for each rejected one, and the counts in the sweep's runs table.

The flights are a short straight mission (two waypoints, about 33 s on the 3-DOF plant)
with events 5 and 10 s in: three waypoints 5 m apart (infeasible for any planner at a
0.43 rad bank and 0.04 rad/s bank rate) and two waypoints ahead of the vehicle.
"""

from __future__ import annotations

import json
import math
import re

import pytest

from flatmpc import sweep as S
from flatmpc.cli import main
from flatmpc.formats.scenario_file import load_scenario

MISSION = """name = "replan-short"
[mission]
start = [0.0, 0.0, 150.0]
waypoints = [[400.0, 0.0, 150.0], [800.0, 100.0, 150.0]]
[planner]
detours = false     # the hairpin replan below is then refused (with detours it loops)
"""
HAIRPIN = """[[events]]
at = 5.0
waypoints = [[300.0, 5.0, 150.0], [305.0, 0.0, 150.0], [300.0, -5.0, 150.0]]
"""
AHEAD = """[[events]]
at = {at}
waypoints = [[600.0, 30.0, 150.0], [1000.0, 60.0, 150.0]]
"""
WARNING = re.compile(r"^flatmpc simulate: warning: replan at t=5\.0 s rejected: \S.*; "
                     r"kept the current reference$")


def _scenario(tmp_path, *events: str):
    path = tmp_path / "replan-short.toml"
    path.write_text(MISSION + "".join(events))
    return path


def _simulate(capsys, *argv: str) -> tuple[dict, list[str]]:
    assert main(["simulate", *argv, "--mode", "tracking", "--plant", "3dof", "--json"]) == 0
    out = capsys.readouterr()
    return json.loads(out.out), out.err.splitlines()


def test_a_rejected_replan_is_in_the_summary_and_warned(tmp_path, capsys):
    out = tmp_path / "out"
    summary, err = _simulate(capsys, str(_scenario(tmp_path, HAIRPIN)), "--out", str(out))
    (entry,) = summary["replans"]
    assert set(entry) == {"t", "ok", "reason", "plan_s"}
    assert entry["ok"] is False and entry["reason"].strip()
    assert entry["t"] == pytest.approx(5.0, abs=0.011) and 0.0 <= entry["plan_s"] < 10.0
    (line,) = [e for e in err if "warning" in e]
    assert WARNING.match(line), line
    assert " ".join(entry["reason"].split()) in line
    # the vehicle kept its reference: the original mission is flown to its end
    assert summary["completed"] and summary["max_waypoint_miss_m"] < 1.0
    assert json.loads((out / "metrics.json").read_text())["replans"] == summary["replans"]


def test_a_feasible_replan_is_listed_without_a_warning(tmp_path, capsys):
    summary, err = _simulate(capsys, str(_scenario(tmp_path, AHEAD.format(at=5.0))))
    (entry,) = summary["replans"]
    assert entry["ok"] is True and entry["reason"] == ""
    assert not [e for e in err if "warning" in e]
    assert summary["completed"]


def test_a_scenario_without_replanning_has_no_replans_key(tmp_path, capsys):
    summary, err = _simulate(capsys, str(_scenario(tmp_path)))
    assert "replans" not in summary and not err


def test_sweep_rows_count_the_replans_and_give_the_first_rejection(tmp_path):
    sc = load_scenario(_scenario(tmp_path, HAIRPIN, AHEAD.format(at=10.0)))
    S.run_sweep(S.SweepSpec(sc, modes=("tracking",)), tmp_path / "sweep", workers=0)
    (row,) = S.read_runs(tmp_path / "sweep" / "runs.csv")
    assert row["status"] == "ok", row["error"]
    assert (row["replans_ok"], row["replans_rejected"]) == (1, 1)
    assert "no trajectory meets the limit" in row["replan_rejection"]
    assert "\n" not in row["replan_rejection"]


def test_sweep_rows_without_replanning_leave_the_columns_empty(tmp_path):
    sc = load_scenario(_scenario(tmp_path))
    spec = S.SweepSpec(sc, modes=("tracking",), duration_s=6.0)
    S.run_sweep(spec, tmp_path / "sweep", workers=0)
    (row,) = S.read_runs(tmp_path / "sweep" / "runs.csv")
    assert row["status"] == "ok", row["error"]
    assert all(row[c] is None for c in S.REPLAN_COLUMNS)


def test_replan_columns_of_attempts():
    ok = {"t": 5.0, "ok": True, "reason": "", "plan_s": 0.01}
    bad = {"t": 9.0, "ok": False, "reason": "too\nclose", "plan_s": 0.02}
    worse = {"t": 12.0, "ok": False, "reason": "later", "plan_s": math.nan}
    assert S.replan_columns([ok, bad, worse]) == {
        "replans_ok": 1, "replans_rejected": 2, "replan_rejection": "too close"}
    assert S.replan_columns([]) == {"replans_ok": 0, "replans_rejected": 0,
                                    "replan_rejection": None}
