"""Off-nominal campaign: the MPC modes against L1 on the 6-DOF plant in wind and turbulence,
and on the 3-DOF plant from a ring of starts off the path with several headings.

Prints, per class of flights and mode, the completion rate, the median and p95 of
``path_error_rms_m``, the worst waypoint miss, for the starts off the path the worst
miss of the waypoints after the capture and the median time to capture, and the largest
flight p99 of the controller step, in wall clock (``solve_ms_p99``) and in the thread's
CPU time (``step_cpu_ms_p99``, which leaves out what a shared machine gives to others),
and the largest flight p99 of the OSQP iterations of the QP a step applies
(``qp_iterations_p99``: the step's tail in a count that the machine's speed does not
change), as a Markdown table. The ring of starts is 50, 150 and 300 m outside the paper
loop from its point at 40 s (:func:`ring_start`; the start is that far from the whole
path).

    python benchmarks/bench_robust.py [--jobs 2] [--modes path,tracking,l1]
        [--directions 0,90,180,270] [--seeds 0] [--calm-seeds N] [--headings 0,90,180,270]
        [--only all|6dof|3dof] [--speeds 0,4,8] [--gusts light,moderate]
        [--offsets 50,150,300] [--bank-rate 0.04] [--noise SX,SY,SPSI,SH,SVA,SPHI]
        [--set FIELD=VALUE ...] [--out FILE.json] [--markdown PAGE]

A calm-air class has no wind directions, so it flies as many turbulence seeds as a windy
class has flights (``len(directions) × len(seeds)``: the ``--seeds``, then the next
integers; ``--calm-seeds N`` sets the number): with the full grid 24 flights per class,
not 3, whose median was one flight's.

``--set`` changes a field of the scenario's ``[controller]`` for every flight, e.g.
``--set tracking_retime=2`` or ``--set osqp_max_iter=100`` (the value is read as a
number, an integer where it has no decimal point, or as a tuple of numbers with commas:
``--set Q=10,300,0.1``; a word is a string: ``--set qp_solver=daqp``). ``--noise`` adds measurement noise to the 6-DOF
flights (their class is then named "..., noise").

Besides the modes of ``flatmpc simulate``, ``--modes`` takes ``speed-gradient``: the
``speed`` mode with its one-QP α step (``PathSettings(alpha_search="gradient")``), and
``compiled``: the exported C controller of ``--compiled DIR`` (a project of ``flatmpc
codegen --mode path --plant 6dof --out DIR --build``), flown through ctypes as ``flatmpc
simulate --controller DIR`` flies it; its rows are "path (C)". A project is made for one
plant, so ``--modes compiled`` flies either the 6-DOF grid (``--only 6dof``) or the 3-DOF
ring (``--only 3dof``, a project of ``--plant 3dof``), and refuses a project whose turn
gain, response delay, gust lag or gust filter differ from those identified for the
flights' plant and sensors.

The full grid of issue 13 (8 directions, 3 seeds) is ``--directions 0,45,90,135,180,225,270,315
--seeds 0,1,2 --headings 0,45,90,135,180,225,270,315``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from flatmpc.cli import join_negative_values


def _gradient_speed(sc, traj):
    """The ``speed`` mode with its one-QP α step (``--modes speed-gradient``), built as
    ``bench_pathmpc`` builds it."""
    from bench_pathmpc import _speed_gradient      # this script's folder is on sys.path

    return _speed_gradient(traj, sc.limits, sc.controller)


def _cpu_timed(mode: str, out: list[float], iters: list[int], compiled: str | None = None):
    """A ``controller_factory`` for :func:`flatmpc.sim.runner.run_case`: the controller of
    ``mode``, whose every step appends the thread's CPU time it took [s] to ``out`` and
    the OSQP iterations of the QP whose plan it applied to ``iters`` (an MPC mode; the
    ``speed`` mode's probes are not counted). With ``compiled``, the controller is the C
    library of that ``flatmpc codegen`` project, called through ctypes (no iterations).

    The flights' ``solve_ms_*`` are wall clock, which on a shared virtual machine also
    holds the time slices the host gives to others (steal) and the preemptions by other
    processes; the CPU time counts only what the step's thread ran (a machine slowed by
    its neighbours' use of caches and memory still shows in it)."""
    def factory(sc, traj):
        from flatmpc.control.modes import make_controller

        if compiled is not None:
            from flatmpc.codegen import CompiledController

            ctrl = CompiledController(compiled, traj)
        elif mode == "speed-gradient":
            ctrl = _gradient_speed(sc, traj)
        else:
            ctrl = make_controller(mode, sc, traj)
        inner = ctrl.step

        def step(t, y):
            c0 = time.thread_time()
            u = inner(t, y)
            out.append(time.thread_time() - c0)
            sol = getattr(ctrl, "last_solution", None)
            if sol is not None:
                iters.append(sol.iterations)
            return u

        ctrl.step = step
        return ctrl
    return factory


def _fly(case: dict) -> dict:
    from threadpoolctl import threadpool_limits

    from flatmpc.planning.planner import plan
    from flatmpc.sim.runner import run_case
    from flatmpc.formats.scenario_file import load_scenario
    from flatmpc.settings.wind import Wind

    with threadpool_limits(1):
        sc = load_scenario("paper")
        sim = dataclasses.replace(sc.simulation, plant=case["plant"], gusts=case["gusts"],
                                  seed=case["seed"], noise_std=case.get("noise"),
                                  wind=Wind.from_meteo(case["wind"], math.radians(case["from"])))
        sc = sc.with_(simulation=sim)
        if case.get("controller"):                 # a variant of the controller's settings
            sc = sc.with_(controller=dataclasses.replace(sc.controller, **case["controller"]))
        if case.get("bank_rate") is not None:      # the planner, the MPC and L1 alike
            sc = sc.with_(limits=dataclasses.replace(sc.limits, bank_rate=case["bank_rate"]))
        traj = plan(sc.mission, sc.limits, sc.planner).trajectory
        start = heading = None
        if case.get("offset") is not None:
            start = ring_start(traj, case["offset"])
            heading = math.radians(case["heading"])
        mode = case.get("run_mode") or ("speed" if case["mode"] == "speed-gradient"
                                        else case["mode"])
        cpu: list[float] = []
        iters: list[int] = []
        t0 = time.perf_counter()
        res, m = run_case(sc, traj, mode, start, heading,
                          controller_factory=_cpu_timed(case["mode"], cpu, iters,
                                                        case.get("compiled")))
        wall = time.perf_counter() - t0
        cpu_ms = 1e3 * np.asarray(cpu)
        extra = {"step_cpu_ms_median": float(np.median(cpu_ms)),
                 "step_cpu_ms_p99": float(np.percentile(cpu_ms, 99))}
        if iters:               # the step's tail in a measure no machine's speed changes
            extra.update(qp_iterations_median=float(np.median(iters)),
                         qp_iterations_p99=float(np.percentile(iters, 99)))
        if start is not None:
            extra.update(after_capture(traj, res, m))
    return {**case, **m.to_dict(), **extra, "wall": wall}


#: Virtual time of the path point the ring of starts is placed around [s]: on the top leg
#: (waypoints 1 → 2), where a start up to 300 m outside the loop is that far from the
#: whole path (at 20 s, 300 m out is 263 m from the last leg, which crosses the first).
RING_T = 40.0


def calm_seeds(seeds: list[int], n: int) -> list[int]:
    """The ``n`` turbulence seeds of a calm-air class: ``seeds``, then the integers after
    the largest (a calm class has no directions, so it would fly only ``len(seeds)``
    flights where a windy one flies ``len(directions) × len(seeds)``)."""
    out = list(seeds[:n])
    nxt = max(seeds) + 1
    while len(out) < n:
        out.append(nxt)
        nxt += 1
    return out


def ring_start(traj, offset: float) -> np.ndarray:
    """The start ``offset`` m outside the paper loop (right of the direction of travel) of
    the path point at :data:`RING_T`; checked to be ``offset`` from the whole path."""
    from flatmpc.control.closest_point import ClosestPoint

    t = np.array([RING_T])
    z, zd = traj.flat(t)[0], traj.flat(t, 1)[0]
    n = np.array([-zd[1], zd[0]]) / math.hypot(*zd)      # right of travel: outside the loop
    p = z + offset * n
    cp = ClosestPoint(traj)
    cp.reset(p)
    if abs(cp.distance - offset) > 1.0:
        raise RuntimeError(f"ring start {offset} m: nearest path point {cp.distance:.0f} m away")
    return np.array([*p, traj.altitude])


def after_capture(traj, res, m) -> dict:
    """When the vehicle joined the path (the first time it is within 2 m of it for the
    next 10 s), and the worst miss of the waypoints the reference reaches after that."""
    from flatmpc.sim.metrics import path_distance

    d = path_distance(traj, res.y[:, :2], extend_end=True)
    k = int(round(10.0 / res.Te))
    cap = None
    for i in np.flatnonzero(d < 2.0):
        if d[i:i + k].max() < 2.0:
            cap = i
            break
    if cap is None:
        return {"capture_s": math.nan, "late_miss_m": math.inf, "late_waypoints": 0}
    wt = np.asarray(traj.waypoint_times)[1:]
    late = np.asarray(m.waypoint_miss_m)[wt > res.tau[cap]]
    return {"capture_s": float(res.t[cap] - res.t[0]),
            "late_miss_m": float(late.max()) if late.size else 0.0,
            "late_waypoints": int(late.size)}


def _max_of(rows: list[dict], key: str) -> str:
    """The largest ``key`` of the flights that have it (L1 has no QP), or "–"."""
    v = [r[key] for r in rows if key in r]
    return f"{max(v):.0f}" if v else "–"


def _table(rows: list[dict]) -> str:
    out = ["| class | mode | flights | completed | path rms median [m] | path rms p95 [m] "
           "| worst waypoint miss [m] | worst miss after capture [m] | capture median [s] "
           "| bank at rate limit, median [%] | step p99 max [ms] | step CPU p99 max [ms] "
           "| QP iterations p99 max |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    classes: dict[str, list[dict]] = {}
    for r in rows:
        classes.setdefault(r["class"], []).append(r)
    for cl, rs in classes.items():
        for mode in dict.fromkeys(r["mode"] for r in rs):
            g = [r for r in rs if r["mode"] == mode]
            e = np.array([r["path_error_rms_m"] for r in g])
            late = [r["late_miss_m"] for r in g if "late_miss_m" in r]
            cap = [r["capture_s"] for r in g if "capture_s" in r]
            after = (f"{max(late):.3g} | {np.nanmedian(cap):.0f}" if late and np.isfinite(cap).any()
                     else f"{max(late):.3g} | –" if late else "– | –")
            out.append(f"| {cl} | {mode} | {len(g)} | {sum(r['completed'] for r in g)}/{len(g)} "
                       f"| {np.median(e):.3g} | {np.percentile(e, 95):.3g} "
                       f"| {max(r['max_waypoint_miss_m'] for r in g):.3g} | {after} "
                       f"| {100 * np.median([r['bank_rate_saturation'] for r in g]):.0f} "
                       f"| {max(r['solve_ms_p99'] for r in g):.2f} "
                       f"| {max(r['step_cpu_ms_p99'] for r in g):.2f} "
                       f"| {_max_of(g, 'qp_iterations_p99')} |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--modes", default="path,tracking,l1")
    ap.add_argument("--directions", default="0,90,180,270")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--calm-seeds", type=int, default=None, metavar="N",
                    help="turbulence seeds of a calm-air class (default: as many flights as a "
                         "windy class, directions x seeds: --seeds, then the next integers)")
    ap.add_argument("--headings", default="0,90,180,270")
    ap.add_argument("--out", default=None, help="also write every flight's row to FILE.json")
    ap.add_argument("--markdown", metavar="PAGE", default=None,
                    help="also write the table as a results page (docs/results/robust-flight.md)")
    ap.add_argument("--only", choices=("all", "6dof", "3dof"), default="all",
                    help="fly only the 6-DOF turbulence grid or only the 3-DOF ring of starts")
    ap.add_argument("--speeds", default="0,4,8", help="6-DOF wind speeds [m/s]")
    ap.add_argument("--gusts", default="light,moderate", help="6-DOF turbulence classes")
    ap.add_argument("--bank-rate", type=float, default=None,
                    help="bank-rate limit [rad/s] for the planner, the MPC and L1 (default: the "
                         "scenario's, the chapter's 0.04)")
    ap.add_argument("--offsets", default="50,150,300", help="3-DOF distances of the starts [m]")
    ap.add_argument("--noise", default=None, metavar="SX,SY,SPSI,SH,SVA,SPHI",
                    help="6-DOF measurement noise standard deviations (m, rad, m/s), as "
                         "`flatmpc simulate --noise` (default: none)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="a controller field for every flight (repeatable)")
    ap.add_argument("--compiled", metavar="DIR", default=None,
                    help="the project of `flatmpc codegen --plant 6dof` (or 3dof) that "
                         "`--modes compiled` flies on that plant's flights (rows 'MODE (C)'; "
                         "--set does not reach it)")
    # `--noise -1,0,...` as the CLI reads it (argparse alone takes -1,0,... for an option)
    a = ap.parse_args(join_negative_values(sys.argv[1:]))
    controller = {}
    for item in a.set:
        key, sep, val = item.partition("=")
        if not sep or not key:
            ap.error(f"--set: expected FIELD=VALUE, got {item!r}")
        try:
            nums = tuple(int(v) if v.strip().lstrip("+-").isdigit() else float(v)
                         for v in val.split(","))     # "100" an integer, "0.5" a number
        except ValueError:
            if not val.isidentifier():
                ap.error(f"--set {key}: expected a number, numbers with commas or a word, "
                         f"got {val!r}")
            nums = (val,)                               # a word: qp_solver=daqp
        controller[key] = nums[0] if len(nums) == 1 else nums
    # --set and --noise are checked once here, on the settings every flight starts from
    from flatmpc.errors import FlatMPCError, ScenarioError
    from flatmpc.formats.scenario_file import load_scenario

    paper = load_scenario("paper")
    if controller:
        try:
            dataclasses.replace(paper.controller, **controller)
        except ScenarioError as e:
            ap.error(f"--set: {e}")
        except TypeError as e:
            ap.error(f"--set: not a controller field ({e})")
    noise = None
    if a.noise is not None:                # parsed as `flatmpc simulate --noise`, checked
        from flatmpc.commands.simulate import parse_noise   # by the simulation settings

        try:
            noise = parse_noise(a.noise)
            dataclasses.replace(paper.simulation, noise_std=noise)
        except ScenarioError as e:
            ap.error(str(e))
    modes = a.modes.split(",")
    compiled_mode = None
    if ("compiled" in modes) != (a.compiled is not None):
        ap.error("--modes compiled and --compiled DIR go together")
    if a.compiled is not None:
        from flatmpc.codegen import CompiledController, manifest_mismatches
        from flatmpc.planning.planner import plan

        try:
            manifest = CompiledController.manifest_of(a.compiled)
        except FlatMPCError as e:
            ap.error(f"--compiled: {e}")
        compiled_mode = manifest["mode"]
        if a.only == "all":
            ap.error("--modes compiled flies the plant its project was generated for: add "
                     "--only 6dof (the grid) or --only 3dof (the ring)")
        # the project's identified turn gain, delay, lag and gust filter must be the flights'
        plant = a.only
        sim = dataclasses.replace(paper.simulation, plant=plant,
                                  noise_std=noise if plant == "6dof" else None)
        flight = paper.with_(simulation=sim)
        bad = manifest_mismatches(manifest, flight,
                                  plan(flight.mission, flight.limits, flight.planner).trajectory,
                                  a.compiled)
        if bad:
            ap.error("--compiled: " + "; ".join(bad))
    dirs = [float(v) for v in a.directions.split(",")]
    seeds = [int(v) for v in a.seeds.split(",")]
    if a.calm_seeds is not None and a.calm_seeds < 1:
        ap.error(f"--calm-seeds: expected at least 1, got {a.calm_seeds}")
    calm = calm_seeds(seeds, len(dirs) * len(seeds) if a.calm_seeds is None else a.calm_seeds)
    cases = []
    for gusts in (a.gusts.split(",") if a.only != "3dof" else ()):
        for speed in (float(v) for v in a.speeds.split(",")):
            for d in (dirs if speed else [0.0]):
                for seed in (seeds if speed else calm):
                    for mode in modes:
                        cls = f"6dof, {speed:g} m/s, {gusts}" + (", noise" if noise else "")
                        cases.append({"class": cls, "plant": "6dof",
                                      "gusts": gusts, "seed": seed, "wind": speed, "from": d,
                                      "mode": mode, "bank_rate": a.bank_rate,
                                      "noise": noise, "controller": controller})
    for off in ((float(v) for v in a.offsets.split(",")) if a.only != "6dof" else ()):
        for hd in (float(v) for v in a.headings.split(",")):
            for mode in modes:
                cases.append({"class": f"3dof, start {off:g} m off", "plant": "3dof",
                              "gusts": "none", "seed": 0, "wind": 0.0, "from": 0.0,
                              "mode": mode, "offset": off, "heading": hd,
                              "bank_rate": a.bank_rate, "controller": controller})
    for c in cases:                # the C rows: the project's mode, through its library
        if c["mode"] == "compiled":
            c.update(mode=f"{compiled_mode} (C)", run_mode=compiled_mode, compiled=a.compiled,
                     controller={})
    t0 = time.perf_counter()
    with ProcessPoolExecutor(a.jobs) as ex:
        rows = list(ex.map(_fly, cases))
    wall = time.perf_counter() - t0
    table = _table(rows)
    print(table)
    print(f"\n{len(rows)} flights on {a.jobs} workers in {wall:.0f} s")
    if a.markdown:
        from results_page import header, write      # this script's folder is on sys.path

        write(a.markdown, "\n".join([
            header("Robust flight (off nominal)", "bench_robust.py", None, wall),
            f"{len(rows)} flights. The 6-DOF classes fly the paper mission in steady wind "
            "(speed, from each direction of `--directions`) and Dryden turbulence (seeds of "
            "`--seeds`; a calm class as many seeds as a windy class has flights); the 3-DOF "
            "classes start 50, 150 and 300 m outside the paper loop with each heading of "
            "`--headings` (`ring_start`). Per class and mode: the completion, the median "
            "and p95 of the path error rms, the worst waypoint miss, for the starts off the "
            "path the worst miss after the capture (within 2 m of the path for 10 s) and "
            "the median time to it, the median share of commands at the bank-rate limit, "
            "the largest flight p99 of the step in wall clock and in the thread's CPU time, "
            "and of the QP's iterations. Metrics: the Metrics reference page.",
            "", table]))
    if a.out:
        with open(a.out, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
