"""Sweeps: grid syntax, run ids, the resumable runs table, failures, back ends, the CLI.

Flights are cut to a few seconds of the paper reference (``truncate_reference``) so the
whole module stays well under a minute on two cores.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from flatmpc import sweep as S
from flatmpc.errors import ScenarioError
from flatmpc.sim.metrics import Metrics

EXACT = 1e-9          # truncated spline against the original (rounding of knot insertion)
SHORT_S = 6.0         # flight length of the back-end and resume tests [s]
CLI_S = 20.0          # flight length of the CLI sweep [s]

#: The run id of :func:`pinned_run`, as written by earlier versions: resuming a sweep
#: across versions depends on it.
PINNED_ID = "738507fa0e1d0819"


def pinned_run() -> S.Run:
    return S.Run("paper", "0123456789abcdef", "tracking", "3dof", 5.0, 90.0, "none", 0, "ref",
                 None, None, None, None, 20.0)


def _same(v):
    return "nan" if isinstance(v, float) and math.isnan(v) else v


def comparable(rows):
    """Rows keyed by run id without the wall-time columns (NaN compares equal to NaN)."""
    return {r["run_id"]: {c: _same(r[c]) for c in S.COLUMNS if c not in S.TIMING_COLUMNS}
            for r in rows}


@pytest.fixture(scope="module")
def short_ref(paper_trajectory):
    return S.truncate_reference(paper_trajectory, SHORT_S)


@pytest.fixture(scope="module")
def small_spec(paper_scenario):
    """4 runs: tracking, no wind and 4 m/s from the east, on the reference and 25 m ahead."""
    return S.SweepSpec(paper_scenario, modes=("tracking",), wind_speeds=(0.0, 4.0),
                       wind_from_deg=(90.0,), starts=S.grid_starts()[:2], duration_s=SHORT_S)


@pytest.fixture(scope="module")
def serial_rows(small_spec, short_ref, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    res = S.run_sweep(small_spec, out, trajectory=short_ref, workers=0)
    assert (res.total, res.ran, res.failed) == (4, 4, 0)
    return S.read_runs(out / "runs.csv")


# --------------------------------------------------------------------------- grid syntax
@pytest.mark.parametrize("text, expected", [
    ("0:10:2", (0, 2, 4, 6, 8, 10)),
    ("0:9:2", (0, 2, 4, 6, 8)),
    ("0:10:5,7", (0, 5, 7, 10)),
    ("3", (3,)),
    ("5, 1 ,3,1", (1, 3, 5)),
    ("0:1:0.1", tuple(round(0.1 * i, 12) for i in range(11))),
    ("2.5:2.5:1", (2.5,)),
])
def test_parse_grid(text, expected):
    assert S.parse_grid(text, "wind_speeds") == pytest.approx(expected, abs=0)


@pytest.mark.parametrize("text", ["", "a", "0:10:0", "0:10:-1", "10:0:1", "0:1", "1:2:3:4", "nan",
                                  "0:inf:1", "1,,2"])
def test_parse_grid_errors_name_the_field(text):
    with pytest.raises(ScenarioError, match="^wind_speeds: ") as err:
        S.parse_grid(text, "wind_speeds")
    assert err.value.field == "wind_speeds"


def test_directions_are_taken_modulo_360():
    assert S.parse_directions("0:360:45") == (0, 45, 90, 135, 180, 225, 270, 315)
    assert S.parse_directions("-90,450") == (90, 270)


def test_parse_names():
    assert S.parse_names("light,none,light", "gusts", S.GUST_PRESETS) == ("light", "none")
    with pytest.raises(ScenarioError, match="^gusts: .*'strong'"):
        S.parse_names("none,strong", "gusts", S.GUST_PRESETS)


# --------------------------------------------------------------------------- spec and runs
def test_spec_collapses_calm_directions_and_gust_free_seeds(paper_scenario):
    spec = S.SweepSpec(paper_scenario, modes=("tracking", "l1"), plant="6dof",
                       wind_speeds=(0.0, 5.0), wind_from_deg=(0.0, 90.0),
                       gusts=("none", "light"), seeds=3)
    assert spec.winds == [(0.0, 0.0), (5.0, 0.0), (5.0, 90.0)]
    s0 = paper_scenario.simulation.seed
    assert spec.gust_seeds == [("none", s0), ("light", s0), ("light", s0 + 1), ("light", s0 + 2)]
    assert spec.n_runs == 2 * 3 * 4 * 1


@pytest.mark.parametrize("kw, field", [
    ({"wind_speeds": (18.0,)}, "wind_speeds"),           # paper's minimum airspeed is 18 m/s
    ({"wind_speeds": (-1.0,)}, "wind_speeds"),
    ({"wind_from_deg": (360.0,)}, "wind_from_deg"),
    ({"gusts": ("light",)}, "gusts"),                    # 3-DOF plant: no turbulence model
    ({"modes": ("hover",)}, "modes"),
    ({"seeds": 0}, "seeds"),
    ({"plant": "2dof"}, "plant"),
    ({"duration_s": 0.0}, "duration_s"),
    ({"starts": (S.Start("a"), S.Start("a"))}, "starts"),
])
def test_spec_rejects_bad_values_naming_the_field(paper_scenario, kw, field):
    with pytest.raises(ScenarioError, match=f"^{field}: ") as err:
        S.SweepSpec(paper_scenario, **kw)
    assert err.value.field == field


def test_run_id_is_pinned_and_the_same_in_another_process():
    assert pinned_run().run_id == PINNED_ID
    code = ("from flatmpc.sweep import Run; print(Run('paper', '0123456789abcdef', 'tracking', "
            "'3dof', 5.0, 90.0, 'none', 0, 'ref', None, None, None, None, 20.0).run_id)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == PINNED_ID


def test_run_id_changes_with_every_parameter():
    import dataclasses

    base = pinned_run()
    changes = {"scenario": "other", "scenario_digest": "f" * 16, "mode": "l1", "plant": "6dof",
               "wind_speed_mps": 5.5, "wind_from_deg": 91.0, "gusts": "light", "seed": 1,
               "start": "ahead", "start_x_m": 1.0, "start_y_m": 1.0, "start_z_m": 1.0,
               "start_heading_deg": 10.0, "duration_s": None}
    ids = {dataclasses.replace(base, **{k: v}).run_id for k, v in changes.items()}
    assert len(ids) == len(changes) and base.run_id not in ids


def test_sweep_refuses_a_reference_longer_than_its_duration(small_spec, paper_trajectory, tmp_path):
    with pytest.raises(ScenarioError, match="truncate_reference"):
        S.run_sweep(small_spec, tmp_path, trajectory=paper_trajectory, workers=0)


def test_expansion_ids_are_unique_and_repeatable(small_spec, short_ref):
    a = S.expand_runs(small_spec, short_ref)
    b = S.expand_runs(small_spec, short_ref)
    assert [r.run_id for r in a] == [r.run_id for r in b]
    assert len({r.run_id for r in a}) == len(a) == small_spec.n_runs == 4


def test_scenario_digest_sees_settings_not_the_swept_wind(paper_scenario):
    import dataclasses

    from flatmpc.settings.wind import Wind

    d = S.scenario_digest(paper_scenario)
    windy = paper_scenario.with_(simulation=dataclasses.replace(paper_scenario.simulation,
                                                                wind=Wind(3.0, 0.0)))
    heavier = paper_scenario.with_(controller=dataclasses.replace(paper_scenario.controller,
                                                                  horizon=9))
    longer = paper_scenario.with_(simulation=dataclasses.replace(paper_scenario.simulation,
                                                                 margin_s=5.0))
    assert S.scenario_digest(windy) == d
    assert S.scenario_digest(heavier) != d and S.scenario_digest(longer) != d


# --------------------------------------------------------------------------- reference and starts
def test_truncated_reference_is_the_same_curve(paper_trajectory):
    tr = paper_trajectory
    for cut in (SHORT_S, float(tr.waypoint_times[2]), 0.75 * tr.duration):
        short = S.truncate_reference(tr, cut)
        assert short.t0 == tr.t0 and short.tf == pytest.approx(tr.t0 + cut, abs=EXACT)
        t = np.linspace(short.t0, short.tf, 501)
        for nu in range(4):
            # the inserted knots' span near the cut costs digits in the higher derivatives
            np.testing.assert_allclose(short.flat(t, nu), tr.flat(t, nu), rtol=0,
                                       atol=EXACT * 10.0 ** nu)
        kept = tr.waypoint_times < short.tf - 1e-6
        np.testing.assert_array_equal(short.waypoints[:-1], tr.waypoints[kept])
        np.testing.assert_allclose(short.waypoints[-1, :2], tr.flat(short.tf)[0], atol=EXACT)
        assert short.waypoints[-1, 2] == tr.altitude
    assert S.truncate_reference(tr, 2 * tr.duration) is tr


def test_truncated_climbing_reference_keeps_its_altitude_profile(paper_scenario):
    from flatmpc.planning.planner import plan
    from flatmpc.settings.scenario import Mission

    wps = paper_scenario.mission.waypoints.copy()
    wps[:, 2] = [170.0, 190.0, 200.0, 200.0, 190.0, 180.0, 170.0, 160.0]
    tr = plan(Mission(paper_scenario.mission.start, wps), paper_scenario.limits).trajectory
    cut = 0.6 * tr.duration
    short = S.truncate_reference(tr, cut)
    t = np.linspace(short.t0, short.tf, 301)
    for nu in range(3):
        np.testing.assert_allclose(short.altitude_at(t, nu), tr.altitude_at(t, nu), rtol=0, atol=EXACT)
    assert short.waypoints[-1, 2] == pytest.approx(float(tr.altitude_at(short.tf)[0]), abs=EXACT)


def test_grid_starts_lie_25_m_around_the_reference_start(short_ref):
    p0 = short_ref.flat(short_ref.t0)[0]
    psi0 = math.degrees(float(short_ref.state(np.array([short_ref.t0]))[0, 2]))
    starts = {s.name: s.resolve(short_ref) for s in S.grid_starts()}
    assert starts["ref"] == (None, None)
    fwd = np.array([math.cos(math.radians(psi0)), math.sin(math.radians(psi0))])
    for name, along in (("ahead", 25.0), ("behind", -25.0), ("left", 0.0), ("right", 0.0)):
        pos, heading = starts[name]
        d = np.asarray(pos[:2]) - p0
        assert np.hypot(*d) == pytest.approx(25.0, abs=1e-9)
        assert d @ fwd == pytest.approx(along, abs=1e-9)
        assert heading == pytest.approx(psi0 % 360, abs=1e-9)
        assert pos[2] == short_ref.altitude
    # right is to starboard: heading north, right is east
    right = np.asarray(starts["right"][0][:2]) - p0
    assert fwd[0] * right[1] - fwd[1] * right[0] > 0


def test_start_files(tmp_path, short_ref):
    csv_file = tmp_path / "starts.csv"
    csv_file.write_text("name,x,y,z,heading_deg\nwest,0,-100,150,90\nlow,-50,0,120,\n")
    starts = S.load_starts(csv_file, 150.0)
    assert [s.name for s in starts] == ["west", "low"]
    assert starts[0].position == (0.0, -100.0, 150.0) and starts[0].heading_deg == 90.0
    _, h = starts[1].resolve(short_ref)
    assert h == pytest.approx(0.0)            # points at the reference start, (0, 0)
    toml_file = tmp_path / "starts.toml"
    toml_file.write_text('[[start]]\nposition = [10.0, 20.0]\nname = "a"\n'
                         '[[start]]\nposition = [1, 2, 3]\nheading_deg = 45\n')
    t = S.load_starts(toml_file, 150.0)
    assert t[0].position == (10.0, 20.0, 150.0) and t[1].heading_deg == 45.0
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\n1,2\n3,oops\n")
    with pytest.raises(ScenarioError, match=r"^starts: .*bad.csv: line 3"):
        S.load_starts(bad, 150.0)
    with pytest.raises(ScenarioError, match="^starts: .*no such file"):
        S.parse_starts(str(tmp_path / "missing.csv"), 150.0)


# --------------------------------------------------------------------------- the runs table
def fake_row(i: int, status: str = "ok") -> dict:
    row = {c: None for c in S.COLUMNS}
    row.update(pinned_run().params())
    row.update(run_id=f"{i:016x}", status=status, error="" if status == "ok" else "Boom: no, sir",
               run_wall_s=0.5, run_cpu_s=0.25)
    if status == "ok":
        row.update(Metrics(True, "end of reference", [0.1, 0.2], 0.2, 1.0 / 3.0, 2.0, 1.5, 0.0,
                           0.0, 0.1, 0.3, 0, 10, 0.01, 1.0).to_dict())
    return row


def test_table_round_trips_and_drops_a_torn_last_line(tmp_path):
    path = tmp_path / "runs.csv"
    rows = [fake_row(1), fake_row(2, "failed"), fake_row(3)]
    with S.RunTable(path) as t:
        for r in rows:
            t.append(r)
    back = S.read_runs(path)
    assert back == rows                                   # exact floats, lists, None, bools
    data = path.read_bytes()
    path.write_bytes(data[: data.rstrip(b"\n").rfind(b"\n") + 40])   # tear the last row
    with S.RunTable(path) as t:
        assert t.dropped == 1 and [r["run_id"] for r in t.rows] == [rows[0]["run_id"], rows[1]["run_id"]]
    assert path.read_bytes() == data[: data.rstrip(b"\n").rfind(b"\n") + 1]
    with S.RunTable(path, drop_failed=True) as t:
        assert [r["run_id"] for r in t.rows] == [rows[0]["run_id"]]
    assert len(S.read_runs(path)) == 1


def test_table_refuses_foreign_columns_and_a_second_writer(tmp_path):
    path = tmp_path / "runs.csv"
    path.write_text("run_id,something_else\n")
    with pytest.raises(ScenarioError, match="other columns"):
        S.RunTable(path)
    path.unlink()
    with S.RunTable(path), pytest.raises(ScenarioError, match="another sweep"):
        S.RunTable(path)


# --------------------------------------------------------------------------- resume and failures
def test_interrupted_sweep_resumes_with_only_the_missing_runs(small_spec, short_ref, serial_rows,
                                                               tmp_path, monkeypatch):
    def stop_after_two(p):
        if p.done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        S.run_sweep(small_spec, tmp_path, trajectory=short_ref, workers=0, progress=stop_after_two)
    path = tmp_path / "runs.csv"
    first = [r["run_id"] for r in S.read_runs(path)]
    assert len(first) == 2
    whole = path.read_text().splitlines()[1]
    with open(path, "a") as f:                            # a row torn half-way by a crash
        f.write(whole[: len(whole) // 2])
    flown = []
    real = S.execute

    def counting(run, *a, **k):
        flown.append(run.run_id)
        return real(run, *a, **k)

    monkeypatch.setattr("flatmpc.sweep.backends.execute", counting)  # the serial back end's
    res = S.run_sweep(small_spec, tmp_path, trajectory=short_ref, workers=0)
    assert (res.skipped, res.ran) == (2, 2)
    assert set(flown) == {r["run_id"] for r in serial_rows} - set(first)
    final = S.read_runs(path)
    assert len(final) == 4
    assert comparable(final) == comparable(serial_rows)
    res = S.run_sweep(small_spec, tmp_path, trajectory=short_ref, workers=0)
    assert (res.skipped, res.ran) == (4, 0) and len(flown) == 2


def test_a_run_that_raises_is_recorded_not_raised(small_spec, short_ref, tmp_path, monkeypatch):
    def fly(run, scenario, trajectory):
        if run.wind_speed_mps > 0:
            raise RuntimeError("boom\nsecond line")
        flown = SimpleNamespace(meta={})                 # a SimResult of a run without replanning
        return flown, Metrics(True, "end of reference", [0.5], 0.5, 0.25, 1.0, 0.3, 0.0, 0.0,
                              0.1, 0.2, 0, 600, 0.1, 6.0)

    monkeypatch.setattr("flatmpc.sweep.flight.fly", fly)  # the one execute calls
    res = S.run_sweep(small_spec, tmp_path, trajectory=short_ref, workers=0)
    assert (res.ran, res.failed, res.lost) == (4, 2, 0)
    rows = S.read_runs(tmp_path / "runs.csv")
    bad = [r for r in rows if r["status"] == "failed"]
    assert len(bad) == 2 and all(r["wind_speed_mps"] == 4.0 for r in bad)
    assert all(r["error"] == "RuntimeError: boom second line" for r in bad)
    assert all(r["path_error_rms_m"] is None and r["completed"] is None for r in bad)
    good = [r for r in rows if r["status"] == "ok"]
    assert all(r["waypoint_miss_m"] == [0.5] and r["completed"] is True for r in good)
    # retried on request only
    assert S.run_sweep(small_spec, tmp_path, trajectory=short_ref, workers=0).ran == 0
    assert S.run_sweep(small_spec, tmp_path, trajectory=short_ref, workers=0,
                       retry_failed=True).ran == 2


def test_a_mode_not_available_gives_failed_rows(paper_scenario, short_ref, tmp_path, monkeypatch):
    from flatmpc.control import modes
    monkeypatch.delitem(modes.MODES, "l1", raising=False)      # a registered name, no factory
    spec = S.SweepSpec(paper_scenario, modes=("l1",), duration_s=SHORT_S)
    res = S.run_sweep(spec, tmp_path, trajectory=short_ref, workers=0)
    (row,) = S.read_runs(tmp_path / "runs.csv")
    assert res.failed == 1 and row["status"] == "failed" and "not available" in row["error"]


# --------------------------------------------------------------------------- back ends
def test_local_pool_and_dask_give_the_same_table(small_spec, short_ref, serial_rows, tmp_path):
    distributed = pytest.importorskip("distributed")

    pool = S.run_sweep(small_spec, tmp_path / "pool", trajectory=short_ref, workers=2)
    assert (pool.backend, pool.workers, pool.ran, pool.failed) == ("pool", 2, 4, 0)
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        dask = S.run_sweep(small_spec, tmp_path / "dask", trajectory=short_ref, scheduler=client)
    assert (dask.backend, dask.workers, dask.ran, dask.failed) == ("dask", 2, 4, 0)
    a = comparable(S.read_runs(tmp_path / "pool" / "runs.csv"))
    b = comparable(S.read_runs(tmp_path / "dask" / "runs.csv"))
    assert a == b == comparable(serial_rows)
    assert all(r["completed"] for r in serial_rows)


# --------------------------------------------------------------------------- the command
def test_cli_small_sweep_writes_table_and_report(tmp_path, capsys):
    from flatmpc.cli import main

    out = tmp_path / "sweep"
    argv = ["sweep", "paper", "--modes", "tracking,l1", "--plant", "3dof", "--wind-speed", "0:6:3",
            "--wind-from", "0:360:60", "--gusts", "none", "--seeds", "3", "--starts", "ref",
            "--duration", str(CLI_S), "--workers", "2", "--out", str(out)]
    assert main(argv) == 0
    rows = S.read_runs(out / "runs.csv")
    assert len(rows) == len({r["run_id"] for r in rows}) == 2 * (1 + 2 * 6)
    for r in rows:
        assert r["scenario"] == "paper" and r["duration_s"] == CLI_S and r["status"] in ("ok", "failed")
        assert (r["status"] == "ok") == (r["path_error_rms_m"] is not None)
    tracking = [r for r in rows if r["mode"] == "tracking"]
    assert all(r["status"] == "ok" and r["completed"] for r in tracking)
    report = (out / "report.md").read_text()
    for png in ("error_vs_wind.png", "error_vs_direction.png", "completion.png",
                "solve_times.png", "worst_flights.png"):
        assert f"({png})" in report and (out / png).stat().st_size > 10_000
    assert (out / "reference.npz").exists() and (out / "sweep.json").exists()
    text = capsys.readouterr()
    assert "26 runs: 0 already done, 26 flown" in text.out
    assert "26/26 runs (100 %)" in text.err

    assert main(argv + ["--no-report", "--quiet"]) == 0
    assert "26 runs: 26 already done, 0 flown" in capsys.readouterr().out


@pytest.mark.parametrize("extra, option", [
    (["--wind-speed", "0:10:0"], "--wind-speed"),
    (["--wind-speed", "20"], "--wind-speed"),
    (["--wind-from", "north"], "--wind-from"),
    (["--gusts", "light"], "--gusts"),
    (["--modes", "tracking,hover"], "--modes"),
    (["--starts", "nowhere.csv"], "--starts"),
    (["--workers", "-1"], "--workers"),
])
def test_cli_bad_option_is_one_line_exit_2(tmp_path, capsys, extra, option):
    from flatmpc.cli import main

    assert main(["sweep", "paper", "--out", str(tmp_path / "x"), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("flatmpc sweep: error:") and option in err[0]
    assert not (tmp_path / "x" / "runs.csv").exists()


def test_progress_line_counts_and_time_left():
    import io

    from flatmpc.commands.sweep import ProgressLine

    buf = io.StringIO()
    bar = ProgressLine(buf, every_s=0.0, width=10)
    bar(S.SweepProgress(total=40, done=12, failed=2, lost=0, skipped=0, elapsed_s=30.0, eta_s=90.0))
    bar(S.SweepProgress(total=40, done=40, failed=3, lost=0, skipped=0, elapsed_s=120.0, eta_s=0.0))
    lines = buf.getvalue().splitlines()
    assert lines[0] == "[###.......] 12/40 runs (30 %), 2 failed, 0:00:30 elapsed, ~0:01:30 left"
    assert lines[1].startswith("[##########] 40/40 runs (100 %), 3 failed")


def test_report_of_a_partial_table_says_so(small_spec, short_ref, serial_rows, tmp_path):
    from flatmpc.sweep.report import summarise, write_report

    rows = serial_rows[:3]
    s = summarise(rows, ["tracking"])
    assert s["table"]["tracking"]["runs"] == 3 and s["completion"]["tracking"] == (3, 0, 0)
    md = write_report(tmp_path, small_spec, short_ref, rows, resimulate=False).read_text()
    assert "3 of 4 in the table" in md and "incomplete" in md
    assert Path(tmp_path / "error_vs_wind.png").exists()


def test_unreachable_scheduler_fails_fast_and_writes_nothing(small_spec, short_ref, tmp_path):
    """A Dask address where nothing listens is refused in a few seconds (it took 20 s),
    before the output folder is touched."""
    import socket
    import time

    from flatmpc.errors import SweepError

    with socket.socket() as s:                  # a free port, closed again: nothing listens
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "out"
    t0 = time.perf_counter()
    with pytest.raises(SweepError, match="cannot connect") as e:
        S.run_sweep(small_spec, out, trajectory=short_ref, scheduler=f"tcp://127.0.0.1:{port}")
    assert e.value.field == "scheduler"
    assert time.perf_counter() - t0 < 5.0
    assert not out.exists() or not any(out.iterdir())
    with pytest.raises(SweepError, match="tcp://HOST:PORT"):
        S.run_sweep(small_spec, out, trajectory=short_ref, scheduler="no-port-here")
