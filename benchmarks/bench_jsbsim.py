"""JSBSim aircraft: every MPC mode against L1, calm, steady wind and turbulence, in one run.

Each aircraft flies its own scenario (limits from its model, see the scenario files):

    python benchmarks/bench_jsbsim.py                       # c172p and J3Cub, 3 seeds
    python benchmarks/bench_jsbsim.py --aircraft c172p --seeds 1 --modes path,l1
    python benchmarks/bench_jsbsim.py --jobs 2 --markdown out/jsbsim.md

Prints one row per case and mode: completed, path error rms and max [m], and the ratio of
the mode's rms to L1's on the same case; then, per aircraft, condition and mode, the median
over the seeds of that ratio.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = {"c172p": ROOT / "scenarios" / "c172p.toml", "J3Cub": ROOT / "scenarios" / "j3cub.toml"}
CONDITIONS = {"calm": (0.0, 0.0, "none"), "wind 8@225": (8.0, 225.0, "none"),
              "light": (4.0, 225.0, "light"), "moderate": (4.0, 225.0, "moderate")}


def fly(job: tuple[str, str, str, int, str]) -> dict:
    import flatmpc as fm
    from flatmpc.errors import FlatMPCError
    from flatmpc.formats.scenario_file import load_scenario
    from flatmpc.settings.wind import Wind

    aircraft, cond, mode, seed, scenario = job
    speed, from_deg, gusts = CONDITIONS[cond]
    sc = load_scenario(scenario)
    sim = dataclasses.replace(sc.simulation, plant="jsbsim", aircraft=aircraft, gusts=gusts,
                              seed=seed, wind=Wind.from_meteo(speed, math.radians(from_deg)))
    sc = dataclasses.replace(sc, simulation=sim)
    try:
        traj = fm.plan_scenario(sc)
        _, m = fm.run_case(sc, traj, mode)
    except FlatMPCError as exc:
        return {"job": job, "error": str(exc)}
    return {"job": job, "completed": m.completed, "rms": m.path_error_rms_m,
            "max": m.path_error_max_m}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--aircraft", default="c172p,J3Cub")
    ap.add_argument("--modes", default="tracking,path,speed-linear,l1")
    ap.add_argument("--conditions", default=",".join(CONDITIONS))
    ap.add_argument("--seeds", type=int, default=3, help="seeds 1..N of the turbulent cases")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--markdown", metavar="FILE", help="also write the tables to FILE")
    args = ap.parse_args(argv)
    modes = [m for m in args.modes.split(",") if m]
    if "l1" not in modes:
        modes.append("l1")
    jobs = []
    for ac in args.aircraft.split(","):
        for cond in args.conditions.split(","):
            seeds = range(1, args.seeds + 1) if CONDITIONS[cond][2] != "none" else [0]
            for seed in seeds:
                for mode in modes:
                    jobs.append((ac, cond, mode, seed, str(SCENARIOS[ac])))
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.jobs) as ex:
        results = list(ex.map(fly, jobs))
    wall = time.perf_counter() - t0
    by = {r["job"][:4]: r for r in results}
    from results_page import header, write          # this script's folder is on sys.path

    lines = [header("JSBSim aircraft", "bench_jsbsim.py", argv, wall,
                    ("numpy", "jsbsim", "daqp")),
             "Every MPC mode and L1 on the c172p and J3Cub scenarios (`scenarios/c172p.toml`, "
             "`scenarios/j3cub.toml`), calm, in steady wind and in JSBSim's light and moderate "
             "turbulence; `rms / L1` is the flight's path error rms over L1's on the same case.",
             "",
             "| aircraft | condition | seed | mode | completed | rms [m] | max [m] | rms / L1 |",
             "|---|---|---|---|---|---|---|---|"]
    ratios: dict[tuple[str, str, str], list[float]] = {}
    for r in results:
        ac, cond, mode, seed = r["job"][:4]
        if "error" in r:
            lines.append(f"| {ac} | {cond} | {seed} | {mode} | refused: {r['error']} | | | |")
            continue
        l1 = by.get((ac, cond, "l1", seed), {})
        ratio = r["rms"] / l1["rms"] if l1.get("rms") else float("nan")
        if mode != "l1":
            ratios.setdefault((ac, cond, mode), []).append(ratio)
        lines.append(f"| {ac} | {cond} | {seed} | {mode} | {r['completed']} | {r['rms']:.3f} | "
                     f"{r['max']:.2f} | {ratio:.2f} |")
    lines += ["", "| aircraft | condition | mode | median rms / L1 | worst rms / L1 |",
              "|---|---|---|---|---|"]
    for (ac, cond, mode), v in ratios.items():
        lines.append(f"| {ac} | {cond} | {mode} | {statistics.median(v):.2f} | {max(v):.2f} |")
    text = "\n".join(lines)
    print(text)
    if args.markdown:
        write(args.markdown, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
