"""Argument checks shared by the simulator, the walking runner and the Gymnasium env:
a ``ValueError`` that names the argument and its allowed range.

Numbers only: ``bool``, strings, complex numbers and ``None`` are refused, not converted
(``float("0.1")`` or ``float(True)`` would otherwise pass, and numpy would silently drop
the imaginary part of a complex array).
"""

from __future__ import annotations

import math
import numbers

import numpy as np

__all__ = ["check_range", "check_scalar", "check_vector", "is_real_number"]

#: numpy dtype kinds of real numbers: signed and unsigned integers, floats (not bool "b",
#: complex "c", strings "U"/"S", objects "O").
_REAL_KINDS = "iuf"
_KIND_NAMES = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "bytes", "O": "objects",
               "M": "dates", "m": "time deltas", "V": "raw bytes"}


def is_real_number(value) -> bool:
    """Whether ``value`` is one real number: a Python or numpy int or float (or a 0-d
    array of one), not a bool, string or complex number."""
    if isinstance(value, (bool, np.bool_)):
        return False
    if isinstance(value, numbers.Real):
        return True
    return isinstance(value, np.ndarray) and value.shape == () and value.dtype.kind in _REAL_KINDS


def check_scalar(name: str, value, lo: float, hi: float, lo_open: bool = False) -> float:
    """A finite real number in ``[lo, hi]`` (``(lo, hi]`` when ``lo_open``).

    :param name: argument name for the error message.
    :param value: value to check (an int or float; bools, strings and complex numbers are
        refused).
    :param lo: lower bound.
    :param hi: upper bound (inclusive).
    :param lo_open: whether ``lo`` itself is excluded.
    :returns: ``float(value)``.
    """
    interval = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"
    if not is_real_number(value):
        raise ValueError(f"{name} must be a finite number in {interval}, got {value!r}")
    v = float(value)
    bad_lo = v <= lo if lo_open else v < lo
    if not math.isfinite(v) or bad_lo or v > hi:
        raise ValueError(f"{name} must be finite in {interval}, got {value!r}")
    return v


def check_vector(name: str, value, shape: tuple[int, ...], what: str | None = None, *,
                 flatten: bool = False, finite: bool = True) -> np.ndarray:
    """A float64 array of real numbers of the given shape.

    :param name: argument name for the error message.
    :param value: array-like of ints or floats (bools, strings, complex numbers refused).
    :param shape: required shape.
    :param what: description in the messages (default: "an array of shape ``shape``").
    :param flatten: compare ``value``'s flattened form with ``shape`` (any nesting).
    :param finite: refuse NaN and inf.
    :returns: a new float64 array.
    """
    what = what or f"a finite real array of shape {shape}"
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):  # ragged nesting
        raise ValueError(f"{name} must be {what}, got {value!r}") from None
    kind_code = arr.dtype.kind
    if kind_code in _REAL_KINDS and not isinstance(value, np.ndarray) and _holds_bool(value):
        kind_code = "b"   # numpy turns (True, 0, 0) into integers
    if kind_code not in _REAL_KINDS:
        kind = _KIND_NAMES.get(kind_code, f"dtype {arr.dtype}")
        raise ValueError(f"{name} must be {what} (real numbers, not {kind}), got {value!r}")
    if flatten:
        arr = arr.reshape(-1)
    if arr.shape != tuple(shape):
        raise ValueError(f"{name} must be {what}, got shape {arr.shape}")
    arr = arr.astype(np.float64)
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be {what}, with no NaN or inf, got {arr.tolist()}")
    return arr


def _holds_bool(value) -> bool:
    """Whether a (nested) list or tuple holds a bool."""
    if isinstance(value, (bool, np.bool_)):
        return True
    if isinstance(value, (list, tuple)):
        return any(_holds_bool(v) for v in value)
    return isinstance(value, np.ndarray) and value.dtype.kind == "b"


def check_range(name: str, value, lo: float, hi: float, lo_open: bool = False) -> tuple[float, float]:
    """A ``(min, max)`` pair of real numbers with ``lo <= min <= max <= hi``."""
    arr = check_vector(name, value, (2,), "a (min, max) pair of numbers", flatten=True, finite=False)
    a = check_scalar(f"{name}[0] (min)", arr[0], lo, hi, lo_open)
    b = check_scalar(f"{name}[1] (max)", arr[1], lo, hi, lo_open)
    if a > b:
        raise ValueError(f"{name}: min {a:g} > max {b:g}")
    return a, b
