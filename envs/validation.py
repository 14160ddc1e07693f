"""Argument checks shared by the simulator, the walking runner and the Gymnasium env:
a ``ValueError`` that names the argument and its allowed range."""

from __future__ import annotations

import math

import numpy as np


def check_scalar(name: str, value, lo: float, hi: float, lo_open: bool = False) -> float:
    """A finite number in ``[lo, hi]`` (``(lo, hi]`` when ``lo_open``).

    :param name: argument name for the error message.
    :param value: value to check.
    :param lo: lower bound.
    :param hi: upper bound (inclusive).
    :param lo_open: whether ``lo`` itself is excluded.
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number, got {value!r}") from None
    bad_lo = v <= lo if lo_open else v < lo
    if not math.isfinite(v) or bad_lo or v > hi:
        interval = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"
        raise ValueError(f"{name} must be finite in {interval}, got {value!r}")
    return v


def check_range(name: str, value, lo: float, hi: float, lo_open: bool = False) -> tuple[float, float]:
    """A ``(min, max)`` pair with ``lo <= min <= max <= hi``."""
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (min, max) pair of numbers, got {value!r}") from None
    if arr.size != 2:
        raise ValueError(f"{name} must be a (min, max) pair, got {value!r}")
    a = check_scalar(f"{name}[0] (min)", arr[0], lo, hi, lo_open)
    b = check_scalar(f"{name}[1] (max)", arr[1], lo, hi, lo_open)
    if a > b:
        raise ValueError(f"{name}: min {a:g} > max {b:g}")
    return a, b
