"""Argument checks of the ``solostep`` tools: one ``ValueError`` line that names the option,
the allowed range and the value given (``--n-steps must be > 0, got 0``)."""

from __future__ import annotations

import math
from numbers import Real

__all__ = ["check_number", "check_choice"]


def _bounds(lo: float | None, hi: float | None, lo_open: bool) -> str:
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}]"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo:g}"
    if hi is not None:
        return f"<= {hi:g}"
    return "a finite number"


def check_number(name: str, value, lo: float | None = None, hi: float | None = None, *,
                 lo_open: bool = False):
    """``value`` when it is a finite number in the bounds, else ``ValueError``.

    :param name: the option as the user wrote it (``--n-steps``), for the message.
    :param lo: lower bound (``None``: none); excluded when ``lo_open``.
    :param hi: upper bound, included (``None``: none).
    :raises ValueError: ``"{name} must be > 0, got {value}"`` (or ``>= lo``, ``<= hi``,
        ``in [lo, hi]``); NaN and ±inf never pass.
    """
    ok = isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(value)
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value <= hi
    if not ok:
        raise ValueError(f"{name} must be {_bounds(lo, hi, lo_open)}, got {value}")
    return value


def check_choice(name: str, value, choices) -> object:
    """``value`` when it is one of ``choices``, else ``ValueError`` listing them."""
    if value not in tuple(choices):
        raise ValueError(f"{name} must be one of {', '.join(map(str, choices))}, got {value!r}")
    return value
