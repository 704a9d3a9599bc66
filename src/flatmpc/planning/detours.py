"""Detours: loops, turns and helices where a mission's leg is too short for what it asks.

An autopilot flies any waypoint sequence: a hairpin tighter than its turn circle or a
climb too steep for its leg is flown with a loop or circles. The flat planner passes
every waypoint at the limits' pace, so such a leg has no trajectory as written. This
module finds those legs and adds **via points** that give the flat spline room:

* ``"turn"``: the leg's Dubins path (:mod:`flatmpc.planning.dubins`) at a comfortable
  radius between the poses the mission implies at its ends (the heading at a waypoint is
  the bisector of its two legs, or the incoming leg's direction at a turn sharper than
  120°): a loop or a wide turn where the chord is too short for the heading change.
  Via points lie inside its arcs, at most a quarter turn apart.
* ``"helix"``: full circles at the leg's lower end (its start for a climb, its end for a
  descent), tangent to the path there, as many as the altitude change needs at the climb
  or sink limit at a mid-range airspeed.

Via points share the leg's altitude change in proportion to the path length. The planner
(:func:`flatmpc.planning.planner.plan`) plans through them and verifies the result like any
plan; the trajectory it returns keeps only the mission's own waypoints, and reports each
detour (:class:`Detour`). :func:`circle_points` is the circle primitive both use (and the
mission readers' loiters).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flatmpc.models.uav3dof import G
from flatmpc.planning.altitude import VerticalSpec
from flatmpc.planning.dubins import dubins_path
from flatmpc.settings.limits import Limits

__all__ = ["Detour", "LegNeeds", "circle_points", "comfortable_radius", "find_detours",
           "insert_detours", "point_headings", "turn_radius"]

_SHARP_TURN = 2.0 * math.pi / 3      # a waypoint turning more keeps its incoming heading
_VIA_MAX_ANGLE = math.pi / 2         # largest arc between via points [rad]
_VIA_MIN_ANGLE = math.radians(20)    # an arc smaller than this gets no via point
_DETOUR_BANK = 0.5                   # fraction of the bank limit a detour's circles use
_CLIMB_RESERVE = 1.4                 # a helix gives the climb this times its least path
_LOOP_SLACK = 0.5 * math.pi          # Dubins turning beyond the leg's own: a loop [rad]
_HELIX_POINTS = 6                    # via points per turn of a helix


@dataclass(frozen=True)
class Detour:
    """A detour the planner added to one leg of the mission.

    Attributes
    ----------
    kind : str
        ``"turn"`` (a loop or a wide turn on the leg's Dubins path) or ``"helix"``
        (circles to climb or descend); ``"turn+helix"`` for both.
    leg : int
        The leg: from the mission's point ``leg`` to ``leg + 1`` (0 is the start).
    start, end : str
        The names of the leg's two points (a mission file's rows, or ``"waypoint k"``).
    reason : str
        Why the leg needs it, in words.
    radius : float
        Radius of the detour's arcs and circles [m].
    turns : int
        Full circles of the helix (0 without one).
    extra_length : float
        Length of the detour's path beyond the leg's chord [m] (as planned by the detour's
        geometry; the flown spline differs by the smoothing of its corners).
    points : ndarray (m, 3)
        The via points (north, east, altitude) [m].
    """

    kind: str
    leg: int
    start: str
    end: str
    reason: str
    radius: float
    turns: int
    extra_length: float
    points: np.ndarray = field(repr=False)

    def describe(self) -> str:
        """One line for a warning: where, what, why and how much longer."""
        what = {"turn": "a turn", "helix": f"a helix of {self.turns} turn(s)",
                "turn+helix": f"a turn and a helix of {self.turns} turn(s)"}[self.kind]
        return (f"detour between {self.start} and {self.end}: {what} of radius "
                f"{self.radius:.0f} m, {self.extra_length:.0f} m longer than the leg "
                f"({self.reason})")

    def as_dict(self) -> dict:
        """JSON-ready fields (``points`` as lists)."""
        return {"kind": self.kind, "leg": self.leg, "from": self.start, "to": self.end,
                "reason": self.reason, "radius_m": self.radius, "turns": self.turns,
                "extra_length_m": self.extra_length,
                "points": np.asarray(self.points, float).round(3).tolist()}


def turn_radius(speed: float, bank: float) -> float:
    """Radius of a coordinated turn at airspeed ``speed`` [m/s] and bank ``bank`` [rad] in
    still air: ``v² / (g tan Φ)`` [m]."""
    return speed * speed / (G * math.tan(bank))


def circle_points(center: tuple[float, float], radius: float, direction: int,
                  start_angle: float, turns: float, h_start: float, h_end: float,
                  per_turn: int = 4, include_start: bool = False,
                  include_end: bool = True) -> np.ndarray:
    """Points on a circle (or a helix) flown from ``start_angle`` for ``turns`` turns.

    Parameters
    ----------
    center : (float, float)
        Centre (north, east) [m].
    radius : float
        Radius [m], > 0.
    direction : int
        ``+1`` clockwise seen from above (a right turn), ``-1`` counter-clockwise.
    start_angle : float
        Polar angle of the first point around the centre, from north toward east [rad].
    turns : float
        Number of turns, > 0 (fractions allowed).
    h_start, h_end : float
        Altitudes at the first and the last point [m], linear in between.
    per_turn : int
        Points per turn (4: every quarter turn).
    include_start, include_end : bool
        Whether the first / last point is returned.

    Returns
    -------
    ndarray (m, 3)
        North, east, altitude of the points in flight order.
    """
    n = max(1, int(math.ceil(per_turn * turns - 1e-9)))
    frac = np.linspace(0.0, 1.0, n + 1)
    if not include_start:
        frac = frac[1:]
    if not include_end:
        frac = frac[:-1]
    ang = start_angle + direction * 2.0 * math.pi * turns * frac
    return np.column_stack([center[0] + radius * np.cos(ang), center[1] + radius * np.sin(ang),
                            h_start + (h_end - h_start) * frac])


def _wrap(a: np.ndarray | float) -> np.ndarray | float:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def point_headings(points: np.ndarray, heading0: float) -> np.ndarray:
    """The heading the mission implies at each point: ``heading0`` at the start, the
    bisector of the two legs at an intermediate waypoint (the incoming leg's direction
    where it turns more than 120°), the last leg's direction at the end [rad]."""
    d = np.diff(points[:, :2], axis=0)
    chi = np.arctan2(d[:, 1], d[:, 0])
    psi = np.empty(points.shape[0])
    psi[0] = heading0
    psi[-1] = chi[-1]
    turn = _wrap(chi[1:] - chi[:-1])
    psi[1:-1] = np.where(np.abs(turn) > _SHARP_TURN, chi[:-1], chi[:-1] + 0.5 * turn)
    return psi


@dataclass
class LegNeeds:
    """What one leg needs, as the geometry found it and the planner's retries widened it."""

    turn_scale: float = 0.0     # 0: no turn detour; else factor on the detour radius
    extra_turns: int = 0        # helix turns beyond the first estimate
    helix: bool = False


def comfortable_radius(limits: Limits) -> float:
    """The radius the vehicle circles at comfortably: a coordinated turn at mid-range
    airspeed and half the bank limit [m] (the detours' circles, the loiters' default)."""
    return turn_radius(0.5 * (limits.airspeed_min + limits.airspeed_max),
                       _DETOUR_BANK * limits.bank)


def find_detours(points: np.ndarray, heading0: float, limits: Limits,
                 name_of: Callable[[int], str], forced: dict[int, LegNeeds] | None = None,
                 ) -> list[Detour]:
    """The detours a mission needs before any planning (and those ``forced`` by earlier
    refusals).

    Parameters
    ----------
    points : ndarray (n, 3)
        The start and the waypoints: north, east, altitude [m].
    heading0 : float
        Heading at the start [rad].
    limits : Limits
        The vehicle's limits.
    name_of : callable
        Name of point ``i`` in messages.
    forced : dict, optional
        What each leg needs, by leg: the planner's record across its retries (legs a plan
        failed next to); updated in place with what the geometry asks for.

    Returns
    -------
    list of Detour
        In leg order. A leg gets a turn detour where even the tightest turn's Dubins path
        (slowest airspeed, full bank) needs a loop, and a helix where its climb needs a
        path more than 1.5 times its chord at the slowest airspeed.
    """
    forced = {} if forced is None else forced
    psi = point_headings(points, heading0)
    r_tight = turn_radius(limits.airspeed_min, limits.bank)
    v_design = 0.5 * (limits.airspeed_min + limits.airspeed_max)
    r_design = max(comfortable_radius(limits), 1.2 * r_tight)
    chord = np.hypot(*np.diff(points[:, :2], axis=0).T)
    # each leg's least climb time at the climb or sink limit (the planner's own bound);
    # a helix where its path at the slowest airspeed exceeds 1.5 chords, which flags
    # every leg vertical_spec refuses (that check leaves out the 10 % reserve)
    t_climb = VerticalSpec(points[:, 2], 0.0, 0.0, limits).min_durations(0.0)
    out = []
    for i in range(len(points) - 1):
        need = forced.setdefault(i, LegNeeds())
        a = (float(points[i, 0]), float(points[i, 1]), float(psi[i]))
        b = (float(points[i + 1, 0]), float(points[i + 1, 1]), float(psi[i + 1]))
        if need.turn_scale == 0.0:
            tight = dubins_path(a, b, r_tight)
            chi = math.atan2(b[1] - a[1], b[0] - a[0])
            own = abs(_wrap(chi - a[2])) + abs(_wrap(b[2] - chi))
            if tight.turning > own + _LOOP_SLACK:
                need.turn_scale = 1.0
        if t_climb[i] * limits.airspeed_min > 1.5 * chord[i]:
            need.helix = True
        if need.turn_scale == 0.0 and not need.helix and need.extra_turns == 0:
            continue
        d = _build(i, points, a, b, r_design, need, limits, v_design, float(t_climb[i]), name_of)
        if len(d.points):          # a turn on a leg whose Dubins path is straight adds nothing
            out.append(d)
    return out


def _build(i: int, points: np.ndarray, a: tuple, b: tuple, r_design: float, need: LegNeeds,
           limits: Limits, v_design: float, t_climb: float,
           name_of: Callable[[int], str]) -> Detour:
    h0, h1 = float(points[i, 2]), float(points[i + 1, 2])
    chord = math.hypot(b[0] - a[0], b[1] - a[1])
    radius = r_design * max(need.turn_scale, 1.0)
    # the horizontal path: the Dubins path (a turn detour) or the chord
    xy, s = [], []
    if need.turn_scale > 0.0:
        path = dubins_path(a, b, radius)
        length = path.length
        for s0, s1, _k in path.arcs():
            ang = (s1 - s0) / radius
            if ang < _VIA_MIN_ANGLE:
                continue
            n = int(math.ceil(ang / _VIA_MAX_ANGLE))
            ss = s0 + (np.arange(n) + 0.5) * (s1 - s0) / n
            keep = (ss > 0.5 * radius) & (ss < length - 0.5 * radius)
            for sv, p in zip(ss[keep], path.sample(ss[keep])):
                if s and sv - s[-1] < 0.5 * radius:
                    continue
                xy.append(p[:2])
                s.append(float(sv))
    else:
        length = chord
    # the helix: whole turns at the lower end, tangent to the path there
    dh = h1 - h0
    turns = 0
    helix_pts = np.zeros((0, 2))
    helix_s = np.zeros(0)
    if need.helix or need.extra_turns:
        need_len = _CLIMB_RESERVE * t_climb * v_design
        turns = max(1, int(math.ceil((need_len - length) / (2 * math.pi * radius)))) + need.extra_turns
        at_start = dh >= 0
        x, y, psi = a if at_start else b
        # turn toward the side of the leg's other end (or right on a straight leg)
        ox, oy = (b[0] - x, b[1] - y) if at_start else (x - a[0], y - a[1])
        side = 1 if math.cos(psi) * oy - math.sin(psi) * ox >= 0 else -1
        cx, cy = x - side * radius * math.sin(psi), y + side * radius * math.cos(psi)
        theta0 = math.atan2(y - cy, x - cx)
        pts = circle_points((cx, cy), radius, side, theta0, turns, 0.0, 0.0,
                            per_turn=_HELIX_POINTS, include_start=not at_start,
                            include_end=at_start)
        helix_pts = pts[:, :2]
        quarter = 2 * math.pi * radius / _HELIX_POINTS
        helix_len = 2 * math.pi * radius * turns
        if at_start:
            helix_s = quarter * np.arange(1, len(pts) + 1)
            s = [sv + helix_len for sv in s]
        else:
            helix_s = length + quarter * np.arange(len(pts))
        length += helix_len
    all_xy = np.vstack([np.asarray(xy).reshape(-1, 2), helix_pts]) if len(helix_pts) else \
        np.asarray(xy).reshape(-1, 2)
    all_s = np.concatenate([np.asarray(s, float), helix_s])
    order = np.argsort(all_s, kind="stable")
    all_xy, all_s = all_xy[order], all_s[order]
    alts = h0 + dh * all_s / max(length, 1e-9)
    kind = "+".join(k for k, on in (("turn", need.turn_scale > 0), ("helix", turns > 0)) if on)
    reasons = []
    if need.turn_scale > 0:
        reasons.append(f"a leg of {chord:.0f} m is too short for its heading change at the "
                       f"bank and bank-rate limits")
    if turns:
        reasons.append(f"the {'climb' if dh > 0 else 'descent'} of {abs(dh):.0f} m needs "
                       f"{t_climb:.0f} s at the {'climb' if dh > 0 else 'sink'} limit")
    return Detour(kind, i, name_of(i), name_of(i + 1), "; ".join(reasons), float(radius), int(turns),
                  float(length - chord), np.column_stack([all_xy, alts]))


def insert_detours(points: np.ndarray, detours: list[Detour]) -> tuple[np.ndarray, np.ndarray]:
    """The mission's points with each detour's via points after its leg's first point.

    Returns
    -------
    points : ndarray (m, 3)
        Start, waypoints and via points in flight order.
    source : ndarray (m,) of int
        For each point, its index in ``points`` (``>= 0``) or ``-1 - leg`` for a via point
        of leg ``leg``.
    """
    by_leg = {d.leg: d for d in detours}
    rows, src = [], []
    for i, p in enumerate(points):
        rows.append(p[None, :])
        src.append(i)
        d = by_leg.get(i)
        if d is not None and len(d.points):
            rows.append(np.asarray(d.points, float))
            src.extend([-1 - i] * len(d.points))
    return np.vstack(rows), np.asarray(src, int)
