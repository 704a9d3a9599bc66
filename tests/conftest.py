"""Shared test fixtures.

BLAS is limited to one thread for the whole session: the project's matrices are small,
and threaded BLAS on a 2-core CI machine only adds contention. Figures are drawn with
Matplotlib's file backend (the library chooses none; the tests run without a screen).
"""

from __future__ import annotations

import collections
import os

os.environ.setdefault("MPLBACKEND", "Agg")

import pytest
from threadpoolctl import threadpool_limits


@pytest.fixture(scope="session", autouse=True)
def _single_threaded_blas():
    with threadpool_limits(limits=1, user_api="blas"):
        yield


@pytest.fixture(scope="session")
def paper_scenario():
    from flatmpc.formats.scenario_file import load_scenario

    return load_scenario("paper")


@pytest.fixture(scope="session")
def paper_plan(paper_scenario):
    from flatmpc.planning.planner import plan

    sc = paper_scenario
    return plan(sc.mission, sc.limits, sc.planner)


@pytest.fixture(scope="session")
def paper_trajectory(paper_plan):
    return paper_plan.trajectory


#: Cases run by the fuzz tests, printed at the end of the session.
FUZZ_COUNTS: collections.Counter[str] = collections.Counter()


def pytest_terminal_summary(terminalreporter):
    if FUZZ_COUNTS:
        terminalreporter.write_sep("-", "fuzzing")
        for k, v in FUZZ_COUNTS.items():
            terminalreporter.write_line(f"{k}: {v}")
