"""The ``trajectory`` and ``trim`` commands: outputs, files, one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from flatmpc.cli import main
from flatmpc.formats.results import load_trajectory

KEYS = {"duration_s", "length_m", "waypoint_error_max_m", "airspeed_min", "airspeed_max",
        "bank_max_abs", "airspeed_rate_max_abs", "bank_rate_max_abs", "max_violation", "solve_s"}


def test_trajectory_json_summary(capsys):
    assert main(["trajectory", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert KEYS <= set(out)
    assert out["max_violation"] == 0.0 and out["waypoint_error_max_m"] < 1e-6
    assert 18.0 <= out["airspeed_min"] <= out["airspeed_max"] <= 25.0
    assert out["bank_max_abs"] <= 0.43 and out["bank_rate_max_abs"] <= 0.04


def test_trajectory_out_and_samples(tmp_path, capsys):
    csv = tmp_path / "ref.csv"
    assert main(["trajectory", "paper", "--out", str(tmp_path / "o"), "--samples", str(csv),
                 "--rate", "2"]) == 0
    for f in ("trajectory.npz", "fig8_6_reference_path.png", "fig8_7_reference_inputs.png"):
        assert (tmp_path / "o" / f).stat().st_size > 1000
    tr = load_trajectory(tmp_path / "o" / "trajectory.npz")
    lines = csv.read_text().splitlines()
    assert lines[0] == "t,x,y,psi,v_a,phi,h"
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    np.testing.assert_allclose(np.diff(data[:, 0]), 0.5)
    assert data.shape[0] == int(tr.duration * 2) + 1
    x, u = tr.state_input(data[:, 0])
    np.testing.assert_allclose(data[:, 1:4], x, rtol=1e-8, atol=1e-6)
    np.testing.assert_allclose(data[:, 4:6], u, rtol=1e-8, atol=1e-9)


def test_bad_input_is_one_line_and_nonzero(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[mission]\nstart = [0, 0, 100]\nwaypoints = [[60.0, 0.0], [60.0, 40.0], [0.0, 40.0]]\n"
                   "[planner]\ndetours = false\n")
    for args in (["trajectory", str(bad)], ["trajectory", "nope"], ["trim", "--airspeed", "-3"],
                 ["trajectory", "--samples", str(tmp_path / "x.csv"), "--rate", "0"]):
        r = subprocess.run([sys.executable, "-m", "flatmpc.cli", *args], capture_output=True, text=True)
        assert r.returncode == 2, (args, r.stderr)
        assert "Traceback" not in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert r.stderr.startswith("flatmpc ")


def test_trim_json(capsys):
    assert main(["trim", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"alpha", "theta", "elevator", "aileron", "rudder", "throttle", "residual"} <= set(out)
    assert out["residual"] < 1e-8 and 0.0 <= out["throttle"] <= 1.0
    assert abs(out["alpha"] - 0.05) < 0.01


def test_version_and_a_closed_pipe():
    """``flatmpc --version`` answers; a reader that goes away (``| head``) costs no
    traceback (it used to end in BrokenPipeError)."""
    r = subprocess.run([sys.executable, "-m", "flatmpc.cli", "--version"], capture_output=True,
                       text=True)
    assert r.returncode == 0 and r.stdout.startswith("flatmpc ")
    p = subprocess.Popen([sys.executable, "-m", "flatmpc.cli", "trajectory", "paper", "--json"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()                                   # gone before the summary is written
    err = p.stderr.read().decode()
    p.stderr.close()
    assert p.wait() == 1
    assert "Traceback" not in err and "BrokenPipe" not in err, err
