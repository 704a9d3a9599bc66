"""What the 6-DOF Aerosonde under its autopilot holds in climbs and descents.

The source of the default vertical limits (:class:`flatmpc.settings.limits.Limits`): for each
airspeed the altitude command ramps at a constant rate (climb positive) for 60 s; after
20 s of settling it prints the throttle the airspeed loop needs and the airspeed and
altitude error it keeps. Throttle 0 with an airspeed above the command means the rate
cannot be held at that airspeed (it overspeeds at idle); throttle 1 means no reserve.

Run: ``python benchmarks/bench_climb.py``.
"""

from __future__ import annotations

import numpy as np

from flatmpc.sim.fixedwing import FixedWingPlant

RATES = (-4.0, -3.0, -2.0, -1.0, 2.0, 4.0, 6.0, 8.0)   # m/s, climb positive
AIRSPEEDS = (18.0, 21.5, 25.0)                         # m/s
DT = 0.01


def hold(va: float, rate: float, t_end: float = 60.0, settle: float = 20.0) -> dict[str, float]:
    """Fly a constant-rate altitude ramp at ``va``; statistics after ``settle`` s."""
    p = FixedWingPlant()
    p.reset(np.array([0.0, 0.0, 800.0]), 0.0, va)
    thr, vas, errs = [], [], []
    for k in range(int(t_end / DT)):
        t = k * DT
        p.command_altitude(800.0 + rate * t, rate)
        p.step(np.array([va, 0.0]), DT)
        if p.status != "ok":
            return {"throttle_min": np.nan, "throttle_max": np.nan, "airspeed_max": np.nan,
                    "h_err_max": np.nan, "status": p.status}
        if t >= settle:
            y = p.output()
            thr.append(p.delta[3])
            vas.append(y[4])
            errs.append(abs(y[3] - (800.0 + rate * (t + DT))))
    return {"throttle_min": min(thr), "throttle_max": max(thr), "airspeed_max": max(vas),
            "h_err_max": max(errs), "status": "ok"}


def main() -> None:
    print("airspeed  rate   throttle      airspeed_max  |h err| max")
    for va in AIRSPEEDS:
        for rate in RATES:
            r = hold(va, rate)
            print(f"{va:7.1f} {rate:+6.1f}   {r['throttle_min']:.2f}-{r['throttle_max']:.2f}"
                  f"     {r['airspeed_max']:7.2f}      {r['h_err_max']:.2f} m  {r['status']}")


if __name__ == "__main__":
    main()
