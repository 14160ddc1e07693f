"""Clarabel (interior point) as the rescue solver of the footstep QP.

OSQP (ADMM) solves every QP of :class:`mpc.FootstepMPC` first. A QP with foothold regions
whose region rows and leg-reach rows are active together in a thin strip (a stone and the
reach box overlapping by a few cm) leaves ADMM crawling for 10⁴–10⁵ iterations, while an
interior-point method takes about 20 (``docs/formulation.md`` §11). :func:`solve_clarabel`
solves that same QP, given in OSQP's form, with Clarabel.
"""

from __future__ import annotations

import time

import clarabel
import numpy as np
import scipy.sparse as sp

__all__ = ["solve_clarabel"]

#: A bound at or beyond this magnitude is infinite (OSQP's 1e30 and ``inf``).
_INFINITE = 1e20


def solve_clarabel(P: sp.csc_matrix, q: np.ndarray, A: sp.csc_matrix, l: np.ndarray, u: np.ndarray,
                   max_iter: int = 200, tol: float | None = None) -> tuple[np.ndarray, np.ndarray, float] | None:
    """``min ½zᵀPz + qᵀz`` s.t. ``l ≤ A·z ≤ u`` with Clarabel.

    Rows with ``l = u`` go to Clarabel's zero cone, the finite sides of the others to its
    non-negative cone (``A·z ≤ u`` and ``−A·z ≤ −l``).

    :param P: upper triangle of the Hessian (CSC), as OSQP takes it.
    :param q: linear cost; :param A: constraint matrix (CSC); :param l: :param u: bounds
        (±1e30 or ±inf for none).
    :param max_iter: interior-point iteration cap.
    :param tol: Clarabel's gap and feasibility tolerances (``tol_gap_abs``, ``tol_gap_rel``,
        ``tol_feas``); ``None``: its defaults (1e-8).
    :return: ``(z, y, seconds)`` with ``y`` the multipliers in OSQP's convention (``P·z + q
        + Aᵀ·y = 0``; positive where an upper bound is active, negative at a lower bound),
        or ``None`` when Clarabel does not reach a solution.
    """
    t0 = time.perf_counter()
    A = A.tocsr()
    eq = l == u
    up = ~eq & (u < _INFINITE)
    lo = ~eq & (l > -_INFINITE)
    A_cl = sp.vstack([A[eq], A[up], -A[lo]]).tocsc()
    b_cl = np.concatenate([u[eq], u[up], -l[lo]])
    n_eq, n_up = int(eq.sum()), int(up.sum())
    cones = [clarabel.ZeroConeT(n_eq), clarabel.NonnegativeConeT(n_up + int(lo.sum()))]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = int(max_iter)
    if tol is not None:
        settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = float(tol)
    sol = clarabel.DefaultSolver(sp.triu(P).tocsc(), q, A_cl, b_cl, cones, settings).solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        return None
    z = np.asarray(sol.x, dtype=float)
    dual = np.asarray(sol.z, dtype=float)
    if not (np.all(np.isfinite(z)) and np.all(np.isfinite(dual))):
        return None
    y = np.zeros(A.shape[0])
    y[eq] = dual[:n_eq]
    y[up] += dual[n_eq:n_eq + n_up]
    y[lo] -= dual[n_eq + n_up:]
    return z, y, time.perf_counter() - t0
