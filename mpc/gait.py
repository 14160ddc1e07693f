"""Gait matrices and the controller's gait clock (``docs/formulation.md`` §1).

A gait matrix ``G`` is an integer array of rows ``[n, c_FL, c_FR, c_HL, c_HR]``: ``n`` nodes
(``n >= 1``) spent with the contact configuration ``c`` (``c_i = 1``: foot ``i`` on the
ground). Feet are always ordered FL, FR, HL, HR.

:class:`GaitSchedule` walks a periodic gait node by node (one MPC cycle per node) and answers
the per-foot timing queries of the 1 kHz controller in O(1) from tables precomputed at
construction.
"""

from __future__ import annotations

import copy

import numpy as np

__all__ = [
    "GAIT_NAMES",
    "GaitSchedule",
    "contacts_to_gait",
    "gait_contacts",
    "landing_feet",
    "make_gait",
    "roll_gait",
    "validate_gait",
]

#: Names accepted by :func:`make_gait`.
GAIT_NAMES = ("trot", "pace", "bound", "walk", "static")

_N_FEET = 4


def validate_gait(G, n_nodes: int | None = None) -> np.ndarray:
    """Check a gait matrix and return a validated ``int`` copy.

    :param G: array-like ``(R, 5)``, rows ``[n, c_FL, c_FR, c_HL, c_HR]`` with ``R >= 1``,
        integer ``n >= 1`` and ``c ∈ {0, 1}``.
    :param n_nodes: if given, the ``n`` column must sum to it.
    :returns: ``(R, 5)`` int64 copy of ``G``.
    :raises ValueError: naming ``G`` (or ``n_nodes``) and the allowed values.
    """
    try:
        arr = np.array(G, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"G must be a numeric (R, 5) array, got {G!r}") from exc
    if arr.ndim != 2 or arr.shape[1] != 5 or arr.shape[0] < 1:
        raise ValueError(f"G must have shape (R, 5) with R >= 1, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or not np.all(arr == np.round(arr)):
        raise ValueError("G must contain integers only")
    out = arr.astype(np.int64)
    if np.any(out[:, 0] < 1):
        raise ValueError(f"G[:, 0] (node counts n) must be >= 1, got {out[:, 0].tolist()}")
    if np.any((out[:, 1:] != 0) & (out[:, 1:] != 1)):
        raise ValueError("G[:, 1:5] (contacts c) must be 0 or 1")
    if n_nodes is not None:
        if int(n_nodes) != n_nodes or n_nodes < 1:
            raise ValueError(f"n_nodes must be an integer >= 1, got {n_nodes}")
        total = int(out[:, 0].sum())
        if total != int(n_nodes):
            raise ValueError(f"G[:, 0] must sum to n_nodes={int(n_nodes)}, got {total}")
    return out


def gait_contacts(G) -> np.ndarray:
    """Expand a gait matrix into per-node contacts.

    :param G: ``(R, 5)`` gait matrix.
    :returns: ``(N, 4)`` bool, ``N = sum(G[:, 0])``; row ``k`` holds the contacts of node ``k``.
    """
    G = validate_gait(G)
    return np.repeat(G[:, 1:].astype(bool), G[:, 0], axis=0)


def contacts_to_gait(C) -> np.ndarray:
    """Run-length encode per-node contacts into a gait matrix (adjacent equal rows merged).

    :param C: ``(N, 4)`` contacts (bool or 0/1), ``N >= 1``.
    :returns: ``(R, 5)`` int64 gait matrix with ``gait_contacts(result) == C``.
    """
    arr = np.asarray(C)
    if arr.ndim != 2 or arr.shape[1] != _N_FEET or arr.shape[0] < 1:
        raise ValueError(f"C must have shape (N, 4) with N >= 1, got shape {arr.shape}")
    if arr.dtype != bool:
        if np.any((arr != 0) & (arr != 1)):
            raise ValueError("C must contain booleans or 0/1 only")
        arr = arr != 0
    change = np.any(arr[1:] != arr[:-1], axis=1)
    starts = np.concatenate(([0], np.flatnonzero(change) + 1))
    lengths = np.diff(np.concatenate((starts, [arr.shape[0]])))
    return np.column_stack((lengths, arr[starts].astype(np.int64))).astype(np.int64)


def roll_gait(G) -> np.ndarray:
    """Roll a gait matrix by one node (``docs/formulation.md`` §1).

    The first row loses one node and that node's contact row is appended at the end: it is
    merged into the last row when the contacts match, otherwise a new row with ``n = 1`` is
    appended. A row reaching ``n = 0`` disappears. Hence
    ``gait_contacts(roll_gait(G)) == np.roll(gait_contacts(G), -1, axis=0)``.

    :param G: ``(R, 5)`` gait matrix.
    :returns: new ``(R', 5)`` int64 gait matrix with the same total node count.
    """
    rows = validate_gait(G)
    c = rows[0, 1:].copy()
    rows[0, 0] -= 1
    if rows[0, 0] == 0:
        rows = rows[1:]
    if rows.shape[0] > 0 and np.array_equal(rows[-1, 1:], c):
        rows[-1, 0] += 1
        return rows
    return np.vstack((rows, np.concatenate(([1], c))[None, :])).astype(np.int64)


def landing_feet(G) -> list[tuple[int, np.ndarray]]:
    """Landing feet ``L_r`` of each row ``r > 0`` (``docs/formulation.md`` §1).

    :param G: ``(R, 5)`` gait matrix.
    :returns: ``[(r, mask), ...]`` in row order for each row ``r > 0`` whose landing set is
        non-empty; ``mask`` is ``(4,)`` bool, true for feet with ``c = 1`` in row ``r`` and
        ``c = 0`` in row ``r - 1``. Row 0 never appears (no step node before it).
    """
    G = validate_gait(G)
    c = G[:, 1:].astype(bool)
    land = c[1:] & ~c[:-1]
    rows = np.flatnonzero(land.any(axis=1)) + 1
    return [(int(r), land[r - 1].copy()) for r in rows]


def _split(n_nodes: int, parts: int, name: str) -> int:
    if int(n_nodes) != n_nodes or n_nodes < parts or n_nodes % parts:
        raise ValueError(
            f"n_nodes must be a positive multiple of {parts} (>= {parts}) for gait {name!r}, got {n_nodes}"
        )
    return int(n_nodes) // parts


def make_gait(name: str, n_nodes: int = 16, double_support: bool = False) -> np.ndarray:
    """Standard gait matrices over one period of ``n_nodes`` nodes.

    - ``"trot"``: diagonal pairs FL+HR / FR+HL, ``[[N/2,1,0,0,1],[N/2,0,1,1,0]]``.
    - ``"pace"``: lateral pairs FL+HL / FR+HR.
    - ``"bound"``: front pair FL+FR / hind pair HL+HR.
    - ``"walk"``: one foot in swing at a time, in the crawl order HL, FL, HR, FR (each
      swing ``N/4`` nodes, the three other feet down), so the support triangle always
      contains the leg that just landed and the next swing is on the other side.
    - ``"static"``: all feet down, ``[[N,1,1,1,1]]`` (``double_support`` is ignored).

    With ``double_support=True`` every phase of the two-phase gaits (and every quarter of
    the walk) starts with ``d = max(1, round(N/16))`` all-feet-down nodes, e.g. the QRW
    trot ``[[1,1,1,1,1],[7,1,0,0,1],[1,1,1,1,1],[7,0,1,1,0]]`` for ``N = 16``.

    :param name: one of :data:`GAIT_NAMES`.
    :param n_nodes: nodes in the period, ``>= 1``; even for trot/pace/bound and a multiple
        of 4 for walk; each swing must keep at least one node after the double support.
    :param double_support: insert all-feet-down nodes at each touchdown.
    :returns: ``(R, 5)`` int64 gait matrix with ``sum(G[:, 0]) == n_nodes``.
    """
    if name not in GAIT_NAMES:
        raise ValueError(f"name must be one of {list(GAIT_NAMES)}, got {name!r}")
    if int(n_nodes) != n_nodes or n_nodes < 1:
        raise ValueError(f"n_nodes must be an integer >= 1, got {n_nodes}")
    n_nodes = int(n_nodes)
    if name == "static":
        return validate_gait([[n_nodes, 1, 1, 1, 1]], n_nodes)
    phases = {
        "trot": [(1, 0, 0, 1), (0, 1, 1, 0)],
        "pace": [(1, 0, 1, 0), (0, 1, 0, 1)],
        "bound": [(1, 1, 0, 0), (0, 0, 1, 1)],
        # crawl order: HL, FL, HR, FR swing (contacts listed FL, FR, HL, HR)
        "walk": [(1, 1, 0, 1), (0, 1, 1, 1), (1, 1, 1, 0), (1, 0, 1, 1)],
    }[name]
    n_phase = _split(n_nodes, len(phases), name)
    rows: list[list[int]] = []
    if double_support:
        d = max(1, int(round(n_nodes / 16)))
        if n_phase - d < 1:
            raise ValueError(
                f"n_nodes={n_nodes} is too small for gait {name!r} with double support "
                f"(each phase of {n_phase} nodes needs > {d} double-support nodes)"
            )
        for c in phases:
            rows.append([d, 1, 1, 1, 1])
            rows.append([n_phase - d, *c])
    else:
        rows = [[n_phase, *c] for c in phases]
    return validate_gait(rows, n_nodes)


def _runs_forward(C: np.ndarray, value: bool) -> np.ndarray:
    """Per node ``k`` and foot: nodes from the start of ``k`` to the first node ``j > k``
    (cyclic) whose contact equals ``value``; ``inf`` if none."""
    N = C.shape[0]
    out = np.full(C.shape, np.inf)
    tiled = np.concatenate((C, C), axis=0)
    for k in range(N):  # construction only
        window = tiled[k + 1:k + 1 + N] == value  # nodes k+1 .. k+N
        hit = window.any(axis=0)
        out[k, hit] = np.argmax(window, axis=0)[hit] + 1
    return out


def _runs_backward(C: np.ndarray, value: bool) -> np.ndarray:
    """Per node ``k`` and foot: nodes from the last node ``j < k`` (cyclic) whose contact
    equals ``value`` to ``k`` (i.e. ``k - j``); ``inf`` if none."""
    return _runs_forward(C[::-1], value)[::-1]


class GaitSchedule:
    """The controller's clock over a periodic gait.

    The schedule holds one period ``G`` of ``N`` nodes and a current node index. Each MPC
    cycle calls :meth:`advance` once; the 1 kHz controller asks per-foot timings with the
    time ``t_in_node ∈ [0, dt]`` elapsed inside the current node.

    Timing conventions (all times in s, arrays ``(4,)`` in the order FL, FR, HL, HR):

    - a foot is *swinging* when its contact in the current node is 0;
    - a touchdown happens at the **start** of the first node with contact 1, so
      ``time_to_touchdown = (nodes to that node)·dt − t_in_node``; at ``t_in_node = dt``
      of the last swing node it is exactly 0 (it is clipped at 0);
    - a lift-off happens at the start of the first node with contact 0;
      ``swing_elapsed + time_to_touchdown == swing_duration`` for every swinging foot;
    - a foot that never lifts off: ``time_to_liftoff = inf``, ``swing_duration = 0``,
      ``stance_duration = period``; a foot that never lands: ``time_to_touchdown = inf``,
      ``swing_duration = inf``, ``swing_elapsed`` counted from the start of the period,
      ``stance_duration = 0``.

    :param G: one full period of the gait, ``(R, 5)`` gait matrix (validated).
    :param dt: node duration (s), ``> 0``.
    """

    def __init__(self, G, dt: float = 0.02) -> None:
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"dt must be a finite value > 0, got {dt}")
        self.dt = float(dt)
        self.G = validate_gait(G)
        self.contacts = gait_contacts(self.G)  # (N, 4) per node of the period
        self.n_nodes = int(self.contacts.shape[0])
        self._node = 0
        self._matrix = self.G.copy()
        # roll_gait is a pure function of the matrix and the clock cycles through N of them:
        # memoised per matrix (the cached arrays are never handed out, `matrix` copies).
        self._rolled: dict[bytes, np.ndarray] = {}
        self._build_tables()

    # --- construction --------------------------------------------------------------------
    def _build_tables(self) -> None:
        C = self.contacts
        N, dt = self.n_nodes, self.dt
        never_down = ~C.any(axis=0)
        never_up = C.all(axis=0)
        # Nodes (from the start of node k) to the next touchdown / lift-off.
        to_down = _runs_forward(C, True)
        to_up = _runs_forward(C, False)
        # Nodes back to the last node (before k) in contact / in the air.
        since_down = _runs_backward(C, True)  # k - (last node j<k in contact)
        since_up = _runs_backward(C, False)
        swing = ~C
        # Swing: elapsed counted from the start of the run: last contact node j, run starts j+1.
        elapsed_nodes = np.where(swing, since_down - 1, 0.0)
        elapsed_nodes = np.where(swing & never_down[None, :], np.arange(N)[:, None], elapsed_nodes)
        self._t_touchdown = np.where(swing, to_down * dt, 0.0)  # inf if never lands
        self._t_liftoff = np.where(C, to_up * dt, 0.0)  # inf if never lifts off
        self._t_swing_elapsed = elapsed_nodes * dt
        # Duration of the current swing run (swing) or the next one (stance).
        run_len_swing_now = np.where(swing, since_down - 1 + to_down, 0.0)
        # For a stance foot the next swing run starts at node k + to_up; its length is the
        # number of nodes from that node to its touchdown (to_down there).
        idx = np.arange(N)[:, None]
        feet = np.arange(_N_FEET)[None, :]
        start_next_swing = np.where(np.isfinite(to_up), (idx + np.nan_to_num(to_up, posinf=0)) % N, 0).astype(int)
        next_swing_len = to_down[start_next_swing, feet]  # nodes from swing start to touchdown
        swing_dur = np.where(swing, run_len_swing_now, np.where(never_up[None, :], 0.0, next_swing_len))
        self._swing_duration = swing_dur * dt
        run_len_stance_now = np.where(C, since_up - 1 + to_up, 0.0)
        start_next_stance = np.where(np.isfinite(to_down), (idx + np.nan_to_num(to_down, posinf=0)) % N, 0).astype(int)
        next_stance_len = to_up[start_next_stance, feet]
        stance_dur = np.where(C, run_len_stance_now, np.where(never_down[None, :], 0.0, next_stance_len))
        stance_dur = np.where(never_up[None, :], float(N), stance_dur)
        self._stance_duration = stance_dur * dt
        self._liftoff_now = C[np.arange(N) - 1] & ~C

    # --- clock -----------------------------------------------------------------------------
    @property
    def node(self) -> int:
        """Index of the current node within the period, ``0 <= node < N``."""
        return self._node

    @property
    def period(self) -> float:
        """Gait period ``N·dt`` (s)."""
        return self.n_nodes * self.dt

    @property
    def phase(self) -> float:
        """``node / N`` in ``[0, 1)``."""
        return self._node / self.n_nodes

    @property
    def matrix(self) -> np.ndarray:
        """Current horizon: ``G`` rolled so that its first row starts at the current node
        (a copy, ``(R', 5)`` int64, one period long)."""
        return self._matrix.copy()

    def copy(self) -> GaitSchedule:
        """An independent clock at the same node: advancing either leaves the other where it
        is. The tables are shared (built once, never written) and so is the memo of rolled
        matrices (a pure function of the matrix); ``copy.deepcopy`` duplicated both at every
        env decision's preview (106 µs against 5.5 µs here)."""
        return copy.copy(self)

    def advance(self) -> None:
        """Roll by one node (call once per MPC cycle)."""
        key = self._matrix.tobytes()  # (R, 5) int64: the length encodes R
        rolled = self._rolled.get(key)
        if rolled is None:
            rolled = self._rolled[key] = roll_gait(self._matrix)
        self._matrix = rolled
        self._node = (self._node + 1) % self.n_nodes

    def reset(self, node: int = 0) -> None:
        """Jump to ``node`` of the period (``0 <= node < N``).

        :param node: the new current node.
        """
        if int(node) != node or not 0 <= node < self.n_nodes:
            raise ValueError(f"node must be an integer in [0, {self.n_nodes - 1}], got {node}")
        self._node = int(node)
        self._matrix = contacts_to_gait(np.roll(self.contacts, -self._node, axis=0))

    def contacts_horizon(self) -> np.ndarray:
        """``(N, 4)`` bool contacts of the nodes of the current horizon (node 0 = now)."""
        return np.roll(self.contacts, -self._node, axis=0)

    # --- queries (O(1) table look-ups) -----------------------------------------------------
    def _check_t(self, t_in_node: float) -> float:
        t = float(t_in_node)
        if not 0.0 <= t <= self.dt * (1.0 + 1e-9):
            raise ValueError(f"t_in_node must be in [0, dt={self.dt}], got {t_in_node}")
        return t

    def contacts_now(self) -> np.ndarray:
        """``(4,)`` bool contacts of the current node."""
        return self.contacts[self._node].copy()

    def liftoff_now(self) -> np.ndarray:
        """``(4,)`` bool: feet in contact in the previous node and not in the current one
        (they lift off at the start of the current node)."""
        return self._liftoff_now[self._node].copy()

    def time_to_touchdown(self, t_in_node: float = 0.0) -> np.ndarray:
        """``(4,)`` s until each swinging foot lands (0 for stance feet, inf if it never
        lands).

        :param t_in_node: time elapsed in the current node, ``[0, dt]``.
        """
        t = self._check_t(t_in_node)
        out = self._t_touchdown[self._node] - t
        return np.where(self.contacts[self._node], 0.0, np.maximum(out, 0.0))

    def time_to_liftoff(self, t_in_node: float = 0.0) -> np.ndarray:
        """``(4,)`` s until each stance foot lifts off (0 for swinging feet, inf if it never
        lifts off).

        :param t_in_node: time elapsed in the current node, ``[0, dt]``.
        """
        t = self._check_t(t_in_node)
        out = self._t_liftoff[self._node] - t
        return np.where(self.contacts[self._node], np.maximum(out, 0.0), 0.0)

    def swing_elapsed(self, t_in_node: float = 0.0) -> np.ndarray:
        """``(4,)`` s since lift-off for swinging feet (0 for stance feet).

        :param t_in_node: time elapsed in the current node, ``[0, dt]``.
        """
        t = self._check_t(t_in_node)
        return np.where(self.contacts[self._node], 0.0, self._t_swing_elapsed[self._node] + t)

    def swing_duration(self) -> np.ndarray:
        """``(4,)`` s: duration of each foot's current swing (swinging feet) or next swing
        (stance feet); 0 for a foot that never swings."""
        return self._swing_duration[self._node].copy()

    def stance_duration(self) -> np.ndarray:
        """``(4,)`` s: duration of each foot's current stance (stance feet) or next stance
        (swinging feet); the period for a foot that never lifts off."""
        return self._stance_duration[self._node].copy()
