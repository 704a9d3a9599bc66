"""Grids of swept values: numbers, ranges and names given as text.

Grid syntax (:func:`parse_grid`, :func:`parse_directions`)
    A comma list of items; an item is a number ``v`` or a range ``start:stop:step``
    (``step > 0``), the values ``start, start + step, ...`` up to ``stop``, which is
    included when it lands on the grid (within ``1e-9 * step``): ``0:10:2`` is
    ``0, 2, 4, 6, 8, 10``; ``0:9:2`` is ``0, 2, 4, 6, 8``; ``0:10:5,7`` is ``0, 5, 7, 10``.
    Values are sorted and duplicates dropped. Wind directions are meteorological (the
    direction the wind blows FROM, degrees clockwise from north) and taken modulo 360,
    so ``0:360:45`` is the 8 directions ``0, 45, ..., 315``.

Every error is a :class:`~flatmpc.errors.SweepError` whose ``field`` is the ``field``
argument (the :class:`~flatmpc.sweep.SweepSpec` field the text is for).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from flatmpc.errors import SweepError

__all__ = ["GUST_PRESETS", "parse_grid", "parse_directions", "parse_names"]

#: Dryden gust presets of the 6-DOF plant.
GUST_PRESETS = ("none", "light", "moderate")

_MAX_VALUES = 100_000          # largest grid one text may expand to


def _number(field: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not math.isfinite(v):
        raise SweepError(field, f"expected a number or start:stop:step, got {text!r}")
    return v


def parse_grid(text: str, field: str = "grid") -> tuple[float, ...]:
    """Values of a grid: a comma list of numbers and ``start:stop:step`` ranges.

    Parameters
    ----------
    text : str
        The grid (syntax in :mod:`flatmpc.sweep.grid`), e.g. ``"0:10:2,15"``.
    field : str
        Name of the setting the grid is for, used in errors (e.g. ``"wind_speeds"``).

    Returns
    -------
    tuple of float
        Sorted, distinct values.

    Raises
    ------
    SweepError
        With ``field``, naming the offending text, if an item is not a number or a
        well-formed range, or the grid is empty or larger than 100 000 values.
    """
    if not isinstance(text, str) or not text.strip():
        raise SweepError(field, f"expected numbers or start:stop:step, got {text!r}")
    vals: list[float] = []
    for item in text.split(","):
        item = item.strip()
        if ":" not in item:
            vals.append(_number(field, item))
            continue
        parts = item.split(":")
        if len(parts) != 3:
            raise SweepError(field, f"expected a range start:stop:step, got {item!r}")
        a, b, s = (_number(field, p) for p in parts)
        if s <= 0:
            raise SweepError(field, f"expected a step > 0 in {item!r}, got {s:g}")
        if b < a:
            raise SweepError(field, f"expected stop >= start in {item!r}")
        n = math.floor((b - a) / s + 1e-9) + 1
        if n + len(vals) > _MAX_VALUES:
            raise SweepError(field, f"{item!r} expands to {n} values, more than {_MAX_VALUES}")
        # a + i*s rounded to 12 significant digits: 0:1:0.1 gives 0.3, not 0.30000000000000004
        vals.extend(float(f"{a + i * s:.12g}") for i in range(n))
    return tuple(sorted(set(vals)))


def parse_directions(text: str, field: str = "wind_from_deg") -> tuple[float, ...]:
    """Wind-from directions [deg]: :func:`parse_grid`, then modulo 360.

    Parameters
    ----------
    text : str
        The grid, e.g. ``"0:360:45"`` (8 directions) or ``"-90,450"`` (270 and 90).
    field : str
        Name of the setting, used in errors.

    Returns
    -------
    tuple of float
        Sorted, distinct directions in ``[0, 360)``.

    Raises
    ------
    SweepError
        As :func:`parse_grid`.
    """
    return tuple(sorted({float(f"{v % 360.0:.12g}") % 360.0 for v in parse_grid(text, field)}))


def parse_names(text: str, field: str, allowed: Sequence[str]) -> tuple[str, ...]:
    """A comma list of names, each one of ``allowed``.

    Parameters
    ----------
    text : str
        E.g. ``"tracking,l1"``.
    field : str
        Name of the setting, used in errors (e.g. ``"modes"``, ``"gusts"``).
    allowed : sequence of str
        The valid names.

    Returns
    -------
    tuple of str
        The names in the order given, duplicates dropped.

    Raises
    ------
    SweepError
        With ``field``, if the list is empty or a name is not in ``allowed``.
    """
    names = [s.strip() for s in str(text).split(",") if s.strip()]
    if not names:
        raise SweepError(field, f"expected a comma list of {', '.join(allowed)}, got {text!r}")
    for n in names:
        if n not in allowed:
            raise SweepError(field, f"expected a comma list of {', '.join(allowed)}, got {n!r}")
    return tuple(dict.fromkeys(names))
