"""The controller study of the weights on the 6-DOF plant in turbulence (README, "Robust
flight"): each variant changes the default controller's weights and is flown on a small
grid — calm air and 4 m/s from the north-east and the south-west, light and moderate
turbulence, seeds 0 and 1 (10 flights per variant and mode) — and the median and the
largest ``path_error_rms_m`` of each class are printed.

    python benchmarks/study_weights.py [--variants world,path-10-300,...] [--modes path]
        [--jobs 2]

``--list`` prints the variants. The default grid takes about 40 s per variant and mode
on 2 workers.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor

import numpy as np

#: name -> the controller fields it changes (the default is ``path-10-300``).
VARIANTS: dict[str, dict] = {
    "world": {"Q_frame": "world", "Q": (100.0, 100.0, 0.1)},          # the chapter's Q
    "world-bank/3": {"Q_frame": "world", "Q": (100.0, 100.0, 0.1),
                     "R": (1e6, 1e5 / 3), "rate_weight": (3e5, 3e4 / 3)},
    "world-rate*3": {"Q_frame": "world", "Q": (100.0, 100.0, 0.1), "rate_weight": (3e5, 9e4)},
    "world-Q/3": {"Q_frame": "world", "Q": (30.0, 30.0, 0.1)},
    "path-10-100": {"Q": (10.0, 100.0, 0.1)},
    "path-1-100": {"Q": (1.0, 100.0, 0.1)},
    "path-3-300": {"Q": (3.0, 300.0, 0.1)},
    "path-10-300": {},
    "path-30-300": {"Q": (30.0, 300.0, 0.1)},
    "path-10-1000": {"Q": (10.0, 1000.0, 0.1)},
    # tracking's clock: re-timed by (8.20) past this distance (default 10 m)
    "retime-5": {"tracking_retime": 5.0},
    "retime-3": {"tracking_retime": 3.0},
    "retime-2": {"tracking_retime": 2.0},
    "retime-1": {"tracking_retime": 1.0},
}

#: (wind speed [m/s], directions it blows from [deg]) of the grid.
WINDS = ((0.0, (0,)), (4.0, (45, 225)))
SEEDS = (0, 1)
GUSTS = ("light", "moderate")


def _fly(case: tuple) -> tuple:
    """One flight of the grid, flown by ``bench_robust``'s case runner."""
    from bench_robust import _fly as fly_case

    variant, mode, speed, direction, gusts, seed = case
    r = fly_case({"plant": "6dof", "gusts": gusts, "seed": seed, "wind": speed,
                  "from": float(direction), "mode": mode, "controller": VARIANTS[variant]})
    return variant, mode, speed, gusts, r["path_error_rms_m"], r["completed"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", default="world,path-10-300")
    ap.add_argument("--modes", default="path")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--list", action="store_true")
    a = ap.parse_args()
    if a.list:
        for k, v in VARIANTS.items():
            print(f"{k:14s} {v or '(the default)'}")
        return
    variants = a.variants.split(",")
    for v in variants:
        if v not in VARIANTS:
            ap.error(f"--variants: unknown {v!r} (--list shows them)")
    cases = [(v, md, s, d, g, seed) for v in variants for md in a.modes.split(",")
             for s, dirs in WINDS for d in dirs for g in GUSTS for seed in SEEDS]
    with ProcessPoolExecutor(a.jobs) as ex:
        rows = list(ex.map(_fly, cases))
    out: dict[tuple, list] = {}
    for v, md, s, g, rms, ok in rows:
        out.setdefault((v, md, s, g), []).append((rms, ok))
    print("| variant | mode | wind [m/s] | turbulence | flights | completed | "
          "path rms median [m] | max [m] |")
    print("|---|---|---|---|---|---|---|---|")
    for (v, md, s, g), r in out.items():
        e = np.array([x[0] for x in r])
        print(f"| {v} | {md} | {s:g} | {g} | {len(r)} | {sum(x[1] for x in r)}/{len(r)} | "
              f"{np.median(e):.2f} | {e.max():.2f} |")


if __name__ == "__main__":
    main()
