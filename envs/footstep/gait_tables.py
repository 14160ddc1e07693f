"""Per-node tables of the gait that the env reads at every decision: lift-off masks, the
next lift-off event, and per foot the nodes to its next touchdown and the length of the
stance after it (all from the contact matrix of :func:`mpc.gait.gait_contacts`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["GaitTables"]


@dataclass(frozen=True, eq=False)
class GaitTables:
    """Tables of an ``(N, 4)`` contact matrix ``C`` (True: stance), indexed by the gait node
    ``k`` of the next MPC cycle. Build with :meth:`from_contacts`.

    :param C: ``(N, 4)`` bool contacts, FL FR HL HR.
    :param node_dt: node duration (s).
    :param liftoff: ``(N, 4)`` bool, feet lifting off at node ``k`` (stance at ``k − 1``,
        swing at ``k``).
    :param liftoff_any: ``(N,)`` bool, some foot lifts off at ``k``.
    :param td_nodes: ``(N, 4)`` nodes from ``k`` to each foot's next touchdown (``inf``: never).
    :param stance_nodes: ``(N, 4)`` length (nodes) of the stance after that touchdown.
    :param next_event: ``(N, 4)`` bool, the feet of the first lift-off at ``k`` or later.
    :param next_liftoff_gap: ``(N,)`` nodes from ``k`` to the next node with a lift-off
        (``1 … N``, strictly after ``k``).
    """

    C: np.ndarray
    node_dt: float
    liftoff: np.ndarray
    liftoff_any: np.ndarray
    td_nodes: np.ndarray
    stance_nodes: np.ndarray
    next_event: np.ndarray
    next_liftoff_gap: np.ndarray

    @property
    def N(self) -> int:  # noqa: N802 - the gait period's usual symbol
        """Gait period (nodes)."""
        return int(self.C.shape[0])

    @classmethod
    def from_contacts(cls, C: np.ndarray, node_dt: float) -> "GaitTables":
        """The tables of contact matrix ``C`` ``(N, 4)`` with nodes of ``node_dt`` s."""
        N = C.shape[0]
        liftoff = C[np.arange(N) - 1] & ~C
        liftoff_any = liftoff.any(axis=1)
        td = np.full((N, 4), np.inf)
        stance = np.zeros((N, 4))
        next_event = np.zeros((N, 4), dtype=bool)
        gap = np.zeros(N, dtype=int)
        for k in range(N):
            for m in range(1, N + 1):
                land = ~C[(k + m - 1) % N] & C[(k + m) % N]
                new = land & ~np.isfinite(td[k])
                td[k, new] = m
            for i in range(4):
                if np.isfinite(td[k, i]):
                    j = int(td[k, i])
                    run = 0
                    while run < N and C[(k + j + run) % N, i]:
                        run += 1
                    stance[k, i] = run
                else:
                    stance[k, i] = N if C[:, i].all() else 0
            for d in range(N):
                if liftoff_any[(k + d) % N]:
                    next_event[k] = liftoff[(k + d) % N]
                    break
            for d in range(1, N + 1):
                if liftoff_any[(k + d) % N]:
                    gap[k] = d
                    break
        return cls(C=C, node_dt=node_dt, liftoff=liftoff, liftoff_any=liftoff_any, td_nodes=td,
                   stance_nodes=stance, next_event=next_event, next_liftoff_gap=gap)
