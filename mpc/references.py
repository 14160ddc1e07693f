"""Reference states and shoulder tracks built from a velocity command (``docs/formulation.md`` §4 ``Xref``, ``Psh``).

The command ``(vx, vy, wz)`` is given in the horizontal frame (base yaw only) and held
constant over the horizon: the reference is the exact constant-twist motion from ``p0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _native

__all__ = [
    "SOLO12_HEIGHT",
    "SOLO12_SHOULDERS",
    "ReferenceHorizon",
    "arc_displacement",
    "build_reference",
    "finite_number",
    "rotate_xy",
    "shoulders_xy",
    "yaw_rotation",
]

#: CoM height of the Solo-12 standing pose (m).
SOLO12_HEIGHT = 0.216
#: Standing feet (= shoulder ground projections) in the base frame, FL, FR, HL, HR (m).
SOLO12_SHOULDERS = np.array([[0.1946, 0.147], [0.1946, -0.147], [-0.1946, 0.147], [-0.1946, -0.147]])
SOLO12_SHOULDERS.setflags(write=False)


def yaw_rotation(yaw) -> np.ndarray:
    """Rotation matrices about z.

    :param yaw: scalar or array ``(...)`` of yaw angles (rad).
    :returns: ``(..., 3, 3)`` ``R_z(yaw)``.
    """
    yaw = np.asarray(yaw, dtype=float)
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros(yaw.shape + (3, 3))
    R[..., 0, 0] = c
    R[..., 0, 1] = -s
    R[..., 1, 0] = s
    R[..., 1, 1] = c
    R[..., 2, 2] = 1.0
    return R


def rotate_xy(yaw, xy) -> np.ndarray:
    """Rotate planar vectors by ``yaw`` (broadcasting ``yaw (...)`` against ``xy (..., 2)``).

    :param yaw: scalar or array of yaw angles (rad), broadcastable to ``xy.shape[:-1]``.
    :param xy: ``(..., 2)`` vectors.
    :returns: ``(..., 2)`` rotated vectors ``R_z(yaw)[:2, :2] @ xy``.
    """
    xy = np.asarray(xy, dtype=float)
    if xy.shape[-1:] != (2,):
        raise ValueError(f"xy must have shape (..., 2), got {xy.shape}")
    yaw = np.asarray(yaw, dtype=float)
    c, s = np.cos(yaw), np.sin(yaw)
    x, y = xy[..., 0], xy[..., 1]
    return np.stack((c * x - s * y, s * x + c * y), axis=-1)


def arc_displacement(yaw0, v_xy, wz, t) -> np.ndarray:
    """Exact xy displacement of a constant twist after time ``t``.

    ``∫_0^t R_z(yaw0 + wz·s) v ds`` with ``v`` constant in the moving horizontal frame: the
    arc ``t·sin(h)/h · R_z(yaw0 + h)·v`` with ``h = wz·t/2``, a straight line when
    ``wz·t = 0``. One compiled call (``mpc/_native.c``, the arc that the reference and the
    heuristic footholds use too); non-finite inputs give non-finite outputs.

    :param yaw0: initial yaw (rad), scalar or broadcastable array.
    :param v_xy: ``(..., 2)`` velocity in the horizontal frame (m/s).
    :param wz: yaw rate (rad/s), scalar or broadcastable array.
    :param t: duration(s) (s), scalar or broadcastable array.
    :returns: ``(..., 2)`` world-frame displacement, the broadcast shape of ``yaw0``,
        ``v_xy[..., 0]``, ``wz`` and ``t`` plus the xy axis.
    """
    return _native.arc_displacement(yaw0, v_xy, wz, t)


def finite_number(name: str, value, unit: str, positive: bool = False) -> float:
    """``value`` as a float, else ``ValueError`` naming ``name`` and the allowed range.

    :param name: the argument's name, for the message.
    :param value: a real number.
    :param unit: its unit, for the message.
    :param positive: require ``> 0``.
    :returns: ``float(value)``, finite (and ``> 0`` if asked).
    """
    try:
        x = float(value)
    except (TypeError, ValueError):
        x = float("nan")
    if not np.isfinite(x) or (positive and x <= 0):
        raise ValueError(f"{name} must be a finite number{' > 0' if positive else ''} ({unit}), got {value!r}")
    return x


def shoulders_xy(shoulders_base) -> np.ndarray:
    """The shoulders' ground projections as a read-only, C-contiguous float ``(4, 2)`` array.

    :param shoulders_base: ``(4, 2)`` shoulder ground projections in the base frame, or
        ``(4, 3)`` (its xy are used), finite; ``None``: :data:`SOLO12_SHOULDERS`.
    :returns: ``(4, 2)`` read-only array (a copy of ``shoulders_base``).
    """
    if shoulders_base is None:
        return SOLO12_SHOULDERS
    arr = np.asarray(shoulders_base, dtype=float)
    if arr.shape not in ((4, 2), (4, 3)) or not np.all(np.isfinite(arr)):
        raise ValueError(f"shoulders_base must be a finite (4, 2) or (4, 3) array, got shape {arr.shape}")
    out = np.ascontiguousarray(arr[:, :2], dtype=float).copy()
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class ReferenceHorizon:
    """The constant parts of the reference: horizon, CoM height and shoulder geometry.

    Validated once at construction; :meth:`build` then turns a state and a command into
    ``x_ref`` and the shoulder tracks in one compiled call (``mpc/_native.c``).

    :param n_nodes: horizon ``N >= 1`` (nodes).
    :param dt: node duration (s), finite and ``> 0``.
    :param height: reference CoM height (m), finite.
    :param shoulders_base: ``(4, 2)`` shoulder ground projections in the base frame (a
        ``(4, 3)`` array uses its xy; ``None``: :data:`SOLO12_SHOULDERS`); stored as a
        read-only ``(4, 2)`` float copy.
    :param v_shift_gain: gain (s) of the velocity shift of the shoulders, finite (0: none).
    """

    n_nodes: int = 16
    dt: float = 0.02
    height: float = SOLO12_HEIGHT
    shoulders_base: np.ndarray | None = None
    v_shift_gain: float = 0.0

    def __post_init__(self) -> None:
        try:
            n = int(self.n_nodes)
        except (TypeError, ValueError):
            n = 0
        if n != self.n_nodes or n < 1:
            raise ValueError(f"n_nodes must be an integer >= 1, got {self.n_nodes!r}")
        object.__setattr__(self, "n_nodes", n)
        object.__setattr__(self, "dt", finite_number("dt", self.dt, "s", positive=True))
        object.__setattr__(self, "height", finite_number("height", self.height, "m"))
        object.__setattr__(self, "v_shift_gain", finite_number("v_shift_gain", self.v_shift_gain, "s"))
        object.__setattr__(self, "shoulders_base", shoulders_xy(self.shoulders_base))

    def build(self, p0, yaw0: float, command) -> tuple[np.ndarray, np.ndarray]:
        """Reference states ``x_ref`` and shoulder tracks ``shoulders`` over the horizon.

        Node ``k = 0..N`` is at time ``k·dt``; ``ψ_k = yaw0 + wz·k·dt`` (not wrapped). The
        xy position is the exact integral of the constant twist ``(vx, vy, wz)`` from
        ``p0[:2]`` (:func:`arc_displacement`: a circular arc when ``wz ≠ 0``);
        ``z = height``, roll = pitch = 0, ``v_k = R_z(ψ_k)·[vx, vy, 0]`` (world),
        ``ω_k = [0, 0, wz]``.
        ``shoulders[k, i] = p_k,xy + R_z(ψ_k)·shoulders_base[i] + v_shift_gain·v_k,xy``.

        :param p0: current base/CoM position, ``(2,)`` or ``(3,)`` (only xy is used), finite.
        :param yaw0: current yaw (rad), finite.
        :param command: ``(vx, vy, wz)`` in the horizontal frame (m/s, m/s, rad/s), finite.
        :returns: ``x_ref (N+1, 12)`` rows ``[p, roll, pitch, yaw, v, ω]`` and
            ``shoulders (N+1, 4, 2)`` world xy.
        """
        return _native.reference(p0, yaw0, command, self.n_nodes, self.dt, self.height, self.shoulders_base,
                                 self.v_shift_gain)


def build_reference(
    p0,
    yaw0: float,
    command,
    n_nodes: int = 16,
    dt: float = 0.02,
    height: float = SOLO12_HEIGHT,
    shoulders_base=None,
    v_shift_gain: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """``ReferenceHorizon(n_nodes, dt, height, shoulders_base, v_shift_gain).build(p0, yaw0,
    command)``, for a single call (a caller that builds references every cycle keeps its
    :class:`ReferenceHorizon`). The arguments and the result are those of
    :class:`ReferenceHorizon` and :meth:`ReferenceHorizon.build`.
    """
    return ReferenceHorizon(n_nodes, dt, height, shoulders_base, v_shift_gain).build(p0, yaw0, command)
