"""``flatmpc trim``: straight-and-level trim of the 6-DOF fixed-wing model."""

from __future__ import annotations

import argparse
import json
import math

from flatmpc.errors import ScenarioError

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("trim", help="straight-and-level trim of the 6-DOF Aerosonde model",
                       description="Compute the straight-and-level trim of the 6-DOF model and "
                                   "print alpha, theta, the actuator settings and the residual.")
    p.add_argument("--airspeed", type=float, default=25.0, help="trim airspeed [m/s] (default 25)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flatmpc.models.fixedwing import trim

    if not math.isfinite(args.airspeed) or args.airspeed <= 0:
        raise ScenarioError(f"--airspeed: expected a finite airspeed > 0 m/s, got {args.airspeed}")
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
