"""Argument checks of the ``solostep`` tools: one ``ValueError`` line that names the option,
the allowed range and the value given (``--n-steps must be > 0, got 0``)."""

from __future__ import annotations

import math
import os
from numbers import Real

__all__ = ["MAX_EPISODES", "MAX_SEED", "check_choice", "check_episodes", "check_folder", "check_number",
           "check_seeds"]

#: The most episodes one command runs: a 10 s episode takes seconds of wall time, so this
#: is days of both cores; beyond it a typo, not a plan.
MAX_EPISODES = 100_000
#: Seeds are 32-bit unsigned: numpy's generators and the scenario draws take them so.
MAX_SEED = 2**32 - 1


def _num(value: float) -> str:
    """A bound as written: integers whole (``4294967295``), other numbers short (``0.5``)."""
    return str(value) if isinstance(value, int) else f"{value:g}"


def _bounds(lo: float | None, hi: float | None, lo_open: bool) -> str:
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{_num(lo)}, {_num(hi)}]"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {_num(lo)}"
    if hi is not None:
        return f"<= {_num(hi)}"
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


def check_episodes(value, name: str = "--episodes") -> int:
    """``value`` when it is a count of episodes in ``[1, MAX_EPISODES]``, else ``ValueError``."""
    return int(check_number(name, value, 1, MAX_EPISODES))


def check_seeds(name: str, seed, count: int = 1) -> range:
    """The seeds ``seed, seed + 1, …`` of ``count`` episodes (a lazy ``range``) when they all
    lie in ``[0, MAX_SEED]``, else ``ValueError`` naming ``name``."""
    check_number(name, seed, 0, MAX_SEED - count + 1)
    return range(int(seed), int(seed) + count)


def check_folder(name: str, path) -> None:
    """``ValueError`` when ``path`` exists and is not a folder (it is made where it is missing)."""
    if os.path.exists(path) and not os.path.isdir(path):
        raise ValueError(f"{name} {str(path)!r} exists and is not a folder")
