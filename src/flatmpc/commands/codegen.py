"""``flatmpc codegen``: write (and optionally build) the C project of a controller."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    from flatmpc.commands import add_plant_arguments, add_profile_argument

    from flatmpc.codegen import EXPORTABLE_MODES

    p = sub.add_parser(
        "codegen", help="generate the embedded C controller of a scenario (CMake project)",
        description="Plan the reference of SCENARIO and write a self-contained C99 project of "
                    "its controller: the reference (B-spline), the linearization tables, the "
                    "Voronoi cells, the re-timing, the wind estimator, the limits, the QP "
                    "(DAQP's sources on the condensed QP, or OSQP's own code generation) and "
                    "the fallback, with a benchmark and a unit test. Fly it with "
                    "`flatmpc simulate SCENARIO --controller DIR`.")
    p.add_argument("scenario", nargs="?", default="paper",
                   help="TOML file, mission file or built-in name (default: paper)")
    add_profile_argument(p)
    p.add_argument("--mode", required=True, choices=EXPORTABLE_MODES, help="controller to export")
    p.add_argument("--out", metavar="DIR", required=True, help="directory of the project")
    p.add_argument("--wind", metavar="DX,DY|SPEED@FROM_DEG", default=None,
                   help="steady wind of the benchmark's flight (the controller estimates the "
                        "wind itself; default: the scenario's)")
    add_plant_arguments(p, "plant the controller is identified on (turn gain, response delay, "
                           "gust lag; default: the scenario's)")
    p.add_argument("--check-termination", type=int, default=None, metavar="N",
                   help="OSQP's termination test every N iterations (default: the scenario's "
                        "controller.osqp_check_termination, 10; 1 is faster in calm air, "
                        "slower in turbulence)")
    p.add_argument("--qp-solver", choices=("daqp", "osqp"), default=None,
                   help="the QP's solver in C (default: the scenario's controller.qp_solver)")
    p.add_argument("--daqp-source", metavar="PATH", default=None,
                   help="DAQP's source distribution (daqp-VERSION.tar.gz or its folder), of "
                        "the installed daqp's version (default: $FLATMPC_DAQP_SOURCE, "
                        "flatmpc's cache, or pip download)")
    p.add_argument("--force", action="store_true", help="overwrite an existing project")
    p.add_argument("--build", action="store_true",
                   help="also build it with CMake (in DIR/build) and run its unit test")
    p.add_argument("--json", action="store_true", help="print the manifest as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flatmpc.codegen import build, generate
    from flatmpc.planning.planner import plan_scenario
    from flatmpc.formats.scenario_file import load_scenario
    from flatmpc.commands import print_warnings
    from flatmpc.commands.simulate import _override

    for name in ("gusts", "noise", "delay_steps", "nan_rate", "outlier_rate", "seed"):
        setattr(args, name, None)
    sc = _override(load_scenario(args.scenario, args.profile), args)
    if args.check_termination is not None:
        import dataclasses

        from flatmpc.errors import ScenarioError

        try:
            sc = sc.with_(controller=dataclasses.replace(
                sc.controller, osqp_check_termination=args.check_termination))
        except ScenarioError as e:
            raise ScenarioError(str(e).replace("controller.osqp_check_termination",
                                               "--check-termination")) from None
    if args.qp_solver is not None:
        import dataclasses

        sc = sc.with_(controller=dataclasses.replace(sc.controller, qp_solver=args.qp_solver))
    print_warnings("codegen", sc)
    traj = plan_scenario(sc)
    proj = generate(sc, traj, args.mode, args.out, force=args.force,
                    daqp_source=args.daqp_source)
    built = None
    if args.build:
        built = build(proj.path)
        r = subprocess.run([str(Path(proj.path) / "build" / "flatmpc_test")], capture_output=True,
                           text=True)
        if r.returncode != 0:
            sys.stderr.write(r.stdout)
            print(f"flatmpc codegen: the unit test of {proj.path} failed", file=sys.stderr)
            return 1
    if args.json:
        print(json.dumps({**proj.manifest, "path": str(proj.path),
                          "library": None if built is None else str(built)}))
    else:
        m = proj.manifest
        print(f"wrote {proj.path}: the {m['mode']} controller of {m['scenario']} "
              f"({m['horizon']} stages, QP {m['qp']['variables']} variables x "
              f"{m['qp']['constraints']} constraints, {m['n_lin']} cells)")
        if built is not None:
            print(f"built {built}; unit test passed. Benchmark: {proj.path}/build/flatmpc_bench")
        else:
            print(f"build: cmake -S {proj.path} -B {proj.path}/build && cmake --build "
                  f"{proj.path}/build && ctest --test-dir {proj.path}/build")
    return 0
