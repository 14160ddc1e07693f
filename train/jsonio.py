"""numpy → JSON: one encoder for every JSON file the tools write (results, configs,
benchmark figures)."""

from __future__ import annotations

import json

import numpy as np

__all__ = ["json_default", "to_jsonable"]


def json_default(o):
    """``json.dumps(..., default=json_default)``: numpy arrays and scalars, tuples and sets
    become lists and plain numbers.

    :raises TypeError: anything else (as ``json`` does without a ``default``).
    """
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, (tuple, set, frozenset)):
        return list(o)
    raise TypeError(f"Object of type {type(o).__name__} is not JSON serializable")


def to_jsonable(obj, fallback=None):
    """``obj`` as plain JSON values (what ``json.loads(json.dumps(obj))`` gives).

    :param fallback: how to write what :func:`json_default` does not know (e.g. ``str``);
        ``None``: raise ``TypeError``.
    """
    def default(o):
        try:
            return json_default(o)
        except TypeError:
            if fallback is None:
                raise
            return fallback(o)

    return json.loads(json.dumps(obj, default=default))
