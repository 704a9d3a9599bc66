"""Generators of common mission shapes: random walks, S-turns, lawnmower surveys, figure-eights.

They build :class:`~flatmpc.settings.scenario.Mission` objects in the local frame (x north, y east,
altitude up) for examples, tests and benchmarks, and for users who want a survey pattern
without drawing it by hand. Every generator is deterministic (random walks take a seed).
"""

from __future__ import annotations

import math

import numpy as np

from flatmpc.errors import ScenarioError
from flatmpc.settings.scenario import Mission
from flatmpc.validate import integer, positive

__all__ = ["random_walk", "s_turns", "lawnmower", "figure_eight", "with_altitudes"]


def _mission(points: np.ndarray, altitude: float) -> Mission:
    pts = np.asarray(points, float)
    return Mission(np.array([pts[0, 0], pts[0, 1], altitude]), pts[1:])


def random_walk(n: int, seed: int = 0, leg: tuple[float, float] = (400.0, 700.0),
                turn_deg: float = 120.0, altitude: float = 150.0) -> Mission:
    """A seeded random walk of ``n`` waypoints from the origin, heading north first.

    Each leg's length is uniform in ``leg`` [m]; each heading change after the first leg
    is uniform in ``±turn_deg`` [deg].
    """
    integer("n", n, lo=1)
    lo, hi = (positive("leg[0]", leg[0]), positive("leg[1]", leg[1]))
    rng = np.random.default_rng(seed)
    psi, pts = 0.0, [np.zeros(2)]
    for i in range(n):
        if i:
            psi += rng.uniform(-1.0, 1.0) * math.radians(turn_deg)
        pts.append(pts[-1] + rng.uniform(lo, hi) * np.array([math.cos(psi), math.sin(psi)]))
    return _mission(np.array(pts), altitude)


def s_turns(pairs: int, turn_deg: float = 100.0, link: float = 400.0, leg: float = 600.0,
            altitude: float = 150.0) -> Mission:
    """``pairs`` S-turns: a turn of ``turn_deg`` one way, a short ``link`` [m], the same turn
    the other way, then a ``leg`` [m]; two opposite turns adding up to ``2·turn_deg``."""
    integer("pairs", pairs, lo=1)
    link, leg = positive("link", link), positive("leg", leg)
    a = math.radians(turn_deg)
    psi, pts = 0.0, [np.zeros(2), np.array([leg, 0.0])]
    for _ in range(pairs):
        for turn, d in ((a, link), (-a, leg)):
            psi += turn
            pts.append(pts[-1] + d * np.array([math.cos(psi), math.sin(psi)]))
    return _mission(np.array(pts), altitude)


def lawnmower(lanes: int, lane_length: float = 1000.0, spacing: float = 200.0,
              altitude: float = 150.0, lead_in: float = 400.0) -> Mission:
    """A survey of ``lanes`` parallel north–south lanes ``spacing`` [m] apart (stepping
    east), entered after a ``lead_in`` [m] straight; each lane end is a waypoint."""
    integer("lanes", lanes, lo=1)
    L, s, lead = (positive("lane_length", lane_length), positive("spacing", spacing),
                  positive("lead_in", lead_in))
    pts = [np.array([-lead, 0.0])]
    for i in range(lanes):
        y = i * s
        ends = (0.0, L) if i % 2 == 0 else (L, 0.0)
        pts += [np.array([ends[0], y]), np.array([ends[1], y])]
    return _mission(np.array(pts), altitude)


def figure_eight(radius: float = 300.0, points_per_loop: int = 8, loops: int = 1,
                 altitude: float = 150.0, lead_in: float = 400.0) -> Mission:
    """A figure-eight of two circles of ``radius`` [m] touching at the origin, flown
    ``loops`` times: the circle north of the origin, then the one south of it, in
    opposite senses, both entered heading east; ``points_per_loop`` waypoints per circle,
    ending back at the crossing. The start is ``lead_in`` [m] west of the crossing, heading
    east, so the vehicle enters the first circle from straight flight."""
    R = positive("radius", radius)
    n = integer("points_per_loop", points_per_loop, lo=4)
    integer("loops", loops, lo=1)
    lead = positive("lead_in", lead_in)
    pts = [np.array([0.0, -lead]), np.zeros(2)]
    th = 2 * np.pi * np.arange(1, n + 1) / n
    for _ in range(loops):
        # the circle centred (R, 0), from the origin heading east
        pts += list(np.column_stack([R - R * np.cos(th), R * np.sin(th)]))
        # the circle centred (−R, 0), heading east again at the crossing
        pts += list(np.column_stack([-R + R * np.cos(th), R * np.sin(th)]))
    return Mission(np.array([0.0, -lead, altitude]), np.array(pts[1:]), start_heading=math.pi / 2)


def with_altitudes(mission: Mission, altitudes: np.ndarray) -> Mission:
    """The same mission with the waypoints' altitudes replaced by ``altitudes`` [m]."""
    alt = np.asarray(altitudes, float)
    if alt.shape != (mission.waypoints.shape[0],):
        raise ScenarioError(f"altitudes: expected {mission.waypoints.shape[0]} values, got shape "
                            f"{alt.shape}")
    wps = np.column_stack([mission.waypoints[:, :2], alt])
    return Mission(mission.start, wps, mission.start_heading, mission.start_airspeed)
