"""Swing-foot trajectories of the 4 feet (``docs/robot.md``, "Locomotion references").

xy: a 5th-order polynomial per foot, re-solved (:meth:`SwingTrajectory.replan`) from the
current position/velocity/acceleration to the target with zero final velocity and
acceleration. z: ``z0 + foot_radius + h·t³(T−t)³/(T/2)⁶`` over the whole swing
``t ∈ [0, T]`` (``t`` since lift-off), apex ``h`` at ``T/2``, zero height and vertical
velocity at both ends.
"""

from __future__ import annotations

import numpy as np

from . import _native

__all__ = ["SwingTrajectory"]

_N = 4


def _arr(value, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``value`` as a float array of ``shape`` (broadcast if it must be); finiteness is
    checked by the fit itself (``mpc._native.swing_fit``), one pass in C."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        try:
            arr = np.broadcast_to(arr, shape)
        except ValueError as exc:
            raise ValueError(f"{name} must have shape {shape} (or broadcast to it), got {arr.shape}") from exc
    return arr


class SwingTrajectory:
    """Vectorised swing trajectories of FL, FR, HL, HR.

    Internal state: ``coeffs (4, 6, 2)`` polynomial coefficients in the local time
    ``s = t − t0`` (``x(s) = Σ_j coeffs[:, j]·s^j``), ``t0 (4,)`` replan time, ``tau (4,)``
    remaining time at replan, ``t_total (4,)`` swing duration ``T``, ``z_ground (4,)``,
    ``planned (4,)`` bool (feet ever replanned).

    :param apex: apex height ``h`` above the ground contact height (m), ``>= 0``.
    :param foot_radius: default offset added to z (the foot centre is ``foot_radius`` above
        the ground contact point), ``>= 0``.
    :param min_remaining: remaining times ``τ`` below this (s) are not fitted: the foot's xy
        is set to the target with zero velocity/acceleration (guard against ``1/τ⁵``).
    """

    def __init__(self, apex: float = 0.05, foot_radius: float = 0.0, min_remaining: float = 1e-3) -> None:
        if not np.isfinite(apex) or apex < 0:
            raise ValueError(f"apex must be a finite value >= 0, got {apex}")
        if not np.isfinite(foot_radius) or foot_radius < 0:
            raise ValueError(f"foot_radius must be a finite value >= 0, got {foot_radius}")
        if not np.isfinite(min_remaining) or min_remaining <= 0:
            raise ValueError(f"min_remaining must be a finite value > 0, got {min_remaining}")
        self.apex = float(apex)
        self.foot_radius = float(foot_radius)
        self.min_remaining = float(min_remaining)
        self.coeffs = np.zeros((_N, 6, 2))
        self.t0 = np.zeros(_N)
        self.tau = np.zeros(_N)
        self.t_total = np.zeros(_N)
        self.target = np.zeros((_N, 2))
        self.z_ground = np.zeros(_N)
        self.planned = np.zeros(_N, dtype=bool)

    def replan(
        self,
        t_elapsed,
        t_total,
        pos0,
        vel0,
        acc0,
        target,
        mask,
        z0=0.0,
        foot_radius: float | None = None,
    ) -> None:
        """Re-fit the xy polynomial of the feet in ``mask``; other feet keep their plan.

        :param t_elapsed: ``(4,)`` time since lift-off now (s), ``>= 0``.
        :param t_total: ``(4,)`` swing duration ``T`` (s), ``> 0`` for masked feet.
        :param pos0: ``(4, 2)`` current xy (world).
        :param vel0: ``(4, 2)`` current xy velocity.
        :param acc0: ``(4, 2)`` current xy acceleration.
        :param target: ``(4, 2)`` xy at touchdown (reached with zero velocity/acceleration).
        :param mask: ``(4,)`` bool, feet to replan.
        :param z0: ground height under each foot (m), scalar or ``(4,)``.
        :param foot_radius: z offset (m); ``None`` uses the constructor's value.
        """
        m = np.asarray(mask)
        if m.shape != (_N,):
            raise ValueError(f"mask must have shape (4,), got {m.shape}")
        m = m.astype(bool, copy=False)
        te = _arr(t_elapsed, (_N,), "t_elapsed")
        T = _arr(t_total, (_N,), "t_total")
        p0 = _arr(pos0, (_N, 2), "pos0")
        v0 = _arr(vel0, (_N, 2), "vel0")
        a0 = _arr(acc0, (_N, 2), "acc0")
        pf = _arr(target, (_N, 2), "target")
        zg = _arr(z0, (_N,), "z0")
        if not np.isfinite(zg).all():
            raise ValueError("z0 must be finite")
        if (te < 0).any() and (te[m] < 0).any():
            raise ValueError(f"t_elapsed must be >= 0, got {te.tolist()}")
        if (T <= 0).any() and (T[m] <= 0).any():
            raise ValueError(f"t_total must be > 0 for the replanned feet, got {T.tolist()}")
        if foot_radius is not None and (not np.isfinite(foot_radius) or foot_radius < 0):
            raise ValueError(f"foot_radius must be a finite value >= 0, got {foot_radius}")

        # One compiled call (mpc/_native.c): c3..c5 = K·[Δp, v0·τ, a0·τ²]/τ^(3,4,5) per foot,
        # the foot put on the target where τ < min_remaining (no 1/τ⁵ blow-up).
        c, tau = _native.swing_fit(te, T, p0, v0, a0, pf, self.min_remaining)
        if foot_radius is not None:
            self.foot_radius = float(foot_radius)
        self.coeffs[m] = c[m]
        self.t0[m] = te[m]
        self.tau[m] = tau[m]
        self.t_total[m] = T[m]
        self.target[m] = pf[m]
        self.z_ground[m] = zg[m]
        self.planned |= m

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration of all feet at swing times ``t``.

        ``t`` is clipped to ``[t0, t0 + τ]`` for xy (the foot holds the target after the
        end) and to ``[0, T]`` for z. Feet never replanned return zeros.

        :param t: ``(4,)`` time since lift-off of each foot (s) (scalar broadcast), or
            ``(M, 4)`` for M instants at once (the controller evaluates a whole MPC node).
        :returns: ``pos``, ``vel``, ``acc``, each ``(4, 3)`` (or ``(M, 4, 3)``).
        """
        # One compiled call (mpc/_native.c; numpy spent ≈ 45 µs on the ~20 small operations of
        # the same arithmetic): xy by Horner on the quintic in the clipped local time,
        # z = z0 + k·u³ with u = t(T − t) on the clipped swing time, k = h/(T/2)⁶.
        return _native.swing_evaluate(self.coeffs, self.t0, self.tau, self.t_total, self.z_ground,
                                      self.planned, self.apex, self.foot_radius, t)
