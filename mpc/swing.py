"""Swing-foot trajectories of the 4 feet (``solo12.md``, "Locomotion references").

xy: a 5th-order polynomial per foot, re-solved (:meth:`SwingTrajectory.replan`) from the
current position/velocity/acceleration to the target with zero final velocity and
acceleration. z: ``z0 + foot_radius + h·t³(T−t)³/(T/2)⁶`` over the whole swing
``t ∈ [0, T]`` (``t`` since lift-off), apex ``h`` at ``T/2``, zero height and vertical
velocity at both ends.
"""

from __future__ import annotations

import numpy as np

__all__ = ["SwingTrajectory"]

_N = 4


def _arr(value, shape: tuple[int, ...], name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    try:
        arr = np.broadcast_to(arr, shape)
    except ValueError as exc:
        raise ValueError(f"{name} must have shape {shape} (or broadcast to it), got {arr.shape}") from exc
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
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
        self._powers = np.arange(6, dtype=float)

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
        m = m.astype(bool)
        te = _arr(t_elapsed, (_N,), "t_elapsed")
        T = _arr(t_total, (_N,), "t_total")
        p0 = _arr(pos0, (_N, 2), "pos0")
        v0 = _arr(vel0, (_N, 2), "vel0")
        a0 = _arr(acc0, (_N, 2), "acc0")
        pf = _arr(target, (_N, 2), "target")
        zg = _arr(z0, (_N,), "z0")
        if np.any(te[m] < 0):
            raise ValueError(f"t_elapsed must be >= 0, got {te.tolist()}")
        if np.any(T[m] <= 0):
            raise ValueError(f"t_total must be > 0 for the replanned feet, got {T.tolist()}")
        if foot_radius is not None:
            if not np.isfinite(foot_radius) or foot_radius < 0:
                raise ValueError(f"foot_radius must be a finite value >= 0, got {foot_radius}")
            self.foot_radius = float(foot_radius)

        tau = np.maximum(T - te, 0.0)
        short = tau < self.min_remaining
        ts = np.where(short, 1.0, tau)[:, None]  # safe divisor
        d = pf - p0
        c = np.zeros((_N, 6, 2))
        c[:, 0] = p0
        c[:, 1] = v0
        c[:, 2] = 0.5 * a0
        c[:, 3] = (20.0 * d - 12.0 * v0 * ts - 3.0 * a0 * ts**2) / (2.0 * ts**3)
        c[:, 4] = (-30.0 * d + 16.0 * v0 * ts + 3.0 * a0 * ts**2) / (2.0 * ts**4)
        c[:, 5] = (12.0 * d - 6.0 * v0 * ts - a0 * ts**2) / (2.0 * ts**5)
        snap = np.zeros((_N, 6, 2))
        snap[:, 0] = pf
        c = np.where(short[:, None, None], snap, c)

        self.coeffs = np.where(m[:, None, None], c, self.coeffs)
        self.t0 = np.where(m, te, self.t0)
        self.tau = np.where(m, np.where(short, 0.0, tau), self.tau)
        self.t_total = np.where(m, T, self.t_total)
        self.target = np.where(m[:, None], pf, self.target)
        self.z_ground = np.where(m, zg, self.z_ground)
        self.planned = self.planned | m

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration of all feet at swing times ``t``.

        ``t`` is clipped to ``[t0, t0 + τ]`` for xy (the foot holds the target after the
        end) and to ``[0, T]`` for z. Feet never replanned return zeros.

        :param t: ``(4,)`` time since lift-off of each foot (s) (scalar broadcast).
        :returns: ``pos (4, 3)``, ``vel (4, 3)``, ``acc (4, 3)``.
        """
        t = np.broadcast_to(np.asarray(t, dtype=float), (_N,))
        s = np.clip(t - self.t0, 0.0, self.tau)
        j = self._powers
        # s^j, j·s^(j-1), j(j-1)·s^(j-2); exponents clipped at 0 (their factors are 0 there).
        sp = s[:, None] ** j  # (4, 6)
        sd = j * s[:, None] ** np.maximum(j - 1, 0)
        sdd = j * (j - 1) * s[:, None] ** np.maximum(j - 2, 0)
        pos = np.zeros((_N, 3))
        vel = np.zeros((_N, 3))
        acc = np.zeros((_N, 3))
        pos[:, :2] = np.einsum("fj,fjk->fk", sp, self.coeffs)
        vel[:, :2] = np.einsum("fj,fjk->fk", sd, self.coeffs)
        acc[:, :2] = np.einsum("fj,fjk->fk", sdd, self.coeffs)

        T = self.t_total
        ok = T > 0
        Ts = np.where(ok, T, 1.0)
        tz = np.clip(t, 0.0, Ts)
        u = tz * (Ts - tz)  # z = h·u³/(T/2)⁶ = 64·h·u³/T⁶
        du = Ts - 2.0 * tz
        k = np.where(ok, 64.0 * self.apex / Ts**6, 0.0)
        pos[:, 2] = self.z_ground + self.foot_radius + k * u**3
        vel[:, 2] = k * 3.0 * u**2 * du
        acc[:, 2] = k * (6.0 * u * du**2 - 6.0 * u**2)
        keep = self.planned[:, None]
        return np.where(keep, pos, 0.0), np.where(keep, vel, 0.0), np.where(keep, acc, 0.0)
