"""Median wall time of one ``FixedWingPlant.step(u, 0.01)`` call, in µs.

Run: ``PYTHONPATH=src python benchmarks/bench_fixedwing.py [inner_dt]``. Each sample
times a batch of 200 steps of a gently weaving flight (bank ±0.3 rad) from trim; the
median over samples is reported for calm air and for moderate Dryden gusts with wind.
"""

from __future__ import annotations

import math
import statistics
import sys
import time

import numpy as np

from flatmpc.sim.fixedwing import FixedWingPlant
from flatmpc.settings.wind import Wind

DT = 0.01
BATCH = 200
SAMPLES = 25


def bench(gusts: str, inner_dt: float) -> float:
    plant = FixedWingPlant(wind=Wind(3.0, -4.0), gusts=gusts, seed=1, inner_dt=inner_dt)
    plant.reset(np.array([0.0, 0.0, 100.0]), 0.0, 25.0)
    cmds = [np.array([25.0, 0.3 * math.sin(0.2 * k * DT)]) for k in range(BATCH)]
    times = []
    for _ in range(SAMPLES):
        t0 = time.perf_counter()
        for u in cmds:
            plant.step(u, DT)
        times.append((time.perf_counter() - t0) / BATCH)
    if plant.status != "ok":
        raise RuntimeError(f"benchmark flight left the envelope: {plant.status}")
    return 1e6 * statistics.median(times)


def main() -> None:
    inner_dt = float(sys.argv[1]) if len(sys.argv) > 1 else 0.005
    for gusts in ("none", "moderate"):
        us = bench(gusts, inner_dt)
        print(f"FixedWingPlant.step(u, {DT}) inner_dt={inner_dt} gusts={gusts:9s}: "
              f"median {us:7.1f} us/step  ({13000 * us * 1e-6:.2f} s per 13,000 steps)")


if __name__ == "__main__":
    main()
