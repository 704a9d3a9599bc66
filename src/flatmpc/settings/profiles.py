"""Vehicle profiles: named sets of limits (``[limits] profile = "..."``, ``--profile``).

=============  ===========  =====  =========  ==========  =====  =====  ==========
profile        airspeed     bank   bank rate  speed rate  climb  sink   vert. acc.
=============  ===========  =====  =========  ==========  =====  =====  ==========
``aerosonde``  18-25 m/s    0.43   0.04 /s    0.2 m/s²    4 m/s  2 m/s  1 m/s²
``arduplane``  9-22 m/s     45°    0.6 /s     1.0 m/s²    5 m/s  5 m/s  1 m/s²
=============  ===========  =====  =========  ==========  =====  =====  ==========

``aerosonde`` (the default) is the chapter's Section 8.5 airframe with the vertical limits
of :class:`~flatmpc.settings.limits.Limits`. ``arduplane`` is a small fixed-wing UAV as
ArduPlane configures one by default (Plane 4.x parameter defaults: ``AIRSPEED_MIN`` 9 m/s,
``AIRSPEED_MAX`` 22 m/s, ``ROLL_LIMIT_DEG`` 45°, ``TECS_CLMB_MAX`` 5 m/s, ``TECS_SINK_MAX``
5 m/s; ArduPilot's ``ArduPlane/Parameters.cpp`` and ``libraries/AP_TECS/AP_TECS.cpp``).
ArduPlane leaves the roll rate unlimited by default (``RLL2SRV_RMAX`` = 0); the profile's
0.6 rad/s (34°/s) is a rate a small airframe rolls at comfortably, and its 1 m/s² of
airspeed rate and vertical acceleration keep the reference's demands smooth
(``TECS_VERT_ACC``'s 7 m/s² bounds TECS's corrections, not a reference).

A scenario's ``[limits]`` keys override its profile's values key by key.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from flatmpc.errors import ScenarioError
from flatmpc.settings.limits import Limits

__all__ = ["PROFILES", "profile_limits"]

#: The profiles' limits by name.
PROFILES: Mapping[str, Limits] = {
    "aerosonde": Limits(),
    "arduplane": Limits(airspeed_min=9.0, airspeed_max=22.0, bank=math.radians(45.0),
                        airspeed_rate=1.0, bank_rate=0.6, climb_rate=5.0, sink_rate=5.0,
                        vertical_accel=1.0),
}


def profile_limits(name: Any, where: str = "limits.profile") -> Limits:
    """The limits of profile ``name``.

    Raises
    ------
    ScenarioError
        ``name`` is not one of :data:`PROFILES` (the message lists them).
    """
    if not isinstance(name, str) or name not in PROFILES:
        raise ScenarioError(f"{where}: expected one of {', '.join(sorted(PROFILES))}, got {name!r}")
    return PROFILES[name]
