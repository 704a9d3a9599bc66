"""Median wall time of ``ClosestPoint.update`` and ``L1Guidance.step``, in µs.

Run: ``python benchmarks/bench_pathfollow.py``. The reference is a smooth closed loop of
the paper path's size (≈3.3 km, 154 s; the cost of both calls does not depend on the
length). ``ClosestPoint.update`` is timed along a flight that weaves ±20 m across the
path at the default window (5 s) and table step (0.05 s); ``L1Guidance.step`` inside the
closed loop on the 3-DOF plant under 5 m/s wind from the east (the plant is not timed).
Prints medians; no assertion.
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np
from scipy.interpolate import make_interp_spline
from threadpoolctl import threadpool_limits

from flatmpc.control.l1 import L1Guidance
from flatmpc.settings.limits import Limits
from flatmpc.control.closest_point import ClosestPoint
from flatmpc.sim.plant import UAV3DOFPlant
from flatmpc.planning.trajectory import Trajectory
from flatmpc.settings.wind import Wind

TE = 0.01
N_STEPS = 12_000


def loop_reference() -> Trajectory:
    """A limaçon-like closed loop, 3.4 km long, flown at about 21.5 m/s."""
    th = np.linspace(0.0, 2 * math.pi, 401)
    r = 500.0 + 120.0 * np.cos(2 * th)
    pts = np.c_[r * np.cos(th), r * np.sin(th)]
    s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(pts, axis=0).T))]
    return Trajectory(make_interp_spline(s / 21.5, pts, k=5))


def bench_closest(traj: Trajectory) -> float:
    cp = ClosestPoint(traj)
    t = np.arange(0.0, min(traj.tf, N_STEPS * TE), TE)
    z, zd = traj.flat(t), traj.flat(t, 1)
    nrm = np.c_[-zd[:, 1], zd[:, 0]] / np.linalg.norm(zd, axis=1)[:, None]
    pos = z + 20.0 * np.sin(0.05 * t)[:, None] * nrm
    tau = cp.reset(pos[0])
    times = []
    for p in pos:
        t1 = time.perf_counter()
        tau = cp.update(p, tau)
        times.append(time.perf_counter() - t1)
    return 1e6 * statistics.median(times)


def bench_l1(traj: Trajectory) -> float:
    plant = UAV3DOFPlant(wind=Wind.from_meteo(5.0, math.pi / 2), airspeed=(18.0, 25.0), bank=0.43)
    x0 = traj.state(traj.t0)[0]
    plant.reset(np.array([x0[0], x0[1], 150.0]), x0[2], 21.5)
    ctrl = L1Guidance(traj, Limits(), TE)
    ctrl.reset(0.0, plant.output(), np.array([21.5, 0.0]))
    times = []
    for k in range(N_STEPS):
        y = plant.output()
        t1 = time.perf_counter()
        u = ctrl.step(k * TE, y)
        times.append(time.perf_counter() - t1)
        plant.step(u, TE)
    return 1e6 * statistics.median(times)


def main() -> None:
    traj = loop_reference()
    with threadpool_limits(limits=1, user_api="blas"):
        cp_us = bench_closest(traj)
        l1_us = bench_l1(traj)
    print(f"reference: {traj.length:.0f} m, {traj.duration:.0f} s")
    print(f"ClosestPoint.update   median {cp_us:6.1f} us  ({N_STEPS} steps)")
    print(f"L1Guidance.step       median {l1_us:6.1f} us  "
          f"({N_STEPS} steps, 3-DOF plant, 5 m/s from east)")


if __name__ == "__main__":
    main()
