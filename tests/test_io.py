"""Atomic files: trajectories and results round-trip; damaged files give clear errors."""

from __future__ import annotations

import csv
import os

import numpy as np
import pytest
from scipy.interpolate import make_interp_spline

from flatmpc.errors import ResultFileError, TrajectoryFileError
from flatmpc.formats.results import (
    FLIGHT_COLUMNS,
    atomic_write,
    load_result,
    load_trajectory,
    save_result,
    save_trajectory,
    write_flight_csv,
    write_json,
)
from flatmpc.sim.loop import SimResult
from flatmpc.planning.trajectory import Trajectory


@pytest.fixture()
def traj() -> Trajectory:
    t = np.linspace(0.0, 30.0, 31)
    z = np.column_stack([20 * t, 50 * np.sin(0.1 * t)])
    bc = ([(1, [20.0, 5.0]), (2, [0.0, 0.0])], [(1, [20.0, 5 * np.cos(3.0)]), (2, [0.0, -0.5 * np.sin(3.0)])])
    return Trajectory(make_interp_spline(t, z, k=5, bc_type=bc), altitude=150.0)


@pytest.fixture()
def result(traj) -> SimResult:
    t = np.arange(0.0, 5.0, 0.01)
    n = t.size
    rng = np.random.default_rng(0)
    xr, ur = traj.state_input(t)
    y = np.column_stack([xr, np.full(n, 150.0), ur]) + rng.normal(0, 0.1, (n, 6))
    y[:, 3] = 150.0
    return SimResult(t, y, ur + 0.01, xr, ur, t.copy(), np.full(n, np.nan), np.ones(n),
                     rng.integers(0, 50, n), rng.uniform(0, 1e-4, n), rng.integers(0, 4, n), 0.01,
                     "end of reference", 2.5, {"plant": "3dof", "wind": [0.0, -5.0]},
                     {"wind_estimate": rng.normal(size=(n, 2))})


def test_trajectory_round_trip_is_exact(tmp_path, traj):
    p = tmp_path / "ref.npz"
    save_trajectory(p, traj)
    back = load_trajectory(p)
    np.testing.assert_array_equal(back.spline.t, traj.spline.t)
    np.testing.assert_array_equal(back.spline.c, traj.spline.c)
    tt = np.linspace(traj.t0, traj.tf, 101)
    np.testing.assert_array_equal(back.state(tt), traj.state(tt))
    assert back.altitude == traj.altitude
    assert [f.name for f in tmp_path.iterdir()] == ["ref.npz"]      # no temporary left


@pytest.mark.parametrize("damage", ["truncated", "garbage", "foreign", "missing", "version", "npy"])
def test_damaged_trajectory_files_raise_a_clear_error(tmp_path, traj, damage):
    p = tmp_path / "ref.npz"
    save_trajectory(p, traj)
    if damage == "truncated":
        data = p.read_bytes()
        p.write_bytes(data[: len(data) // 2])
    elif damage == "garbage":
        p.write_bytes(b"not a zip file at all")
    elif damage == "foreign":
        np.savez(p, a=np.arange(3))
    elif damage == "missing":
        p = tmp_path / "nope.npz"
    elif damage == "npy":
        with open(p, "wb") as f:
            np.save(f, np.arange(4))
    elif damage == "version":
        d = traj.to_dict()
        d["version"] = 99
        with open(p, "wb") as f:
            np.savez(f, **{k: np.asarray(v) for k, v in d.items()})
    with pytest.raises(TrajectoryFileError, match=str(p.name)):
        load_trajectory(p)


def test_a_failed_write_leaves_the_old_file_intact(tmp_path, traj):
    p = tmp_path / "ref.npz"
    save_trajectory(p, traj)
    before = p.read_bytes()
    with pytest.raises(RuntimeError), atomic_write(p) as f:
        f.write(b"partial")
        raise RuntimeError("disk full")
    assert p.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["ref.npz"]


def test_result_round_trip(tmp_path, result):
    p = tmp_path / "result.npz"
    save_result(p, result)
    back = load_result(p)
    for k in ("t", "y", "u", "x_ref", "u_ref", "tau", "alpha", "cell", "solve_s", "status"):
        np.testing.assert_array_equal(getattr(back, k), getattr(result, k))
    np.testing.assert_array_equal(back.tau_c, result.tau_c)            # NaNs included
    assert back.Te == result.Te and back.end == result.end and back.wall_s == result.wall_s
    assert back.meta == result.meta
    np.testing.assert_array_equal(back.extras["wind_estimate"], result.extras["wind_estimate"])
    assert SimResult.from_dict(result.to_dict()).steps == result.steps


def test_damaged_result_files(tmp_path, result, traj):
    p = tmp_path / "result.npz"
    save_trajectory(p, traj)                       # a trajectory is not a result
    with pytest.raises(ResultFileError, match="format"):
        load_result(p)
    save_result(p, result)
    data = p.read_bytes()
    p.write_bytes(data[:100])
    with pytest.raises(ResultFileError, match="result.npz"):
        load_result(p)
    d = result.to_dict()
    d["y"] = d["y"][:, :3]
    with pytest.raises(ResultFileError, match="y"):
        SimResult.from_dict(d)


def test_flight_csv_columns_and_values(tmp_path, result):
    p = tmp_path / "flight.csv"
    write_flight_csv(p, result)
    with open(p, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    assert tuple(header[: len(FLIGHT_COLUMNS)]) == FLIGHT_COLUMNS
    for required in ("t", "x", "y", "z", "psi", "v_a", "phi", "x_ref", "y_ref", "psi_ref",
                     "v_a_ref", "phi_ref"):
        assert required in header
    assert header[-2:] == ["wind_estimate_0", "wind_estimate_1"]
    assert len(body) == result.steps
    col = {name: i for i, name in enumerate(header)}
    v_a = np.array([float(r[col["v_a"]]) for r in body])
    np.testing.assert_array_equal(v_a, result.u[:, 0])                 # full precision
    z = np.array([float(r[col["z"]]) for r in body])
    np.testing.assert_array_equal(z, result.y[:, 3])
    assert all(r[col["status"]].isdigit() for r in body)


def test_write_json_handles_numpy(tmp_path):
    p = tmp_path / "m.json"
    write_json(p, {"a": np.float64(1.5), "b": np.arange(3), "c": np.bool_(True)})
    assert p.read_text().count("1.5") == 1


def test_written_files_get_the_usual_permissions(tmp_path):
    """Atomic writes go through mkstemp (mode 0600); the final file must get 0666 & ~umask."""
    import os

    from flatmpc.formats.results import atomic_write_text, default_file_mode

    p = tmp_path / "x.txt"
    atomic_write_text(p, "hello\n")
    assert (os.stat(p).st_mode & 0o777) == default_file_mode()
