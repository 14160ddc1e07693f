"""Heuristic footholds: Raibert + capture point (``docs/robot.md``, "Locomotion references").

Per foot, in the horizontal frame (base yaw only, origin at the base)::

    p = shoulder + (t_stance/2)·v + k·(v − v_cmd) + ½·√(h/g)·(v × ω_cmd)

with ``v`` the **measured** base velocity (the formula of ``docs/robot.md`` and the QRW code; the first
term is *not* ``(t_stance/2)·v_cmd``), ``v_cmd``/``ω_cmd`` the command. The deviation
``p − shoulder`` is clamped to ``±max_offset`` per axis. The foothold is then carried along
the base motion predicted over the foot's remaining swing time at the measured constant
twist ``(v, wz)``: the base moves along the exact arc and the shoulder-plus-offset vector is
rotated by the predicted yaw change ``wz·t_remaining``.
"""

from __future__ import annotations

import numpy as np

from . import _native
from .references import SOLO12_HEIGHT, SOLO12_SHOULDERS

__all__ = ["footholds_unchecked", "heuristic_footholds"]


def _per_foot(value, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(4, float(arr))
    if arr.ndim < 1 or arr.shape[-1] != 4:
        raise ValueError(f"{name} must be a scalar or a (..., 4) array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"{name} must be finite and >= 0, got {arr.tolist()}")
    return arr


def heuristic_footholds(
    base_xy,
    yaw: float,
    v_world,
    wz: float,
    command,
    shoulders_base,
    t_stance,
    t_remaining,
    height: float = SOLO12_HEIGHT,
    k: float = 0.03,
    max_offset: float = 0.155,
    g: float = 9.81,
) -> np.ndarray:
    """World xy footholds of the heuristic planner.

    :param base_xy: ``(2,)`` (or ``(3,)``, xy used) base position in the world (m).
    :param yaw: base yaw (rad).
    :param v_world: ``(2,)`` or ``(3,)`` measured base velocity in the world (m/s); only xy
        is used.
    :param wz: measured yaw rate (rad/s), used for the prediction over ``t_remaining``.
    :param command: ``(vx, vy, wz)`` command in the horizontal frame.
    :param shoulders_base: ``(4, 2)`` shoulder ground projections in the base frame
        (``None``: :data:`mpc.references.SOLO12_SHOULDERS`); a ``(4, 3)`` array uses xy.
    :param t_stance: stance duration (s), scalar or ``(4,)``, ``>= 0``.
    :param t_remaining: time until touchdown (s), scalar, ``(4,)`` or ``(M, 4)`` for M
        touchdowns at once, ``>= 0`` (0 for feet on the ground: no prediction).
    :param height: CoM height ``h`` (m), ``> 0``.
    :param k: feedback gain on the velocity error (s).
    :param max_offset: clamp of the deviation from the shoulder per axis (m), ``>= 0``.
    :param g: gravity (m/s²), ``> 0``.
    :returns: ``(4, 2)`` (or ``(M, 4, 2)``) world xy footholds, FL, FR, HL, HR.
    """
    base = np.asarray(base_xy, dtype=float).reshape(-1)
    if base.size not in (2, 3) or not np.all(np.isfinite(base)):
        raise ValueError(f"base_xy must be a finite (2,) or (3,) vector, got {base_xy!r}")
    v = np.asarray(v_world, dtype=float).reshape(-1)
    if v.size not in (2, 3) or not np.all(np.isfinite(v)):
        raise ValueError(f"v_world must be a finite (2,) or (3,) vector, got {v_world!r}")
    cmd = np.asarray(command, dtype=float).reshape(-1)
    if cmd.size != 3 or not np.all(np.isfinite(cmd)):
        raise ValueError(f"command must be a finite (vx, vy, wz) vector, got {command!r}")
    if not (np.isfinite(yaw) and np.isfinite(wz)):
        raise ValueError(f"yaw and wz must be finite, got yaw={yaw}, wz={wz}")
    if not np.isfinite(height) or height <= 0:
        raise ValueError(f"height must be > 0, got {height}")
    if not np.isfinite(g) or g <= 0:
        raise ValueError(f"g must be > 0, got {g}")
    if not np.isfinite(max_offset) or max_offset < 0:
        raise ValueError(f"max_offset must be >= 0, got {max_offset}")
    if not np.isfinite(k):
        raise ValueError(f"k must be finite, got {k}")
    if shoulders_base is None:
        sh = np.array(SOLO12_SHOULDERS)
    else:
        sh = np.asarray(shoulders_base, dtype=float)
        if sh.shape not in ((4, 2), (4, 3)) or not np.all(np.isfinite(sh)):
            raise ValueError(f"shoulders_base must be a finite (4, 2) or (4, 3) array, got shape {sh.shape}")
        sh = sh[:, :2]
    ts = _per_foot(t_stance, "t_stance")
    tr = _per_foot(t_remaining, "t_remaining")
    return footholds_unchecked(base, yaw, v, wz, cmd, sh, ts, tr, height, k, max_offset, g)


def footholds_unchecked(base, yaw, v, wz, cmd, sh, ts, tr, height, k, max_offset, g) -> np.ndarray:
    """:func:`heuristic_footholds` on validated inputs: float arrays ``base (2|3,)``,
    ``v (2|3,)``, ``cmd (3,)``, ``sh (4, 2)``, ``ts (4,)``, ``tr (..., 4)`` (the controller
    calls it directly once its inputs are known to be valid). One compiled call
    (``mpc/_native.c``: the formula of the module docstring per foot and touchdown; numpy
    spent ≈ 85 µs on its ~30 small operations)."""
    return _native.footholds(base, float(yaw), v, float(wz), cmd, sh, ts, tr, float(height), float(k),
                             float(max_offset), float(g))
