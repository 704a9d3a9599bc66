"""Validators of user input: each returns the checked value or raises
:class:`~flatmpc.errors.ScenarioError` with a message that names the field, the value and
what was expected.

Every settings dataclass and every loader checks its input with these, so that a message
reads the same wherever a value is given (a TOML key, an API argument, a CLI option).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from flatmpc.errors import ScenarioError

__all__ = ["integer", "number", "points", "positive", "table", "vector"]

_REAL = (int, float, np.integer, np.floating)


def _bounds(lo: float | None, hi: float | None, lo_open: bool) -> str:
    if lo is not None and hi is not None:
        return f" in {'(' if lo_open else '['}{lo:g}, {hi:g}]"
    if lo is not None:
        return f" {'>' if lo_open else '>='} {lo}"
    if hi is not None:
        return f" <= {hi}"
    return ""


def number(field: str, v: Any, *, lo: float | None = None, hi: float | None = None,
           lo_open: bool = False) -> float:
    """``v`` as a float if it is a finite real number within ``[lo, hi]`` (``(lo, hi]``
    with ``lo_open``; either bound may be omitted)."""
    if isinstance(v, bool) or not isinstance(v, _REAL) or not math.isfinite(v):
        raise ScenarioError(f"{field}: expected a finite number{_bounds(lo, hi, lo_open)}, "
                            f"got {v!r}")
    x = float(v)
    if (lo is not None and (x < lo or (lo_open and x == lo))) or (hi is not None and x > hi):
        raise ScenarioError(f"{field}: expected a value{_bounds(lo, hi, lo_open)}, got {x!r}")
    return x


def positive(field: str, v: Any) -> float:
    """``v`` as a float if it is a finite number > 0."""
    return number(field, v, lo=0.0, lo_open=True)


def integer(field: str, v: Any, *, lo: int | None = None) -> int:
    """``v`` as an int if it is an integer (not a bool, not a float) ``>= lo``."""
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise ScenarioError(f"{field}: expected an integer, got {v!r}")
    if lo is not None and v < lo:
        raise ScenarioError(f"{field}: expected an integer >= {lo}, got {v}")
    return int(v)


def vector(field: str, v: Any, n: int | tuple[int, ...]) -> np.ndarray:
    """``v`` as a float array if it is a sequence of ``n`` (or one of the lengths ``n``)
    finite numbers; an element at fault is named ``field[i]``."""
    ns = (n,) if isinstance(n, int) else n
    if not isinstance(v, (list, tuple, np.ndarray)) or np.ndim(v) != 1 or len(v) not in ns:
        exp = " or ".join(str(k) for k in ns)
        raise ScenarioError(f"{field}: expected a list of {exp} numbers, got {v!r}")
    return np.array([number(f"{field}[{i}]", x) for i, x in enumerate(v)])


def points(field: str, v: Any) -> np.ndarray:
    """A list of 2-D or 3-D points as an ``(n, 3)`` array; a missing altitude is NaN."""
    if not isinstance(v, (list, tuple, np.ndarray)):
        raise ScenarioError(f"{field}: expected a list of [north, east] or [north, east, "
                            f"altitude] points, got {v!r}")
    out = np.full((len(v), 3), np.nan)
    for i, p in enumerate(v):
        q = vector(f"{field}[{i}]", p, (2, 3))
        out[i, : q.size] = q
    return out


def table(where: str, v: Any, allowed: set[str]) -> Mapping[str, Any]:
    """``v`` if it is a mapping whose keys are all in ``allowed`` (a TOML table)."""
    if not isinstance(v, Mapping):
        raise ScenarioError(f"[{where}]: expected a table, got {v!r}")
    for k in v:
        if k not in allowed:
            raise ScenarioError(f"[{where}]: unknown key {k!r}; expected one of {sorted(allowed)}")
    return v


def positive_fields(obj: Any) -> None:
    """Every field of the dataclass ``obj`` is a finite number > 0, or a
    :class:`ScenarioError` names ``<Class>.<field>`` and the value."""
    import dataclasses

    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or v <= 0.0:
            raise ScenarioError(f"{type(obj).__name__}.{f.name}: expected a finite number > 0, "
                                f"got {v!r}")
