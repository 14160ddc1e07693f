"""Independent cross-check of the footstep MPC: the problem of ``docs/formulation.md`` written
as crocoddyl action models and solved with crocoddyl's FDDP / DDP.

This module is deliberately self-contained (it imports only :mod:`mpc.params`): it parses
the gait matrix itself and writes every model from docs/formulation.md, so that it can be compared
with the SQP/OSQP solver of :mod:`mpc.footstep_mpc` term by term.

Augmented state (20): ``Y = [p (3), θ (3), v (3), ω (3), P (8)]`` with
``P = [x_FL, y_FL, x_FR, y_FR, x_HL, y_HL, x_HR, y_HR]`` (world frame).

Models (all derivatives analytical; Hessians Gauss–Newton, i.e. the dynamics' second
derivatives are ignored as usual in DDP/FDDP):

* :class:`DynamicNodeModel` — docs/formulation.md §3 dynamic node + §4 dynamic-node costs;
  ``u`` = forces of the stance feet only (``3·#contacts``), in FL, FR, HL, HR order.
* :class:`StepNodeModel` — docs/formulation.md §3 step node + §4 step-node costs;
  ``u`` = ΔP of the landing feet only (``2·#landing``), in FL, FR, HL, HR order.
* :class:`TerminalNodeModel` — terminal state cost (``nu = 0``).

Only ``friction="penalty"`` is modelled (the hard-constraint variant is not a
crocoddyl-friendly problem; the cross-check of docs/formulation.md §9 is in penalty mode).

Cost convention: every term is ``½·w·r²``; the cost of dynamic node 0 (which depends only
on ``x0`` and ``feet``) IS included in the totals, exactly as the sums of docs/formulation.md §4 read.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import crocoddyl
import numpy as np

from mpc.params import MPCParams

__all__ = [
    "NX", "NFEET", "TERM_NAMES",
    "DynamicNodeModel", "StepNodeModel", "TerminalNodeModel",
    "NodeInfo", "ReferenceSolution",
    "parse_gait", "build_problem", "solve_reference", "total_cost", "reduced_gradient",
]

NX = 20          # augmented state dimension
NFEET = 4        # FL, FR, HL, HR
TERM_NAMES = ("state", "force", "friction", "shoulder", "step", "last")


# ---------------------------------------------------------------------------------------
# small helpers
# ---------------------------------------------------------------------------------------
def _skew(a: np.ndarray) -> np.ndarray:
    """``_skew(a) @ b == np.cross(a, b)``."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _rot_z(psi: float) -> np.ndarray:
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _zero_terms() -> dict:
    return {name: 0.0 for name in TERM_NAMES}


def _check_params(params: MPCParams) -> None:
    if params.friction == "constraint":
        raise NotImplementedError(
            "crocoddyl_reference models the friction cone as the penalty of docs/formulation.md §4 only "
            "(params.friction='penalty'); the cross-check of docs/formulation.md §9 is in penalty mode")
    if params.friction != "penalty":
        raise ValueError(f"unknown friction mode {params.friction!r}")


class _NodeData(crocoddyl.ActionDataAbstract):
    """ActionData with the per-term cost breakdown of the last ``calc``."""

    def __init__(self, model):
        crocoddyl.ActionDataAbstract.__init__(self, model)
        self.terms = _zero_terms()


class _StateCostMixin:
    """½ Σ_j w_state[j] (X − Xref)_j² on the first 12 entries of the augmented state, and
    the crocoddyl ``calc`` shared by the node models (each implements ``evaluate``)."""

    def _init_state_cost(self, params: MPCParams, x_ref) -> None:
        x_ref = np.asarray(x_ref, dtype=float).reshape(-1)
        if x_ref.size != 12:
            raise ValueError(f"x_ref must have 12 entries, got {x_ref.size}")
        self.x_ref = x_ref.copy()
        self.w_state = params.w_state_array.copy()

    def _state_cost(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        e = x[:12] - self.x_ref
        we = self.w_state * e
        return 0.5 * float(e @ we), we

    # -- crocoddyl interface: every node model implements ``evaluate(x, u)`` --------------
    def calc(self, data, x, u=None):
        xn, terms = self.evaluate(x, u)
        data.xnext[:] = xn
        data.terms = terms
        data.cost = sum(terms.values())


# ---------------------------------------------------------------------------------------
# dynamic node
# ---------------------------------------------------------------------------------------
class DynamicNodeModel(_StateCostMixin, crocoddyl.ActionModelAbstract):
    """Dynamic node of docs/formulation.md §3 with the dynamic-node costs of docs/formulation.md §4.

    :param params: :class:`MPCParams` (``friction`` must be ``"penalty"``).
    :param contacts: (4,) bool, feet on the ground (FL, FR, HL, HR).
    :param x_ref: (12,) reference state ``Xref_k`` of this node.
    :param shoulders: (4, 2) reference shoulder ground positions ``Psh_k``.
    :param psi_ref: reference yaw ``ψ_ref`` of this node (rotates the inertia and ω → θ̇).
    :param feet_last: (4, 2) ``Plast`` of the freeze term, or ``None`` (term off).
    :param last_mask: (4,) bool, feet of the freeze term (default: all when ``feet_last``).
    """

    def __init__(self, params: MPCParams, contacts, x_ref, shoulders, psi_ref: float,
                 feet_last=None, last_mask=None):
        _check_params(params)
        contacts = np.asarray(contacts, dtype=bool).reshape(-1)
        if contacts.size != NFEET:
            raise ValueError("contacts must have 4 entries")
        self.contacts = contacts.copy()
        self.stance = np.flatnonzero(contacts)
        ns = int(self.stance.size)
        crocoddyl.ActionModelAbstract.__init__(self, crocoddyl.StateVector(NX), 3 * ns, 1)
        self.params = params
        self._init_state_cost(params, x_ref)
        self.shoulders = np.asarray(shoulders, dtype=float).reshape(NFEET, 2).copy()
        self.psi_ref = float(psi_ref)

        self.dt = float(params.dt)
        self.mass = float(params.mass)
        self.foot_z = float(params.foot_z)
        self.gvec = np.array([0.0, 0.0, -float(params.g)])
        Rz = _rot_z(self.psi_ref)
        self.RzT = Rz.T.copy()
        self.Iw_inv = Rz @ np.linalg.inv(params.inertia_matrix) @ Rz.T
        self.Iw_inv = 0.5 * (self.Iw_inv + self.Iw_inv.T)
        self.C, self.b = params.friction_matrix()
        self.w_force = float(params.w_force)
        self.w_friction = float(params.w_friction)
        self.w_sh = np.asarray(params.w_shoulder, dtype=float)
        self.w_last = float(params.w_last)

        # shoulder term on the stance feet: index arrays into P (8) and weights
        self._sh_idx = np.array([2 * i + a for i in self.stance for a in range(2)], dtype=int)
        self._sh_w = np.tile(self.w_sh, ns)
        self._sh_target = self.shoulders[self.stance].reshape(-1)
        # freeze term
        if feet_last is None:
            self.feet_last = None
            self.last_mask = np.zeros(NFEET, dtype=bool)
        else:
            self.feet_last = np.asarray(feet_last, dtype=float).reshape(NFEET, 2).copy()
            self.last_mask = (np.ones(NFEET, dtype=bool) if last_mask is None
                              else np.asarray(last_mask, dtype=bool).reshape(NFEET).copy())
        lf = np.flatnonzero(self.last_mask)
        self._last_idx = np.array([2 * i + a for i in lf for a in range(2)], dtype=int)
        self._last_target = (self.feet_last[lf].reshape(-1) if lf.size else np.zeros(0))

        # constant parts of the derivatives
        dt = self.dt
        Fx0 = np.eye(NX)
        Fx0[0:3, 6:9] += dt * np.eye(3)
        Fx0[3:6, 9:12] += dt * self.RzT
        self._Fx0 = Fx0
        Fu0 = np.zeros((NX, 3 * ns))
        for j in range(ns):
            Fu0[6:9, 3 * j:3 * j + 3] = dt / self.mass * np.eye(3)
        self._Fu0 = Fu0
        Lxx = np.zeros((NX, NX))
        Lxx[np.arange(12), np.arange(12)] = self.w_state
        if self._sh_idx.size:
            Lxx[12 + self._sh_idx, 12 + self._sh_idx] += self._sh_w
        if self._last_idx.size:
            Lxx[12 + self._last_idx, 12 + self._last_idx] += self.w_last
        self._Lxx = Lxx
        self._Lxu = np.zeros((NX, 3 * ns))

    def createData(self):
        return _NodeData(self)

    # -- pieces -----------------------------------------------------------------------
    def _forces(self, u) -> np.ndarray:
        if u is None or self.nu == 0:
            return np.zeros((0, 3))
        return np.asarray(u, dtype=float).reshape(-1, 3)

    def _levers(self, x: np.ndarray) -> np.ndarray:
        """(ns, 3) lever arms ``[P_i; foot_z] − p`` of the stance feet."""
        P = x[12:20].reshape(NFEET, 2)[self.stance]
        r = np.empty((self.stance.size, 3))
        r[:, :2] = P
        r[:, 2] = self.foot_z
        return r - x[0:3]

    def evaluate(self, x, u=None) -> tuple[np.ndarray, dict]:
        """Pure evaluation: ``(x_next (20,), cost terms dict)``."""
        x = np.asarray(x, dtype=float)
        F = self._forces(u)
        dt = self.dt
        xn = x.copy()
        xn[0:3] = x[0:3] + dt * x[6:9]
        xn[3:6] = x[3:6] + dt * (self.RzT @ x[9:12])
        fsum = F.sum(axis=0) if F.size else np.zeros(3)
        xn[6:9] = x[6:9] + dt * (fsum / self.mass + self.gvec)
        tau = np.cross(self._levers(x), F).sum(axis=0) if F.size else np.zeros(3)
        xn[9:12] = x[9:12] + dt * (self.Iw_inv @ tau)

        terms = _zero_terms()
        terms["state"], _ = self._state_cost(x)
        if F.size:
            terms["force"] = 0.5 * self.w_force * float(np.sum(F * F))
            h = np.maximum(F @ self.C.T - self.b, 0.0)
            terms["friction"] = 0.5 * self.w_friction * float(np.sum(h * h))
        P = x[12:20]
        if self._sh_idx.size:
            e = P[self._sh_idx] - self._sh_target
            terms["shoulder"] = 0.5 * float(self._sh_w @ (e * e))
        if self._last_idx.size:
            e = P[self._last_idx] - self._last_target
            terms["last"] = 0.5 * self.w_last * float(e @ e)
        return xn, terms

    def calcDiff(self, data, x, u=None):
        x = np.asarray(x, dtype=float)
        F = self._forces(u)
        dt = self.dt
        ns = self.stance.size
        Fx = self._Fx0.copy()
        Fu = self._Fu0.copy()
        if ns:
            fsum = F.sum(axis=0)
            Fx[9:12, 0:3] = dt * self.Iw_inv @ _skew(fsum)
            r = self._levers(x)
            for j, i in enumerate(self.stance):
                Fx[9:12, 12 + 2 * i:14 + 2 * i] = -dt * (self.Iw_inv @ _skew(F[j]))[:, :2]
                Fu[9:12, 3 * j:3 * j + 3] = dt * self.Iw_inv @ _skew(r[j])
        data.Fx[:, :] = Fx
        if self.nu:
            data.Fu[:, :] = Fu

        Lx = np.zeros(NX)
        _, Lx[:12] = self._state_cost(x)
        P = x[12:20]
        if self._sh_idx.size:
            Lx[12 + self._sh_idx] += self._sh_w * (P[self._sh_idx] - self._sh_target)
        if self._last_idx.size:
            Lx[12 + self._last_idx] += self.w_last * (P[self._last_idx] - self._last_target)
        data.Lx[:] = Lx
        data.Lxx[:, :] = self._Lxx
        if self.nu:
            Lu = self.w_force * F.copy()
            Luu = self.w_force * np.eye(self.nu)
            h = F @ self.C.T - self.b                      # (ns, 6)
            for j in range(ns):
                act = h[j] > 0.0
                if np.any(act):
                    Ca = self.C[act]
                    Lu[j] += self.w_friction * (Ca.T @ h[j, act])
                    Luu[3 * j:3 * j + 3, 3 * j:3 * j + 3] += self.w_friction * (Ca.T @ Ca)
            data.Lu[:] = Lu.reshape(-1)
            data.Luu[:, :] = Luu
            data.Lxu[:, :] = self._Lxu


# ---------------------------------------------------------------------------------------
# step node
# ---------------------------------------------------------------------------------------
class StepNodeModel(_StateCostMixin, crocoddyl.ActionModelAbstract):
    """Step node of docs/formulation.md §3 with the step-node costs of docs/formulation.md §4.

    :param params: :class:`MPCParams`.
    :param landing: (4,) bool, landing feet ``L`` of this step.
    :param x_ref: (12,) ``Xref_k`` of the dynamic node ``k`` that follows the step node.
    :param shoulders: (4, 2) ``Psh_k`` of that dynamic node.
    """

    def __init__(self, params: MPCParams, landing, x_ref, shoulders):
        _check_params(params)
        landing = np.asarray(landing, dtype=bool).reshape(-1)
        if landing.size != NFEET:
            raise ValueError("landing must have 4 entries")
        self.landing = landing.copy()
        self.feet = np.flatnonzero(landing)
        nl = int(self.feet.size)
        crocoddyl.ActionModelAbstract.__init__(self, crocoddyl.StateVector(NX), 2 * nl, 1)
        self.params = params
        self._init_state_cost(params, x_ref)
        self.shoulders = np.asarray(shoulders, dtype=float).reshape(NFEET, 2).copy()
        self.w_step = float(params.w_step)
        w_sh = np.asarray(params.w_shoulder, dtype=float)

        self._idx = np.array([2 * i + a for i in self.feet for a in range(2)], dtype=int)  # into P
        self._w = np.tile(w_sh, nl)
        self._target = self.shoulders[self.feet].reshape(-1)
        B2 = np.zeros((8, 2 * nl))
        B2[self._idx, np.arange(2 * nl)] = 1.0
        self.B2 = B2
        Fu = np.zeros((NX, 2 * nl))
        Fu[12:20] = B2
        self._Fu = Fu
        self._Fx = np.eye(NX)
        Lxx = np.zeros((NX, NX))
        Lxx[np.arange(12), np.arange(12)] = self.w_state
        Lxx[12 + self._idx, 12 + self._idx] += self._w
        self._Lxx = Lxx
        Lxu = np.zeros((NX, 2 * nl))
        Lxu[12 + self._idx, np.arange(2 * nl)] = self._w
        self._Lxu = Lxu
        self._Luu = np.diag(self._w + self.w_step)

    def createData(self):
        return _NodeData(self)

    def _du(self, u) -> np.ndarray:
        if u is None or self.nu == 0:
            return np.zeros(0)
        return np.asarray(u, dtype=float).reshape(-1)

    def evaluate(self, x, u=None) -> tuple[np.ndarray, dict]:
        x = np.asarray(x, dtype=float)
        du = self._du(u)
        xn = x.copy()
        if du.size:
            xn[12 + self._idx] += du
        terms = _zero_terms()
        terms["state"], _ = self._state_cost(x)
        terms["step"] = 0.5 * self.w_step * float(du @ du)
        if du.size:
            e = xn[12 + self._idx] - self._target
            terms["shoulder"] = 0.5 * float(self._w @ (e * e))
        return xn, terms

    def calcDiff(self, data, x, u=None):
        x = np.asarray(x, dtype=float)
        du = self._du(u)
        data.Fx[:, :] = self._Fx
        Lx = np.zeros(NX)
        _, Lx[:12] = self._state_cost(x)
        if self.nu:
            data.Fu[:, :] = self._Fu
            e = x[12 + self._idx] + du - self._target
            Lx[12 + self._idx] = self._w * e
            data.Lu[:] = self.w_step * du + self._w * e
            data.Luu[:, :] = self._Luu
            data.Lxu[:, :] = self._Lxu
        data.Lx[:] = Lx
        data.Lxx[:, :] = self._Lxx


# ---------------------------------------------------------------------------------------
# terminal node
# ---------------------------------------------------------------------------------------
class TerminalNodeModel(_StateCostMixin, crocoddyl.ActionModelAbstract):
    """Terminal node: ``½ Σ_j w_state[j] (X_N − Xref_N)_j²`` (nothing on P)."""

    def __init__(self, params: MPCParams, x_ref):
        crocoddyl.ActionModelAbstract.__init__(self, crocoddyl.StateVector(NX), 0, 1)
        self.params = params
        self._init_state_cost(params, x_ref)
        Lxx = np.zeros((NX, NX))
        Lxx[np.arange(12), np.arange(12)] = self.w_state
        self._Lxx = Lxx

    def createData(self):
        return _NodeData(self)

    def evaluate(self, x, u=None) -> tuple[np.ndarray, dict]:
        x = np.asarray(x, dtype=float)
        terms = _zero_terms()
        terms["state"], _ = self._state_cost(x)
        return x.copy(), terms

    def calcDiff(self, data, x, u=None):
        Lx = np.zeros(NX)
        _, Lx[:12] = self._state_cost(np.asarray(x, dtype=float))
        data.Lx[:] = Lx
        data.Lxx[:, :] = self._Lxx
        data.Fx[:, :] = np.eye(NX)


# ---------------------------------------------------------------------------------------
# problem construction
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class NodeInfo:
    """One entry of the ``layout`` returned by :func:`build_problem` (one per action model,
    in problem order; the terminal node is the last entry).

    :ivar kind: ``"dynamic"``, ``"step"`` or ``"terminal"``.
    :ivar k: dynamic-node index (for a step node: the dynamic node that follows it;
        for the terminal node: ``N``).
    :ivar step: step index ``s`` (0..S−1) for step nodes, else −1.
    :ivar feet: (4,) bool — contacts of a dynamic node, landing feet of a step node,
        all False for the terminal node.
    :ivar row: gait row the node belongs to (terminal: R).
    :ivar last: (4,) bool — feet of the freeze term on this node (dynamic nodes only).
    """

    kind: str
    k: int
    step: int
    feet: tuple
    row: int
    last: tuple = (False, False, False, False)


def parse_gait(gait) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """Rows of the gait matrix as ``(n_r, contacts_r (4,) bool, landing_r (4,) bool)``;
    ``landing_0`` is all False (row 0 gets no step node)."""
    G = np.asarray(gait)
    if G.ndim != 2 or G.shape[1] != 5 or G.shape[0] < 1:
        raise ValueError(f"gait must be an (R, 5) array, got shape {G.shape}")
    if not np.all(G == np.round(G)):
        raise ValueError("gait must be integer")
    G = G.astype(int)
    if np.any(G[:, 0] < 1):
        raise ValueError("every gait row must last at least one node")
    if not np.all(np.isin(G[:, 1:], (0, 1))):
        raise ValueError("gait contact flags must be 0 or 1")
    rows = []
    prev = None
    for r in range(G.shape[0]):
        c = G[r, 1:].astype(bool)
        landing = np.zeros(NFEET, dtype=bool) if prev is None else (c & ~prev)
        rows.append((int(G[r, 0]), c, landing))
        prev = c
    return rows


def _build_models(params, gait, x_ref, shoulders, feet_last=None):
    _check_params(params)
    if not params.optimize_footsteps:
        raise ValueError("crocoddyl_reference models the footstep-optimising problem "
                         "(params.optimize_footsteps=True) only")
    rows = parse_gait(gait)
    N = sum(n for n, _, _ in rows)
    x_ref = np.asarray(x_ref, dtype=float)
    shoulders = np.asarray(shoulders, dtype=float)
    if x_ref.shape != (N + 1, 12):
        raise ValueError(f"x_ref must be ({N + 1}, 12) for this gait, got {x_ref.shape}")
    if shoulders.shape != (N + 1, NFEET, 2):
        raise ValueError(f"shoulders must be ({N + 1}, 4, 2), got {shoulders.shape}")
    if feet_last is not None:
        feet_last = np.asarray(feet_last, dtype=float).reshape(NFEET, 2)

    models, layout = [], []
    k = 0
    s = 0
    first_step_landing = None     # landing feet of the first step node (freeze)
    freeze_pending = False
    for r, (n, c, landing) in enumerate(rows):
        if r > 0 and landing.any():
            models.append(StepNodeModel(params, landing, x_ref[k], shoulders[k]))
            layout.append(NodeInfo("step", k, s, tuple(bool(v) for v in landing), r))
            if s == 0 and feet_last is not None:
                first_step_landing = landing.copy()
                freeze_pending = True
            s += 1
        for _ in range(n):
            if freeze_pending:
                mdl = DynamicNodeModel(params, c, x_ref[k], shoulders[k], x_ref[k, 5],
                                       feet_last=feet_last, last_mask=first_step_landing)
                last = tuple(bool(v) for v in first_step_landing)
                freeze_pending = False
            else:
                mdl = DynamicNodeModel(params, c, x_ref[k], shoulders[k], x_ref[k, 5])
                last = (False,) * NFEET
            models.append(mdl)
            layout.append(NodeInfo("dynamic", k, -1, tuple(bool(v) for v in c), r, last))
            k += 1
    terminal = TerminalNodeModel(params, x_ref[N])
    layout.append(NodeInfo("terminal", N, -1, (False,) * NFEET, len(rows)))
    return models, terminal, layout, N, s


def build_problem(params: MPCParams, x0, feet, gait, x_ref, shoulders, feet_last=None):
    """Build the crocoddyl problem of docs/formulation.md §3–§4.

    :param x0: (12,) initial centroidal state.
    :param feet: (4, 2) initial foot positions ``P_0`` (stance feet where they stand,
        swing feet at their predicted target / lift-off point).
    :param gait: (R, 5) gait matrix.
    :param x_ref: (N+1, 12), :param shoulders: (N+1, 4, 2).
    :param feet_last: (4, 2) ``Plast``; given => freeze term on the first dynamic node after
        the first step node, for the landing feet of that step node.
    :returns: ``(crocoddyl.ShootingProblem, layout: list[NodeInfo])``.
    """
    models, terminal, layout, _, _ = _build_models(params, gait, x_ref, shoulders, feet_last)
    y0 = _augmented(x0, feet)
    problem = crocoddyl.ShootingProblem(y0, models, terminal)
    _single_thread(problem)
    return problem, layout


_MULTITHREADING: bool | None = None


def _single_thread(problem) -> None:
    """``problem.nthreads = 1``. A crocoddyl built without OpenMP prints a warning on
    every such assignment (and runs single-threaded anyway): detect that once, with the C
    stderr redirected, and skip the assignment afterwards."""
    global _MULTITHREADING
    if _MULTITHREADING is None:
        import os
        import sys
        import tempfile
        sys.stderr.flush()
        saved = os.dup(2)
        with tempfile.TemporaryFile() as tmp:
            os.dup2(tmp.fileno(), 2)
            try:
                problem.nthreads = 1
            finally:
                os.dup2(saved, 2)
                os.close(saved)
            tmp.seek(0)
            _MULTITHREADING = b"multithreading support is not enabled" not in tmp.read()
        return
    if _MULTITHREADING:
        problem.nthreads = 1


def _augmented(x0, feet) -> np.ndarray:
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    if x0.size != 12:
        raise ValueError("x0 must have 12 entries")
    return np.concatenate([x0, np.asarray(feet, dtype=float).reshape(8)])


# ---------------------------------------------------------------------------------------
# solving
# ---------------------------------------------------------------------------------------
@dataclass
class ReferenceSolution:
    """Result of :func:`solve_reference`.

    :ivar cost: total cost of docs/formulation.md §4 (all nodes, including the constant node-0 terms).
    :ivar cost_terms: per-term totals: state, force, friction, shoulder, step, last.
    :ivar states: (N+1, 12) X at the dynamic-node boundaries.
    :ivar forces: (N, 4, 3) world forces; zero rows for swing feet.
    :ivar footholds: (S, 4, 2) all feet after each step node.
    :ivar converged: reduced gradient below ``grad_tol`` (and the solver did not fail).
    :ivar iterations: total solver iterations.
    :ivar grad_norm: max |∂J/∂u| of the reduced (single-shooting) cost at the solution.
    :ivar stop: crocoddyl's last stopping criterion value.
    :ivar solver: "fddp" or "ddp".
    :ivar solve_time: wall seconds spent in crocoddyl's ``solve``.
    :ivar xs, us: the crocoddyl trajectories (use as ``init`` to warm-start).
    :ivar layout: the :class:`NodeInfo` list of the problem.
    :ivar node_costs: cost of each node (problem order, terminal last).
    :ivar feasibility: max dynamics defect of xs (0 after a feasible solve).
    """

    cost: float
    cost_terms: dict
    states: np.ndarray
    forces: np.ndarray
    footholds: np.ndarray
    converged: bool
    iterations: int
    grad_norm: float = float("nan")
    stop: float = float("nan")
    solver: str = "fddp"
    solve_time: float = 0.0
    xs: list = field(default_factory=list, repr=False)
    us: list = field(default_factory=list, repr=False)
    layout: list = field(default_factory=list, repr=False)
    node_costs: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    feasibility: float = 0.0


def _initial_guess(problem, layout, params, shoulders):
    """Controls: vertical forces m·g/#contacts per stance foot; ΔP = shoulders − current.
    States: rollout."""
    models = problem.runningModels
    us = []
    y = np.array(problem.x0)
    for mdl, info in zip(models, layout):
        if info.kind == "dynamic":
            ns = mdl.stance.size
            u = np.zeros(3 * ns)
            if ns:
                u[2::3] = params.mass * params.g / ns
        else:
            P = y[12:20].reshape(NFEET, 2)
            u = (shoulders[info.k][mdl.feet] - P[mdl.feet]).reshape(-1)
        xn, _ = mdl.evaluate(y, u)
        us.append(u)
        y = xn
    xs = problem.rollout(us)
    return list(xs), us


def reduced_gradient(problem) -> np.ndarray:
    """Gradient of the single-shooting cost wrt all controls, using the derivatives
    currently stored in ``problem``'s datas (call ``problem.calc``/``calcDiff`` on a
    *feasible* trajectory first). Returns the concatenated gradient."""
    datas = problem.runningDatas
    lam = np.array(problem.terminalData.Lx)
    grads = []
    for d in reversed(list(datas)):
        Fu = np.array(d.Fu)
        if Fu.shape[1]:
            grads.append(np.array(d.Lu) + Fu.T @ lam)
        lam = np.array(d.Lx) + np.array(d.Fx).T @ lam
    grads.reverse()
    return np.concatenate(grads) if grads else np.zeros(0)


def _extract(problem, layout, xs, us, N, S):
    states = np.zeros((N + 1, 12))
    forces = np.zeros((N, NFEET, 3))
    footholds = np.zeros((S, NFEET, 2))
    models = problem.runningModels
    for t, (mdl, info) in enumerate(zip(models, layout)):
        if info.kind == "dynamic":
            states[info.k] = np.asarray(xs[t])[:12]
            if mdl.nu:
                forces[info.k, mdl.stance] = np.asarray(us[t]).reshape(-1, 3)
        elif info.kind == "step":
            footholds[info.step] = np.asarray(xs[t + 1])[12:20].reshape(NFEET, 2)
    states[N] = np.asarray(xs[-1])[:12]
    return states, forces, footholds


def _costs(problem, xs, us):
    """Evaluate every node (model.evaluate) at the given xs/us: (total, terms, node_costs)."""
    terms = _zero_terms()
    node_costs = []
    for t, mdl in enumerate(problem.runningModels):
        _, tt = mdl.evaluate(np.asarray(xs[t]), np.asarray(us[t]))
        for key, val in tt.items():
            terms[key] += val
        node_costs.append(sum(tt.values()))
    _, tt = problem.terminalModel.evaluate(np.asarray(xs[-1]))
    for key, val in tt.items():
        terms[key] += val
    node_costs.append(sum(tt.values()))
    return float(sum(terms.values())), terms, np.asarray(node_costs)


def solve_reference(params: MPCParams, x0, feet, gait, x_ref, shoulders, feet_last=None,
                    init=None, max_iter: int = 500, th_stop: float = 1e-20,
                    solver: str = "fddp", grad_tol: float = 1e-8) -> ReferenceSolution:
    """Solve the problem of docs/formulation.md with crocoddyl.

    :param init: warm start — a :class:`ReferenceSolution` of the same gait pattern, or a
        pair ``(xs, us)`` in crocoddyl format; default: rollout of vertical forces
        ``m·g/#contacts`` and ``ΔP = shoulders − current``.
    :param max_iter: solver iteration cap.
    :param th_stop: crocoddyl stopping threshold. crocoddyl's ``stop`` is the expected cost
        decrease of the next Newton step (≈ ½ Σ Quᵀ Quu⁻¹ Qu, absolute), not a gradient
        norm: 1e-12 leaves max|∂J/∂u| ~ 1e-7; the default 1e-20 gives ~ 1e-11. It is
        reached in ~10–40 iterations usually (convergence is linear: the Gauss–Newton
        Hessian misses the bilinear torque's curvature), ≤ ~150 on hard cases.
    :param solver: ``"fddp"`` (SolverFDDP) or ``"ddp"`` (SolverDDP).
    :param grad_tol: ``converged`` requires max |∂J/∂u| (reduced gradient) below this.
    """
    problem, layout = build_problem(params, x0, feet, gait, x_ref, shoulders, feet_last)
    N = layout[-1].k
    S = sum(1 for info in layout if info.kind == "step")
    shoulders = np.asarray(shoulders, dtype=float)

    if init is None:
        xs0, us0 = _initial_guess(problem, layout, params, shoulders)
        feasible = True
    else:
        if isinstance(init, ReferenceSolution):
            xs0, us0 = list(init.xs), list(init.us)
        else:
            xs0, us0 = list(init[0]), list(init[1])
        xs0 = [np.asarray(x, dtype=float) for x in xs0]
        us0 = [np.asarray(u, dtype=float) for u in us0]
        if len(xs0) != problem.T + 1 or len(us0) != problem.T:
            raise ValueError("init does not match the problem's node count")
        xs0[0] = np.array(problem.x0)
        feasible = False

    if solver == "fddp":
        sol = crocoddyl.SolverFDDP(problem)
    elif solver == "ddp":
        sol = crocoddyl.SolverDDP(problem)
    else:
        raise ValueError(f"solver must be 'fddp' or 'ddp', got {solver!r}")
    sol.th_stop = th_stop
    sol.setCallbacks([])

    t0 = time.perf_counter()
    ok = sol.solve(xs0, us0, int(max_iter), feasible, 1e-9)
    solve_time = time.perf_counter() - t0
    iterations = int(sol.iter)

    xs = [np.array(x) for x in sol.xs]
    us = [np.array(u) for u in sol.us]
    # make the returned trajectory exactly feasible (FDDP closes gaps in one full step;
    # a tiny residual gap may remain when it stops on max_iter)
    xr = [np.array(x) for x in problem.rollout(us)]
    feasibility = max(float(np.max(np.abs(a - b))) for a, b in zip(xs, xr))
    xs = xr
    problem.calc(xs, us)
    problem.calcDiff(xs, us)
    g = reduced_gradient(problem)
    grad_norm = float(np.max(np.abs(g))) if g.size else 0.0

    cost, terms, node_costs = _costs(problem, xs, us)
    states, forces, footholds = _extract(problem, layout, xs, us, N, S)
    return ReferenceSolution(
        cost=cost, cost_terms=terms, states=states, forces=forces, footholds=footholds,
        converged=bool(grad_norm < grad_tol and np.isfinite(cost)), iterations=iterations,
        grad_norm=grad_norm, stop=float(sol.stop), solver=solver, solve_time=solve_time,
        xs=xs, us=us, layout=layout, node_costs=node_costs, feasibility=feasibility,
    )


def total_cost(params: MPCParams, x0, feet, gait, x_ref, shoulders, states, forces,
               footholds, feet_last=None) -> tuple[float, dict]:
    """§4 cost of a GIVEN trajectory (e.g. another solver's solution), evaluated with the
    models' ``calc``: ``(total, terms)``.

    :param states: (N+1, 12) X at the dynamic-node boundaries (used as given: dynamics
        defects, if any, are not checked — compare states separately).
    :param forces: (N, 4, 3) world forces (swing-foot rows ignored).
    :param footholds: (S, 4, 2) feet after each step node (only the landing feet's
        entries are used; the other feet keep their previous position).
    """
    problem, layout = build_problem(params, x0, feet, gait, x_ref, shoulders, feet_last)
    states = np.asarray(states, dtype=float)
    forces = np.asarray(forces, dtype=float)
    footholds = np.asarray(footholds, dtype=float)
    N = layout[-1].k
    S = sum(1 for info in layout if info.kind == "step")
    if states.shape != (N + 1, 12) or forces.shape != (N, NFEET, 3):
        raise ValueError("states must be (N+1, 12) and forces (N, 4, 3)")
    if footholds.reshape(-1, NFEET, 2).shape[0] != S:
        raise ValueError(f"footholds must be ({S}, 4, 2) for this gait")
    footholds = footholds.reshape(S, NFEET, 2)
    P = np.asarray(feet, dtype=float).reshape(8).copy()
    datas = problem.runningDatas
    terms = _zero_terms()
    for t, (mdl, info) in enumerate(zip(problem.runningModels, layout)):
        y = np.concatenate([states[info.k], P])
        if info.kind == "dynamic":
            u = forces[info.k, mdl.stance].reshape(-1)
        else:
            Pm = P.reshape(NFEET, 2)
            u = (footholds[info.step, mdl.feet] - Pm[mdl.feet]).reshape(-1)
            P = P.copy()
            P.reshape(NFEET, 2)[mdl.feet] = footholds[info.step, mdl.feet]
        mdl.calc(datas[t], y, u)
        for key, val in datas[t].terms.items():
            terms[key] += val
    y = np.concatenate([states[N], P])
    problem.terminalModel.calc(problem.terminalData, y)
    for key, val in problem.terminalData.terms.items():
        terms[key] += val
    return float(sum(terms.values())), terms
