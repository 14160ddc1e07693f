"""Stopping a long command without losing what it writes: Ctrl-C and SIGTERM as one
``KeyboardInterrupt``, held back while a file is written.

``solostep collect`` and ``solostep train`` run inside :func:`stop_signals_interrupt` (SIGTERM
from ``kill`` or a batch scheduler then stops them like Ctrl-C) and write each episode or
checkpoint inside :func:`signals_held`, so a file is written whole or not at all. Both work in
the main thread only (Python delivers signals there); elsewhere they change nothing.
"""

from __future__ import annotations

import contextlib
import signal
import threading

__all__ = ["STOP_SIGNALS", "last_stop_signal", "signals_held", "stop_signals_interrupt"]

#: The signals that stop a command.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)

#: Nesting depth of :func:`signals_held`, the signal that came meanwhile, and the name of the
#: last one turned into a ``KeyboardInterrupt`` (an interrupt raised inside a library call,
#: ``ray.wait`` say, can reach the caller as a new, bare ``KeyboardInterrupt``).
_STATE = {"depth": 0, "pending": None, "last": None}


def last_stop_signal() -> str | None:
    """``"SIGINT"`` or ``"SIGTERM"``: the signal last raised as ``KeyboardInterrupt`` here."""
    return _STATE["last"]


def _handler(signum, frame):
    name = signal.Signals(signum).name
    if _STATE["depth"]:
        _STATE["pending"] = name
        return
    _STATE["last"] = name
    raise KeyboardInterrupt(name)


@contextlib.contextmanager
def stop_signals_interrupt():
    """Within the block SIGINT and SIGTERM raise ``KeyboardInterrupt(name)`` (a signal this
    process ignores, such as SIGINT in a background job, stays ignored)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _STATE["last"] = None
    previous = {}
    for sig in STOP_SIGNALS:
        if signal.getsignal(sig) is not signal.SIG_IGN:
            previous[sig] = signal.signal(sig, _handler)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@contextlib.contextmanager
def signals_held(deliver: bool = True):
    """Hold the stop signals (under :func:`stop_signals_interrupt`) while the block runs; one
    that came meanwhile is raised as ``KeyboardInterrupt`` when the outermost block ends
    (``deliver=False``: only recorded in the yielded ``{"pending": name or None}``)."""
    _STATE["depth"] += 1
    state = {"pending": None}
    try:
        yield state
    finally:
        _STATE["depth"] -= 1
        if _STATE["depth"] == 0:
            state["pending"], _STATE["pending"] = _STATE["pending"], None
    if state["pending"] and deliver:
        _STATE["last"] = state["pending"]
        raise KeyboardInterrupt(state["pending"])
