"""Reference states and shoulder tracks built from a velocity command (``docs/formulation.md`` §4 ``Xref``, ``Psh``).

The command ``(vx, vy, wz)`` is given in the horizontal frame (base yaw only) and held
constant over the horizon: the reference is the exact constant-twist motion from ``p0``.
"""

from __future__ import annotations

import numpy as np

from . import _native

__all__ = [
    "SOLO12_HEIGHT",
    "SOLO12_SHOULDERS",
    "arc_displacement",
    "build_reference",
    "reference_unchecked",
    "rotate_xy",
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

    ``∫_0^t R_z(yaw0 + wz·s) v ds`` with ``v`` constant in the moving horizontal frame,
    computed with ``sinc`` so that ``wz → 0`` is exact (straight line).

    :param yaw0: initial yaw (rad), scalar or broadcastable array.
    :param v_xy: ``(..., 2)`` velocity in the horizontal frame (m/s).
    :param wz: yaw rate (rad/s), scalar or broadcastable array.
    :param t: duration(s) (s), scalar or broadcastable array.
    :returns: ``(..., 2)`` world-frame displacement.
    """
    t = np.asarray(t, dtype=float)
    half = 0.5 * np.asarray(wz, dtype=float) * t
    scale = t * np.sinc(half / np.pi)  # t·sin(half)/half
    return rotate_xy(np.asarray(yaw0, dtype=float) + half, np.asarray(v_xy, dtype=float)) * scale[..., None]


def _finite_vector(value, sizes: tuple[int, ...], name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric vector of length {sizes}, got {value!r}") from exc
    if arr.size not in sizes:
        raise ValueError(f"{name} must have length {' or '.join(map(str, sizes))}, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def _shoulders(shoulders_base) -> np.ndarray:
    if shoulders_base is None:
        return np.array(SOLO12_SHOULDERS)
    arr = np.asarray(shoulders_base, dtype=float)
    if arr.shape not in ((4, 2), (4, 3)) or not np.all(np.isfinite(arr)):
        raise ValueError(f"shoulders_base must be a finite (4, 2) or (4, 3) array, got shape {arr.shape}")
    return arr[:, :2].copy()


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
    """Reference states ``x_ref`` and shoulder tracks ``shoulders`` over the horizon.

    Node ``k = 0..N`` is at time ``k·dt``; ``ψ_k = yaw0 + wz·k·dt`` (not wrapped). The xy
    position is the exact integral of the constant twist ``(vx, vy, wz)`` from ``p0[:2]``
    (a circular arc when ``wz ≠ 0``); ``z = height``, roll = pitch = 0,
    ``v_k = R_z(ψ_k)·[vx, vy, 0]`` (world), ``ω_k = [0, 0, wz]``.
    ``shoulders[k, i] = p_k,xy + R_z(ψ_k)·shoulders_base[i] + v_shift_gain·v_k,xy``.

    :param p0: current base/CoM position, ``(2,)`` or ``(3,)`` (only xy is used).
    :param yaw0: current yaw (rad).
    :param command: ``(vx, vy, wz)`` in the horizontal frame (m/s, m/s, rad/s), finite.
    :param n_nodes: horizon ``N >= 1``.
    :param dt: node duration (s), ``> 0``.
    :param height: reference CoM height (m).
    :param shoulders_base: ``(4, 2)`` shoulder ground projections in the base frame
        (default :data:`SOLO12_SHOULDERS`); a ``(4, 3)`` array uses its xy.
    :param v_shift_gain: gain (s) of the velocity shift of the shoulders (0: none).
    :returns: ``x_ref (N+1, 12)`` rows ``[p, roll, pitch, yaw, v, ω]`` and
        ``shoulders (N+1, 4, 2)`` world xy.
    """
    p0 = _finite_vector(p0, (2, 3), "p0")
    cmd = _finite_vector(command, (3,), "command")
    if not np.isfinite(yaw0):
        raise ValueError(f"yaw0 must be finite, got {yaw0}")
    if int(n_nodes) != n_nodes or n_nodes < 1:
        raise ValueError(f"n_nodes must be an integer >= 1, got {n_nodes}")
    if not np.isfinite(dt) or dt <= 0:
        raise ValueError(f"dt must be a finite value > 0, got {dt}")
    if not np.isfinite(height):
        raise ValueError(f"height must be finite, got {height}")
    if not np.isfinite(v_shift_gain):
        raise ValueError(f"v_shift_gain must be finite, got {v_shift_gain}")
    return reference_unchecked(p0, yaw0, cmd, int(n_nodes), dt, height, _shoulders(shoulders_base), v_shift_gain)


def reference_unchecked(p0, yaw0, cmd, n, dt, height, sh, v_shift_gain):
    """:func:`build_reference` on validated inputs: float arrays ``p0 (2|3,)``,
    ``cmd (3,)``, ``sh (4, 2)`` and an int ``n`` (the controller calls it directly once
    its inputs are known to be valid). One compiled call (``mpc/_native.c``, the same
    formulas node by node: numpy spent ≈ 75 µs a cycle on their ~25 small operations)."""
    return _native.reference(p0, float(yaw0), cmd, int(n), float(dt), float(height), sh, float(v_shift_gain))
