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

from dataclasses import dataclass

import numpy as np

from . import _native
from .references import SOLO12_HEIGHT, SOLO12_SHOULDERS, finite_number, shoulders_xy

__all__ = ["FootholdHeuristic", "heuristic_footholds"]


@dataclass(frozen=True, eq=False)
class FootholdHeuristic:
    """The gains and geometry of the heuristic planner, validated once at construction.

    :meth:`footholds` then applies the rule of the module docstring to a measured state in
    one compiled call (``mpc/_native.c``; numpy spent ≈ 85 µs on its ~30 small operations).

    :param shoulders_base: ``(4, 2)`` shoulder ground projections in the base frame (a
        ``(4, 3)`` array uses its xy; ``None``: :data:`mpc.references.SOLO12_SHOULDERS`);
        stored as a read-only ``(4, 2)`` float copy.
    :param height: CoM height ``h`` (m), finite and ``> 0``.
    :param k: feedback gain on the velocity error (s), finite.
    :param max_offset: clamp of the deviation from the shoulder per axis (m), finite, ``>= 0``.
    :param g: gravity (m/s²), finite and ``> 0``.
    """

    shoulders_base: np.ndarray | None = None
    height: float = SOLO12_HEIGHT
    k: float = 0.03
    max_offset: float = 0.155
    g: float = 9.81

    def __post_init__(self) -> None:
        object.__setattr__(self, "shoulders_base", shoulders_xy(self.shoulders_base))
        object.__setattr__(self, "height", finite_number("height", self.height, "m", positive=True))
        object.__setattr__(self, "k", finite_number("k", self.k, "s"))
        max_offset = finite_number("max_offset", self.max_offset, "m")
        if max_offset < 0:
            raise ValueError(f"max_offset must be a finite number >= 0 (m), got {self.max_offset!r}")
        object.__setattr__(self, "max_offset", max_offset)
        object.__setattr__(self, "g", finite_number("g", self.g, "m/s²", positive=True))

    def footholds(self, base_xy, yaw: float, v_world, wz: float, command, t_stance, t_remaining) -> np.ndarray:
        """World xy footholds of the heuristic planner.

        :param base_xy: ``(2,)`` (or ``(3,)``, xy used) base position in the world (m), finite.
        :param yaw: base yaw (rad), finite.
        :param v_world: ``(2,)`` or ``(3,)`` measured base velocity in the world (m/s), finite;
            only xy is used.
        :param wz: measured yaw rate (rad/s), finite, used for the prediction over
            ``t_remaining``.
        :param command: ``(vx, vy, wz)`` command in the horizontal frame, finite.
        :param t_stance: stance duration (s), scalar or ``(4,)``, finite and ``>= 0``.
        :param t_remaining: time until touchdown (s), scalar, ``(4,)`` or ``(..., 4)`` for
            several touchdowns at once, finite and ``>= 0`` (0 for feet on the ground: no
            prediction).
        :returns: ``(4, 2)`` (or ``(..., 4, 2)``) world xy footholds, FL, FR, HL, HR.
        """
        return _native.footholds(base_xy, yaw, v_world, wz, command, self.shoulders_base, t_stance, t_remaining,
                                 self.height, self.k, self.max_offset, self.g)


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
    """``FootholdHeuristic(shoulders_base, height, k, max_offset, g).footholds(base_xy, yaw,
    v_world, wz, command, t_stance, t_remaining)``, for a single call (a caller that plans
    every cycle keeps its :class:`FootholdHeuristic`). The arguments and the result are
    those of :class:`FootholdHeuristic` and :meth:`FootholdHeuristic.footholds`.
    """
    return FootholdHeuristic(shoulders_base, height, k, max_offset, g).footholds(
        base_xy, yaw, v_world, wz, command, t_stance, t_remaining)
