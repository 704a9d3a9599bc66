"""The top-level API a notebook uses: one import, the origin kept, figures returned and
drawn into the caller's axes, and no Matplotlib backend chosen by the library."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import matplotlib.pyplot as plt
import pytest

import flatmpc as fm

ROOT = Path(__file__).resolve().parents[1]


def test_every_public_name_is_there():
    for name in fm.__all__:
        assert getattr(fm, name) is not None, name
    with pytest.raises(AttributeError, match="no attribute 'plot_nothing'"):
        fm.plot_nothing  # noqa: B018


def test_plan_scenario_keeps_the_scenarios_origin():
    sc = fm.load_scenario(str(ROOT / "scenarios" / "zurich-survey.plan"))
    assert sc.origin is not None
    traj = fm.plan_scenario(sc)
    assert traj.origin == sc.origin
    assert fm.plan_scenario(fm.load_scenario("paper")).origin is None


def test_plots_return_their_figure_and_draw_into_the_callers(paper_trajectory, paper_scenario, tmp_path):
    fig = fm.plot_reference_path(paper_trajectory)             # no path: nothing written
    assert isinstance(fig, plt.Figure) and len(fig.axes) == 2
    mine = plt.figure()
    assert fm.plot_reference_inputs(paper_trajectory, paper_scenario.limits, fig=mine) is mine
    assert len(mine.axes) == 4
    from flatmpc.plots.sweep import plot_completion

    f2, ax = plt.subplots()
    assert plot_completion({"path": (3, 1, 0)}, ax=ax) is f2
    assert len(ax.patches) > 0
    out = tmp_path / "ref.png"
    assert isinstance(fm.plot_reference_path(paper_trajectory, out), plt.Figure)
    assert out.stat().st_size > 10_000
    plt.close("all")


def test_the_library_leaves_the_backend_to_its_caller():
    code = ("import matplotlib; import flatmpc, flatmpc.plots.flight, flatmpc.plots.sweep, "
            "flatmpc.plots.trajectory, flatmpc.plots.geo; flatmpc.plot_flight_3d; "
            "print(matplotlib.get_backend())")
    env = {**os.environ, "MPLBACKEND": "svg"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out.lower() == "svg"


def test_import_flatmpc_does_not_import_matplotlib_or_the_6dof_model():
    code = ("import sys, flatmpc; print('matplotlib' in sys.modules, "
            "'flatmpc.sim.fixedwing' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["False", "False"]
