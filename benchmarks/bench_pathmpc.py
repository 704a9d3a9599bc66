"""Per-step wall time of the path-following MPC modes (``path``, ``speed``, ``speed-linear``;
``speed-gradient`` is ``speed`` with its one-QP α step).

Run: ``python benchmarks/bench_pathmpc.py [--steps N] [--wind 5@90] [--repeat 3]``. The reference is the
paper scenario's (planned once); each mode flies it in closed loop on the 3-DOF plant under
the wind from the start on the path, and ``controller.step`` is timed (the plant is not):
re-timing (8.20), references, models and every QP solve of the step. BLAS is limited to
one thread. Each mode flies ``--repeat`` times and the flight with the lowest median is
reported (the least disturbed by other processes on a shared machine, as ``timeit``
does); prints its median and 99th percentile in ms, the median thread CPU time, and the targets
(``path`` <= 0.3 ms, ``speed`` and ``speed-linear`` <= 1 ms median); the tracking step is
timed the same way first, for scale (the machine's speed varies). No assertion.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
from threadpoolctl import threadpool_limits

from bench_mpc import timed_loop  # the same timed closed loop (this directory)
from flatmpc.commands.simulate import make_plant
from flatmpc.control.mpc.discretize import air_relative_reference
from flatmpc.control.mpc import TrackingMPC
from flatmpc.control.mpc import PathMPC, PathSettings, SpeedLinearMPC, SpeedMPC
from flatmpc.planning.planner import plan
from flatmpc.formats.scenario_file import load_scenario
from flatmpc.settings.wind import parse_wind

def _speed_gradient(traj, limits, settings) -> SpeedMPC:
    """``speed`` with its one-QP α step (``PathSettings(alpha_search="gradient")``)."""
    return SpeedMPC(traj, limits, settings, path=PathSettings(alpha_search="gradient"))


TARGET_MS = {"path": 0.3, "speed": 1.0, "speed-gradient": 1.0, "speed-linear": 1.0}
CLASSES = {"tracking": TrackingMPC, "path": PathMPC, "speed": SpeedMPC,
           "speed-gradient": _speed_gradient, "speed-linear": SpeedLinearMPC}


def bench(mode: str, scenario, traj, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Step times [s] of ``mode`` over ``steps`` closed-loop steps: wall clock and the
    thread's CPU time (which leaves out the time slices other processes take)."""
    ctrl = CLASSES[mode](traj, scenario.limits, scenario.controller)
    plant = make_plant(scenario)
    t0 = np.array([traj.t0])
    xw, uw = air_relative_reference(traj.system, traj.flags(t0, traj.system.q),
                                    scenario.simulation.wind.vector, traj.state(t0))
    va = float(np.clip(uw[0, 0], scenario.limits.airspeed_min, scenario.limits.airspeed_max))
    plant.reset(np.array([xw[0, 0], xw[0, 1], traj.altitude]), float(xw[0, 2]), va)
    Te = scenario.controller.Te
    ctrl.reset(traj.t0, plant.output(), np.array([va, 0.0]))
    return timed_loop(ctrl, plant, traj.t0, Te, steps)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=6000, help="closed-loop steps per mode (default 6000)")
    ap.add_argument("--wind", default="5@90", help="wind, e.g. 5@90 (default)")
    ap.add_argument("--repeat", type=int, default=3,
                    help="flights per mode; the one with the lowest median is reported (default 3)")
    args = ap.parse_args()
    sc = load_scenario("paper")
    sc = sc.with_(simulation=dataclasses.replace(sc.simulation, wind=parse_wind(args.wind)))
    with threadpool_limits(limits=1, user_api="blas"):
        traj = plan(sc.mission, sc.limits, sc.planner).trajectory
        print(f"paper reference, {args.steps} steps per mode, wind {sc.simulation.wind.label()}, "
              f"prediction steps {sc.controller.stage_dts}")
        for mode in CLASSES:
            runs = [bench(mode, sc, traj, args.steps) for _ in range(max(1, args.repeat))]
            wall, cpu = min(runs, key=lambda r: float(np.median(r[0])))
            ms = 1e3 * wall
            med, p99 = float(np.median(ms)), float(np.percentile(ms, 99))
            cpu_med = 1e3 * float(np.median(cpu))
            if mode in TARGET_MS:
                ok = "ok" if med <= TARGET_MS[mode] else "ABOVE TARGET"
                note = f"(target median <= {TARGET_MS[mode]} ms: {ok})"
            else:
                note = "(for scale: the tracking step on this machine now)"
            print(f"{mode:13s} step median {med:6.3f} ms  p99 {p99:6.3f} ms  "
                  f"(cpu median {cpu_med:6.3f} ms)  {note}")


if __name__ == "__main__":
    main()
