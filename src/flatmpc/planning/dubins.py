"""Dubins paths: the shortest planar paths between two poses with a bounded curvature.

A Dubins path (L. E. Dubins, *Am. J. Math.* 79, 1957) joins a start pose ``(x, y, Ψ)`` to a
goal pose with arcs of one radius ``R`` and straight segments, in one of six words: four
arc-straight-arc (``RSR``, ``LSL``, ``RSL``, ``LSR``) and two arc-arc-arc (``RLR``,
``LRL``). The closed forms are those of A. M. Shkel and V. Lumelsky, "Classification of
the Dubins set", *Robotics and Autonomous Systems* 34 (2001), in the normalised frame
where the goal lies on the first axis at ``d = D / R``.

Frames: x north, y east, heading ``Ψ`` from north toward east, so a turn that makes Ψ grow
is a **right** turn (``+1``) and one that makes it shrink a left turn (``-1``). The
planner uses these paths for the topology of its detours (:mod:`flatmpc.planning.detours`):
where a loop is needed and on which side; the flat spline then passes through points of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["DubinsPath", "dubins_path"]

_TWO_PI = 2.0 * math.pi


def _mod(a: float) -> float:
    return a % _TWO_PI


@dataclass(frozen=True)
class DubinsPath:
    """One Dubins path.

    Attributes
    ----------
    start : tuple of float
        Start pose ``(x, y, Ψ)`` [m, m, rad].
    radius : float
        Turn radius [m].
    word : str
        The path's word in the heading convention above: ``"R"`` (right arc), ``"L"``
        (left arc), ``"S"`` (straight), e.g. ``"RSL"``.
    params : tuple of float
        Each segment's length divided by the radius (an arc's angle [rad]).
    """

    start: tuple[float, float, float]
    radius: float
    word: str
    params: tuple[float, float, float]

    @property
    def length(self) -> float:
        """Length of the path [m]."""
        return self.radius * float(sum(self.params))

    @property
    def turning(self) -> float:
        """Total absolute heading change along the path [rad]."""
        return float(sum(p for w, p in zip(self.word, self.params) if w != "S"))

    def arcs(self) -> list[tuple[float, float, int]]:
        """The arcs as ``(s_begin, s_end, direction)`` in path length [m] (``+1`` right,
        ``-1`` left)."""
        out, s = [], 0.0
        for w, p in zip(self.word, self.params):
            L = p * self.radius
            if w != "S":
                out.append((s, s + L, 1 if w == "R" else -1))
            s += L
        return out

    def _segments(self) -> list[tuple[float, float, float, float, float, str]]:
        """Each segment as ``(s0, length, x0, y0, Ψ0, letter)``."""
        out, s0 = [], 0.0
        x, y, psi = self.start
        R = self.radius
        for w, p in zip(self.word, self.params):
            L = p * R
            out.append((s0, L, x, y, psi, w))
            x, y, psi = _advance(x, y, psi, w, L, R)
            s0 += L
        return out

    def sample(self, s: np.ndarray) -> np.ndarray:
        """Poses ``(x, y, Ψ)`` at path lengths ``s`` [m] (clipped to ``[0, length]``),
        shape ``(len(s), 3)``."""
        s = np.clip(np.atleast_1d(np.asarray(s, float)), 0.0, self.length)
        segs = self._segments()
        starts = np.array([g[0] for g in segs])
        idx = np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(segs) - 1)
        out = np.empty((s.size, 3))
        for i, (s0, _L, x, y, psi, w) in enumerate(segs):
            sel = idx == i
            out[sel] = np.column_stack(_advance(x, y, psi, w, s[sel] - s0, self.radius))
        return out

    def end(self) -> tuple[float, float, float]:
        """The pose at the path's end."""
        s0, L, x, y, psi, w = self._segments()[-1]
        x, y, psi = _advance(x, y, psi, w, L, self.radius)
        return float(x), float(y), float(psi)


def _advance(x, y, psi, w: str, ds, R: float):  # noqa: ANN001, ANN202 - floats or arrays
    """The pose after ``ds`` along a segment of letter ``w`` from ``(x, y, Ψ)``."""
    if w == "S":
        return x + ds * np.cos(psi), y + ds * np.sin(psi), psi + 0.0 * ds
    k = 1.0 if w == "R" else -1.0
    cx, cy = x - k * R * np.sin(psi), y + k * R * np.cos(psi)    # centre on the turn's side
    ang = psi + k * ds / R
    return cx + k * R * np.sin(ang), cy - k * R * np.cos(ang), ang


def _words(d: float, a: float, b: float) -> list[tuple[str, tuple[float, float, float]]]:
    """The feasible words in the normalised frame, in the classical convention where
    ``L`` turns counter-clockwise (makes the angle grow)."""
    sa, sb, ca, cb = math.sin(a), math.sin(b), math.cos(a), math.cos(b)
    cab = math.cos(a - b)
    out = []
    p2 = 2 + d * d - 2 * cab + 2 * d * (sa - sb)           # LSL
    if p2 >= 0:
        th = math.atan2(cb - ca, d + sa - sb)
        out.append(("LSL", (_mod(-a + th), math.sqrt(p2), _mod(b - th))))
    p2 = 2 + d * d - 2 * cab + 2 * d * (sb - sa)           # RSR
    if p2 >= 0:
        th = math.atan2(ca - cb, d - sa + sb)
        out.append(("RSR", (_mod(a - th), math.sqrt(p2), _mod(-b + th))))
    p2 = -2 + d * d + 2 * cab + 2 * d * (sa + sb)          # LSR
    if p2 >= 0:
        p = math.sqrt(p2)
        th = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        out.append(("LSR", (_mod(-a + th), p, _mod(-b + th))))
    p2 = -2 + d * d + 2 * cab - 2 * d * (sa + sb)          # RSL
    if p2 >= 0:
        p = math.sqrt(p2)
        th = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        out.append(("RSL", (_mod(a - th), p, _mod(b - th))))
    c = (6 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8      # RLR
    if abs(c) <= 1:
        p = _mod(_TWO_PI - math.acos(c))
        t = _mod(a - math.atan2(ca - cb, d - sa + sb) + p / 2)
        out.append(("RLR", (t, p, _mod(a - b - t + p))))
    c = (6 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8      # LRL
    if abs(c) <= 1:
        p = _mod(_TWO_PI - math.acos(c))
        t = _mod(-a + math.atan2(cb - ca, d + sa - sb) + p / 2)
        out.append(("LRL", (t, p, _mod(b - a - t + p))))
    return out


def dubins_path(start: tuple[float, float, float], goal: tuple[float, float, float],
                radius: float) -> DubinsPath:
    """The shortest Dubins path from pose ``start`` to pose ``goal`` at turn ``radius``.

    Parameters
    ----------
    start, goal : (float, float, float)
        Poses ``(x, y, Ψ)``: north, east [m] and heading from north toward east [rad].
    radius : float
        Turn radius [m], > 0.

    Returns
    -------
    DubinsPath
        The shortest of the feasible words (each candidate is checked to end at ``goal``).

    Raises
    ------
    ValueError
        A non-finite pose or a radius that is not > 0.
    """
    if not (math.isfinite(radius) and radius > 0):
        raise ValueError(f"radius: expected a finite value > 0 m, got {radius}")
    if not all(math.isfinite(v) for v in (*start, *goal)):
        raise ValueError(f"poses: expected finite values, got {start} and {goal}")
    # the classical closed forms measure angles counter-clockwise in the (x, y) plane, as
    # Ψ is here (from x toward y): their counter-clockwise arc "L" is a right turn here
    x0, y0, p0 = start
    x1, y1, p1 = goal
    dx, dy = x1 - x0, y1 - y0
    d = math.hypot(dx, dy) / radius
    th = math.atan2(dy, dx) if d > 0 else 0.0
    a, b = _mod(p0 - th), _mod(p1 - th)
    best: DubinsPath | None = None
    for word, params in _words(d, a, b):
        ours = word.translate(str.maketrans("LR", "RL"))
        path = DubinsPath((float(x0), float(y0), float(p0)), float(radius), ours,
                          tuple(float(p) for p in params))
        ex, ey, ep = path.end()
        err = math.hypot(ex - x1, ey - y1) / radius + abs((ep - p1 + math.pi) % _TWO_PI - math.pi)
        if err > 1e-6:
            continue   # a word whose closed form does not reach the goal
        if best is None or path.length < best.length:
            best = path
    if best is None:   # pragma: no cover - the four CSC words always include a solution
        raise ValueError(f"no Dubins path from {start} to {goal} at radius {radius}")
    return best
