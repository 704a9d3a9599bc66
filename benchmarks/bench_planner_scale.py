"""Planner growth with the mission's size: time and peak memory per plan, and refusals.

    python benchmarks/bench_planner_scale.py [--sizes 100,500,1000,2000,5000]

Each size plans a seeded random walk (``bench_planner.random_mission``: legs 400-700 m,
turns up to ±90°) in a fresh process, so the peak resident memory is that plan's alone.
Then the refusal: the same walks with a hairpin put in their middle (a leg of 20 m doubling
back), planned with ``detours = false`` (refused) and with detours (planned with a loop).
Prints a table; no assertion.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

CHILD = r"""
import json, resource, sys, time, warnings
import numpy as np
sys.path.insert(0, {bench!r})
from bench_planner import random_mission
from flatmpc.errors import InfeasibleTrajectoryError
from flatmpc.planning.planner import plan
from flatmpc.settings.scenario import Mission, PlannerSettings
warnings.simplefilter("ignore")
n, hairpin, detours = {n}, {hairpin}, {detours}
m = random_mission(n, seed=n)
if hairpin:
    w = m.waypoints.copy()
    k = n // 2
    d = w[k, :2] - w[k - 1, :2]
    e = d / np.linalg.norm(d)
    back = np.array([w[k, 0] + 20 * e[1], w[k, 1] - 20 * e[0], w[k, 2]])   # 20 m aside
    w = np.vstack([w[:k + 1], back[None, :], w[k:k + 1] - np.append(d, 0.0), w[k + 1:] + 0.0])
    m = Mission(m.start, w)
t = time.perf_counter()
try:
    p = plan(m, settings=PlannerSettings(detours=detours))
    out = {{"status": "planned", "detours": len(p.detours), "ok": bool(p.report.ok)}}
except InfeasibleTrajectoryError as e:
    out = {{"status": "refused", "reason": str(e)[:80]}}
out["s"] = time.perf_counter() - t
out["peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
out["waypoints"] = len(m.waypoints)
print(json.dumps(out))
"""


def run(n: int, hairpin: bool = False, detours: bool = True) -> dict:
    code = CHILD.format(bench=str(Path(__file__).resolve().parent), n=n, hairpin=hairpin,
                        detours=detours)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="100,500,1000,2000,5000")
    ap.add_argument("--refusal-sizes", default="100,500")
    args = ap.parse_args(argv)
    print("| waypoints | plan [s] | peak memory [MB] | result |\n|---|---|---|---|")
    for n in (int(x) for x in args.sizes.split(",")):
        r = run(n)
        print(f"| {r['waypoints']} | {r['s']:.1f} | {r['peak_mb']:.0f} | {r['status']} |")
    print("\n| waypoints (with a hairpin) | detours | time [s] | result |\n|---|---|---|---|")
    for n in (int(x) for x in args.refusal_sizes.split(",")):
        for det in (False, True):
            r = run(n, hairpin=True, detours=det)
            res = r["status"] + (f" ({r['detours']} detour(s))" if r["status"] == "planned" else "")
            print(f"| {r['waypoints']} | {'on' if det else 'off'} | {r['s']:.1f} | {res} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
