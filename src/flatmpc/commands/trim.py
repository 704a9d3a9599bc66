"""``flatmpc trim``: straight-and-level trim of the 6-DOF fixed-wing model, or of a JSBSim
aircraft with the autopilot designed for it (``--aircraft``)."""

from __future__ import annotations

import argparse
import json
import math

from flatmpc.errors import ScenarioError

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("trim", help="straight-and-level trim of the 6-DOF Aerosonde model or of "
                                    "a JSBSim aircraft",
                       description="Compute the straight-and-level trim of the 6-DOF model and "
                                   "print alpha, theta, the actuator settings and the residual; "
                                   "with --aircraft, trim a JSBSim aircraft and print the "
                                   "autopilot designed for it (the design a --plant jsbsim "
                                   "flight flies at that airspeed and altitude).")
    p.add_argument("--airspeed", type=float, default=None,
                   help="trim airspeed [m/s] (default 25, or 40 with --aircraft)")
    p.add_argument("--aircraft", metavar="NAME|DIR", default=None,
                   help="a JSBSim aircraft (shipped name or folder) instead of the Aerosonde")
    p.add_argument("--altitude", type=float, default=300.0,
                   help="altitude of a JSBSim aircraft's trim [m] (default 300)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flatmpc.models.fixedwing import trim

    if args.airspeed is None:
        args.airspeed = 25.0 if args.aircraft is None else 40.0
    if not math.isfinite(args.airspeed) or args.airspeed <= 0:
        raise ScenarioError(f"--airspeed: expected a finite airspeed > 0 m/s, got {args.airspeed}")
    if args.aircraft is not None:
        return _aircraft(args)
    tr = trim(args.airspeed)
    out = {"airspeed": tr.airspeed, "alpha": tr.alpha, "theta": tr.theta, "elevator": tr.elevator,
           "aileron": tr.aileron, "rudder": tr.rudder, "throttle": tr.throttle,
           "beta": tr.beta, "residual": tr.residual}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"trim at {tr.airspeed:.2f} m/s (straight and level):")
        for k in ("alpha", "theta", "beta", "elevator", "aileron", "rudder"):
            print(f"  {k:9s} {out[k]: .6f} rad ({math.degrees(out[k]): .3f} deg)")
        print(f"  throttle  {tr.throttle: .6f}")
        print(f"  residual  {tr.residual:.3e} (max |state derivative|, position excluded)")
    return 0


def _aircraft(args: argparse.Namespace) -> int:
    """Trim and design the autopilot of a JSBSim aircraft; print what was found."""
    from flatmpc.sim.jsbsim import design_autopilot

    if not math.isfinite(args.altitude) or args.altitude <= 0:
        raise ScenarioError(f"--altitude: expected a finite altitude > 0 m, got {args.altitude}")
    d = design_autopilot(args.aircraft, args.airspeed, args.altitude)
    if args.json:
        import dataclasses

        print(json.dumps({"aircraft": d.aircraft.label, "airspeed": d.airspeed,
                          "altitude": d.altitude, "trimmed": d.trimmed,
                          "trim": dataclasses.asdict(d.trim),
                          "coefficients": dataclasses.asdict(d.coefficients),
                          "gains": dataclasses.asdict(d.gains),
                          "turn_check": [list(t) for t in d.turn_check]}))
    else:
        print(d.summary())
    return 0
