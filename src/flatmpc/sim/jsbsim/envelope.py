"""Can this aircraft fly these limits? Checked with JSBSim's own trim, before a flight.

Each question is a trim in calm air at the mission's altitude:

* the slowest turn: ``airspeed_min`` at full ``bank`` needs the lift of level flight at
  ``airspeed_min / sqrt(cos bank)`` (load factor ``1 / cos bank``), so the level trim
  must converge there (it fails beyond the wing's maximum lift);
* the fastest: the level trim at ``airspeed_max`` must converge (it fails where the
  throttle would pass 1);
* a climb or a descent the reference flies: the trim at the mid airspeed on the
  flight-path angle ``asin(ḣ / v)`` must converge (throttle in [0, 1]);
* the bank rate: the steady roll rate at full aileron, ``a_φ2 / a_φ1`` of the design's
  linearisation, must reach the ``bank_rate`` limit.

Where one fails, the limit the aircraft does fly is found by a scan in steps of
:data:`SCAN_STEP` m/s and named in the error.
"""

from __future__ import annotations

import math
from typing import Any

from flatmpc.errors import ScenarioError
from flatmpc.sim.jsbsim.fdm import Aircraft, started, trim

__all__ = ["check_envelope", "check_roll_rate", "check_vertical", "SCAN_STEP"]

#: Step of the scans that find the limit an aircraft flies [m/s].
SCAN_STEP = 0.5

_DT = 0.005


def check_envelope(aircraft: Aircraft | str, airspeed: tuple[float, float], bank: float,
                   altitude: float) -> None:
    """Refuse an airspeed box and bank the aircraft cannot fly at ``altitude``.

    Raises
    ------
    ScenarioError
        Naming the limit, the value, and the value the aircraft flies.
    """
    ac = Aircraft.resolve(aircraft)
    lo, hi = float(airspeed[0]), float(airspeed[1])
    fdm = started(ac, _DT, 0.5 * (lo + hi), altitude, spin_up=5)
    n = 1.0 / math.cos(bank)
    v_turn = lo * math.sqrt(n)
    if trim(fdm, v_turn, altitude) is None:
        v = v_turn
        while v < 3.0 * hi and trim(fdm, v, altitude) is None:
            v += SCAN_STEP
        if v >= 3.0 * hi:
            raise ScenarioError(f"simulation.aircraft: {ac.label} trims in level flight at no "
                                f"airspeed from {v_turn:.1f} to {3 * hi:.0f} m/s at "
                                f"{altitude:.0f} m")
        raise ScenarioError(
            f"limits.airspeed_min = {lo:g} m/s with limits.bank = {math.degrees(bank):.0f} deg: "
            f"{ac.label} cannot turn so slowly (at that bank its wing needs the lift of level "
            f"flight at {v_turn:.1f} m/s; it trims from {v:.1f} m/s): raise airspeed_min to "
            f">= {v / math.sqrt(n):.1f} m/s or lower the bank")
    if trim(fdm, hi, altitude) is None:
        v = hi
        while v > lo and trim(fdm, v, altitude) is None:
            v -= SCAN_STEP
        raise ScenarioError(
            f"limits.airspeed_max = {hi:g} m/s: {ac.label} does not reach it in level flight at "
            f"{altitude:.0f} m (it trims up to {v:.1f} m/s): lower airspeed_max to <= {v:.1f} "
            f"m/s")


def check_vertical(aircraft: Aircraft | str, airspeed: float, altitude: float,
                   climb: float, sink: float) -> None:
    """Refuse a reference that climbs at ``climb`` or sinks at ``sink`` [m/s] (both ≥ 0)
    faster than the aircraft can at ``airspeed`` and ``altitude``.

    Raises
    ------
    ScenarioError
        Naming the rate the reference needs and the rate the aircraft holds.
    """
    ac = Aircraft.resolve(aircraft)
    fdm = started(ac, _DT, airspeed, altitude, spin_up=5)
    for rate, sign, what in ((climb, 1.0, "climb"), (sink, -1.0, "sink")):
        if rate <= 1e-3:
            continue
        if trim(fdm, airspeed, altitude, gamma=sign * math.asin(min(rate / airspeed, 0.9))) \
                is not None:
            continue
        r = rate
        while r > 0.0 and trim(fdm, airspeed, altitude,
                               gamma=sign * math.asin(min(r / airspeed, 0.9))) is None:
            r -= SCAN_STEP
        field = "limits.climb_rate" if what == "climb" else "limits.sink_rate"
        raise ScenarioError(
            f"{field}: the reference needs a {what} of {rate:.1f} m/s; {ac.label} holds at most "
            f"{max(r, 0.0):.1f} m/s at {airspeed:.1f} m/s and {altitude:.0f} m: lower {field} to "
            f"<= {max(r, 0.0):.1f} m/s and plan again")


def check_roll_rate(design: Any, bank_rate: float) -> None:
    """Refuse a bank-rate limit [rad/s] above the aircraft's steady roll rate at full
    aileron at the design point (``design``: an
    :class:`~flatmpc.sim.jsbsim.design.AircraftDesign`).

    Raises
    ------
    ScenarioError
        Naming ``limits.bank_rate``, its value and the rate the aircraft rolls at.
    """
    c = design.coefficients
    p_max = abs(c.a_phi2) / c.a_phi1 if c.a_phi1 > 0.0 else math.inf
    if bank_rate > p_max:
        raise ScenarioError(
            f"limits.bank_rate = {bank_rate:g} rad/s: {design.aircraft.label} rolls at most "
            f"{p_max:.2f} rad/s at full aileron at {design.airspeed:.1f} m/s: lower bank_rate "
            f"to <= {p_max:.2f} rad/s")
