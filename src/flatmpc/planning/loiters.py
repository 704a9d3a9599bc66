"""Loiters flown as circles: a mission file's loiter items turned into points on their circle.

An autopilot flies a loiter item (MAVLink's NAV_LOITER_TURNS, NAV_LOITER_TIME,
NAV_LOITER_TO_ALT, NAV_LOITER_UNLIM) around its position at a radius, clockwise for a
positive radius. :func:`expand_loiters` replaces each loiter's centre by points on that
circle (:func:`~flatmpc.planning.detours.circle_points`, six a turn), entered at the point
of the circle nearest the point before it, so that the planner passes them as waypoints:

* turns: the item's number of turns (at least one quarter);
* time: the turns its time lasts at the cruise speed;
* to altitude: a helix from the altitude of the point before to the item's, as many turns
  as the climb or sink limit needs at the cruise speed (at least one);
* unlimited: the mission ends there, after ``hold_s`` seconds of holding at the cruise
  speed (default: one turn; the autopilot would hold until told otherwise).

A radius of 0 (the autopilot's default) or one tighter than the vehicle turns comfortably
is the vehicle's loiter radius: a coordinated turn at mid-range airspeed and half the bank
limit (:func:`loiter_radius`; 59 m for the ``arduplane`` profile, ArduPlane's
``WP_LOITER_RAD`` default being 60 m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flatmpc.planning.detours import circle_points, comfortable_radius
from flatmpc.settings.limits import Limits
from flatmpc.settings.scenario import Mission

__all__ = ["Loiter", "expand_loiters", "loiter_radius"]

_PER_TURN = 6
_CLIMB_RESERVE = 1.3   # a loiter-to-altitude climbs at most 1/1.3 of the climb limit


@dataclass(frozen=True)
class Loiter:
    """A loiter item of a mission file.

    Attributes
    ----------
    waypoint : int
        Index of its centre in the mission's waypoints.
    kind : str
        ``"turns"``, ``"time"``, ``"to_altitude"`` or ``"unlimited"``.
    amount : float
        Turns (``"turns"``) or seconds (``"time"``); unused otherwise.
    radius : float
        Radius [m] as the item gives it (0: the vehicle's default).
    direction : int
        ``+1`` clockwise seen from above, ``-1`` counter-clockwise.
    """

    waypoint: int
    kind: str
    amount: float
    radius: float
    direction: int


def loiter_radius(limits: Limits) -> float:
    """The vehicle's loiter radius: a coordinated turn at mid-range airspeed and half the
    bank limit [m]."""
    return comfortable_radius(limits)


def expand_loiters(mission: Mission, loiters: tuple[Loiter, ...] | list[Loiter], limits: Limits,
                   cruise_speed: float | None = None,
                   hold_s: float | None = None) -> tuple[Mission, list[str]]:
    """The mission with each loiter's centre replaced by points on its circle.

    Parameters
    ----------
    mission : Mission
        The mission as read (a loiter's waypoint is its centre).
    loiters : sequence of Loiter
        The loiters, by waypoint index.
    limits : Limits
        The vehicle's limits (the default radius, the climb of a loiter to altitude).
    cruise_speed : float, optional
        The speed the loiter's time and climb are counted at (default: mid-range).
    hold_s : float, optional
        How long an unlimited loiter is held before the mission ends [s] (default: one
        turn).

    Returns
    -------
    mission : Mission
        The mission with the circles' points as waypoints, labelled ``"row 5 (loiter 3/7)"``;
        a mission ending with an unlimited loiter ends after its turn.
    notes : list of str
        A note per loiter whose radius was widened to what the vehicle flies.
    """
    if not loiters:
        return mission, []
    v = cruise_speed if cruise_speed is not None else 0.5 * (limits.airspeed_min + limits.airspeed_max)
    r_vehicle = loiter_radius(limits)
    by_wp = {lo.waypoint: lo for lo in loiters}
    pts = [mission.start[None, :]]
    labels: list[str] = []
    notes: list[str] = []
    wps = mission.waypoints
    for k, w in enumerate(wps):
        name = mission.point_name(k + 1)
        lo = by_wp.get(k)
        if lo is None:
            pts.append(w[None, :])
            labels.append(name)
            continue
        radius = lo.radius
        if radius < r_vehicle:
            if radius > 0:
                notes.append(f"{name}: loiter radius {radius:g} m widened to the vehicle's "
                             f"{r_vehicle:.0f} m")
            radius = r_vehicle
        prev = pts[-1][-1]
        h_prev, h = float(prev[2]), float(w[2])
        if lo.kind == "turns":
            turns = max(lo.amount, 0.25)
        elif lo.kind == "time":
            turns = max(lo.amount * v / (2 * math.pi * radius), 0.25)
        elif lo.kind == "to_altitude":
            rate = limits.climb_rate if h > h_prev else limits.sink_rate
            need = _CLIMB_RESERVE * abs(h - h_prev) / rate * v
            turns = max(1, math.ceil(need / (2 * math.pi * radius)))
        else:   # unlimited: held, then the mission ends (the autopilot would hold on)
            turns = 1.0 if hold_s is None else max(hold_s * v / (2 * math.pi * radius), 0.25)
        start_h = h_prev if lo.kind == "to_altitude" else h
        theta0 = math.atan2(prev[1] - w[1], prev[0] - w[0])
        circle = circle_points((float(w[0]), float(w[1])), radius, lo.direction, theta0, turns,
                               start_h, h, per_turn=_PER_TURN, include_start=True)
        if math.hypot(*(circle[0, :2] - prev[:2])) < 1.0:
            circle = circle[1:]      # the point before is on the circle already
        pts.append(circle)
        labels.extend(f"{name} (loiter {i + 1}/{len(circle)})" for i in range(len(circle)))
        if lo.kind == "unlimited":
            break
    out = np.vstack(pts)
    return Mission(out[0], out[1:], mission.start_heading, mission.start_airspeed,
                   tuple(labels)), notes
