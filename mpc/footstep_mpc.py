"""The footstep-optimising MPC of ``docs/formulation.md`` and the plain force MPC.

One QP builder serves both (``docs/formulation.md`` §7):

* ``optimize_footsteps=True``: the augmented model ``Y = [X; P]`` with a step node
  (input ``ΔP`` → ``dp``) before every touchdown row of the gait matrix; the bilinear
  lever arm ``([P_i; z] − p) × f_i`` is linearised at the current iterate (§5) and the
  problem is solved by SQP (``max_iterations`` QPs; 1 = real-time iteration).
* ``optimize_footsteps=False``: footholds are inputs, there are no step nodes and the
  lever arms are taken about ``x_ref`` — the linear force MPC.

The step nodes keep ``X`` unchanged, and ``P`` only changes at step nodes, so the QP keeps
as decision variables the states ``X_1..X_N`` at the dynamic-node boundaries, the forces
of the stance feet and the ``dp`` of every step node; foot positions are the affine map
``P_k = P0 + T_k·dp``. This is the problem of ``docs/formulation.md`` with the equalities ``P⁺ = P`` and
``X⁺ = X`` substituted, so costs and optimum are the same.

With foothold regions (§11, ``solve(regions=...)``) every landing gets a fixed number of
region rows ``A_r·p_i − s ≤ b_r`` with one slack each (``s ≥ 0``, cost ``w_region·s``).

The sparsity pattern (``_Pattern``) is built once per gait matrix (and number of region
rows per landing) and cached together with its OSQP workspace (its index structure also
across planners with equal parameters: the env builds a planner per episode); each cycle only recomputes
value arrays with numpy and scatters them into the CSC data through precomputed
permutations (``update(Px=, Ax=, q=, l=, u=)``).
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import osqp
import scipy.sparse as sp

from .gait import gait_contacts, landing_feet
from .params import MPCParams
from .references import rotate_xy, yaw_rotation
from .regions import RegionSet, prepare_regions, stack_regions
from .rescue import solve_clarabel

OSQP_INF = 1e30
#: Extra weight of the region rows (and slack bounds) in this module's equilibration of
#: region patterns (``_Pattern.setup``). A row weighted by k behaves as if its ADMM
#: penalty rho were k² larger; the region rows act on footholds that the stiff dynamics
#: equalities (rho × 1e3 in OSQP) also hold, and with OSQP's own (equilibrating) scaling
#: their multipliers build up slowly: the walking RTI of ``benchmarks.bench_mpc`` with
#: stones needs a median of ~1000 ADMM iterations there, here 80 at weight 10, 65 at 30,
#: 60 at 50 (with a longer tail: 90th percentile 160 against 130), 40 without regions.
REGION_ROW_WEIGHT = 30.0
#: Ruiz equilibration iterations and factor limits (OSQP's defaults).
_RUIZ_ITERATIONS, _MIN_SCALING, _MAX_SCALING = 10, 1e-4, 1e4
#: A plan whose region slack exceeds this (m) is flagged (``Plan.region_flagged``, §11).
REGION_FLAG = 1e-3
#: With the leg reach (§12), a landing's candidate regions are those that meet its
#: reachable box inset by this much (m), and its guess is clipped into that inset box: a
#: stone the leg reaches with room, not one that a far guess lies nearest to (§11,
#: "Assignment"); a strip of overlap a few cm wide also stalls ADMM (``mpc.rescue``).
REACH_ASSIGN_INSET = 0.02
_SOLVED = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)


_SKEW_INDEX = np.array([0, 2, 1, 2, 0, 0, 1, 0, 0])
_SKEW_SIGN = np.array([0.0, -1.0, 1.0, 1.0, 0.0, -1.0, -1.0, 1.0, 0.0])


def skew(v: np.ndarray) -> np.ndarray:
    """Batched cross-product matrices: ``skew(a) @ b == a × b``; (..., 3) → (..., 3, 3)."""
    return (v[..., _SKEW_INDEX] * _SKEW_SIGN).reshape(v.shape[:-1] + (3, 3))


def gait_structure(gait: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Contacts per node (N, 4) bool, and for every step node its dynamic-node index (S,)
    and landing feet (S, 4) bool (``docs/formulation.md`` §1, §3: a step node before each row r > 0 whose
    landing set is non-empty)."""
    contacts = gait_contacts(gait)
    row_start = np.concatenate([[0], np.cumsum(gait[:, 0])[:-1]])
    steps = landing_feet(gait)
    step_nodes = np.array([row_start[r] for r, _ in steps], dtype=int)
    landing = np.array([mask for _, mask in steps], dtype=bool).reshape(-1, 4)
    return contacts, step_nodes, landing


def freeze_active(swinging: np.ndarray, time_to_touchdown: np.ndarray, t_freeze: float) -> bool:
    """Whether the freeze term (``docs/formulation.md`` §6) applies this cycle: a swinging
    foot lands within ``t_freeze`` s. Its ``feet_last`` are then the held targets.

    :param swinging: (4,) bool; :param time_to_touchdown: (4,) s; :param t_freeze: s.
    """
    return bool(np.any(swinging) and np.min(np.where(swinging, time_to_touchdown, np.inf)) <= t_freeze + 1e-9)


class Problem(NamedTuple):
    """The arrays of one :meth:`FootstepMPC.solve` call, validated (float, the shapes of the
    gait's pattern, finite); ``docs/formulation.md`` §10 names them."""

    x0: np.ndarray                  #: (12,) current centroidal state
    feet: np.ndarray                #: (4, 2) xy of each foot now
    x_ref: np.ndarray               #: (N+1, 12) reference states
    shoulders: np.ndarray           #: (N+1, 4, 2) shoulder references
    feet_last: np.ndarray | None    #: (4, 2) previous footholds, or None: no freeze term (§6)
    footholds: np.ndarray | None    #: (S, 4, 2) fixed footholds (force MPC), or None


class Trajectory(NamedTuple):
    """A solution of the problem as the cost reads it."""

    states: np.ndarray              #: (N+1, 12) X at the dynamic-node boundaries
    forces: np.ndarray              #: (N, 4, 3) world forces, zero for feet in the air
    feet_nodes: np.ndarray          #: (N, 4, 2) feet at each dynamic node
    footholds: np.ndarray           #: (S, 4, 2) feet after each step node
    dp: np.ndarray                  #: (2·Σ|L|,) the step nodes' ΔP, concatenated


class Linearisation(NamedTuple):
    """The point of an SQP iteration (``docs/formulation.md`` §5) and the node rotations."""

    P_lin: np.ndarray               #: (N, 4, 2) feet P̄ at each node
    p_lin: np.ndarray               #: (N, 3) CoM p̄ at each node
    f_lin: np.ndarray | None        #: (K, 3) forces f̄ of the stance pairs (None: linear dynamics)
    f_iter: np.ndarray | None       #: (K, 3) forces of the friction active set (None: no penalty)
    R: np.ndarray                   #: (N, 3, 3) R_z of the reference yaw per node
    Iw_inv: np.ndarray              #: (N, 3, 3) I_w⁻¹ per node


@dataclass
class Plan:
    """Result of :meth:`FootstepMPC.solve` (``docs/formulation.md`` §10)."""

    states: np.ndarray            #: (N+1, 12) X at the dynamic-node boundaries
    forces: np.ndarray            #: (N, 4, 3) world forces, zero rows for feet in the air
    footholds: np.ndarray         #: (S, 4, 2) all feet after each step node
    feet_per_node: np.ndarray     #: (N, 4, 2) foot positions used by each dynamic node
    step_nodes: np.ndarray        #: (S,) dynamic-node index that follows each step node
    landing: np.ndarray           #: (S, 4) landing feet of each step node
    contacts: np.ndarray          #: (N, 4) contact flags per dynamic node
    cost: float                   #: total cost of ``docs/formulation.md`` §4 at the returned solution
    cost_terms: dict              #: the cost split by term
    status: str                   #: OSQP status of the last QP, or "fallback: ..." / "cold fallback: ..."
    iterations: int               #: SQP iterations run
    converged: bool               #: SQP step below ``sqp_tol`` (always False for a fallback)
    solve_time: float             #: seconds inside OSQP solves
    update_time: float            #: seconds inside OSQP updates (incl. re-factorisation)
    setup_time: float             #: seconds of OSQP setup (first use of a gait pattern)
    wall_time: float              #: seconds of the whole call
    osqp_iterations: int = 0      #: ADMM iterations summed over the QPs
    rescued_qps: int = 0          #: QPs of this call that OSQP left unsolved and Clarabel solved (``MPCParams.qp_rescue``)
    fallback: bool = False        #: True when the QP failed and the shifted previous plan is returned
    step_size: float = np.inf     #: max |Δz| of the last SQP iteration
    duals: tuple | None = None    #: (dynamics (N, 12), friction (N, 4, 6) or None) multipliers
    reach_violation: float = 0.0  #: largest distance (m) a landed foot leaves its reach box (``MPCParams.reach``; solver tolerance)
    #: (S, 4) index into ``regions`` of the region assigned to each landing, −1 where the
    #: foot does not land at that step node (all −1 without regions), ``docs/formulation.md`` §11
    region_assignment: np.ndarray | None = None
    #: largest region-row violation of the footholds (m, the optimal slack); a plan above
    #: 1e-3 (1 mm) is flagged: a foot lands off its region (0.0 without regions)
    region_violation: float = 0.0

    @property
    def region_flagged(self) -> bool:
        """``region_violation > 1e-3``: a landing leaves its assigned region by over 1 mm."""
        return self.region_violation > REGION_FLAG

    @property
    def osqp_time(self) -> float:
        """OSQP's own time: ``solve_time + update_time``."""
        return self.solve_time + self.update_time


def _csc_from_coo(rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]):
    """CSC structure of a duplicate-free COO pattern, and ``perm`` so that
    ``csc.data = coo_values[perm]`` (explicit zeros are kept in the pattern)."""
    perm = np.lexsort((rows, cols))
    key = rows.astype(np.int64) * shape[1] + cols
    if np.unique(key).size != key.size:
        raise RuntimeError("internal error: duplicate entries in the QP pattern")
    indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=shape[1]))])
    mat = sp.csc_matrix((np.zeros(rows.size), rows[perm], indptr), shape=shape)
    return mat, perm


def _osqp_setup(P: sp.csc_matrix, q, A: sp.csc_matrix, l, u, **settings) -> osqp.OSQP:
    """``osqp.OSQP().setup(P, q, A, l, u, **settings)`` for this module's problems, without the
    interface's ≈ 0.8 ms: ``OSQP()`` probes for the CUDA and MKL algebras by failing imports
    and ``setup`` re-checks the matrices (triangle, format, sorted indices, bounds clipped to
    OSQP's infinity), which ``_Pattern`` builds so. The same compiled setup with the same
    arguments and the same ``update_rho`` after it; tests/test_mpc.py checks the two agree."""
    solver = osqp.OSQP(algebra="builtin")
    ext = solver.ext
    solver.m, solver.n = A.shape[0], P.shape[0]
    solver._derivative_cache.update(P=P, q=q, A=A, l=l, u=u)   # what its update() keeps in step
    solver.settings = ext.OSQPSettings()
    ext.osqp_set_default_settings(solver.settings)
    solver.update_settings(**settings)
    solver._solver = solver.raises_error(ext.OSQPSolver, ext.CSC(P.astype(float)), q.astype(float),
                                         ext.CSC(A.astype(float)), l.astype(float), u.astype(float),
                                         solver.m, solver.n, solver.settings)
    if "rho" in settings:
        solver._solver.update_rho(settings["rho"])
    return solver


def _limit(v):
    """OSQP's limits on a scaling factor: tiny norms (empty rows/columns) leave it alone."""
    v = np.where(v < _MIN_SCALING, 1.0, v)
    return np.minimum(v, _MAX_SCALING)


def _ruiz(P: sp.csc_matrix, A: sp.csc_matrix, q: np.ndarray):
    """OSQP's modified Ruiz equilibration of ``[P Aᵀ; A 0]`` and its cost scaling:
    ``(D, E, c)`` so that ``c·D·P·D``, ``E·A·D``, ``c·D·q`` is the problem OSQP would solve.
    ``P`` is the upper triangle (CSC)."""
    n, m = P.shape[0], A.shape[0]
    Pr, Pc = P.indices, np.repeat(np.arange(n), np.diff(P.indptr))
    Ar, Ac = A.indices, np.repeat(np.arange(n), np.diff(A.indptr))
    D, E, c = np.ones(n), np.ones(m), 1.0

    def p_col_norms(Pv):
        col = np.zeros(n)
        np.maximum.at(col, Pc, np.abs(Pv))
        np.maximum.at(col, Pr, np.abs(Pv))            # the lower triangle
        return col

    for _ in range(_RUIZ_ITERATIONS):
        Pv, Av = c * D[Pr] * P.data * D[Pc], E[Ar] * A.data * D[Ac]
        col = p_col_norms(Pv)
        np.maximum.at(col, Ac, np.abs(Av))
        row = np.zeros(m)
        np.maximum.at(row, Ar, np.abs(Av))
        D = D / np.sqrt(_limit(col))
        E = E / np.sqrt(_limit(row))
        c_norm = _limit(np.array([p_col_norms(c * D[Pr] * P.data * D[Pc]).mean()]))[0]
        q_norm = _limit(np.array([np.max(np.abs(c * D * q))]))[0]
        c = c / _limit(np.array([max(c_norm, q_norm)]))[0]
    return D, E, c


#: Pristine patterns (never solved) by ``(params, gait, region rows)``: a planner copies its
#: patterns from here (:func:`_new_pattern`), so that a new planner with the parameters of
#: an old one (the env builds one per episode) skips the index building (~1 ms a pattern).
_TEMPLATES: dict = {}
_MAX_TEMPLATES = 512


def _new_pattern(params: MPCParams, gait: np.ndarray, n_region_rows: int) -> "_Pattern":
    """A fresh :class:`_Pattern` (no workspace, initial values) of ``gait`` (int64, C order)."""
    key = (params, gait.shape, gait.tobytes(), n_region_rows)
    template = _TEMPLATES.get(key)
    if template is None:
        if len(_TEMPLATES) >= _MAX_TEMPLATES:
            _TEMPLATES.clear()
        template = _TEMPLATES[key] = _Pattern(params, gait, n_region_rows)
    return template.fresh_copy()


class _Pattern:
    """Index structure, constant values and OSQP workspace of one gait matrix."""

    def __init__(self, params: MPCParams, gait: np.ndarray, n_region_rows: int = 0):
        self.params = params
        self.gait = gait.copy()
        self.bilinear = params.optimize_footsteps
        self.contacts, self.step_nodes, self.landing = gait_structure(gait)
        N = self.N = gait[:, 0].sum()
        S = self.S = self.step_nodes.size
        dt = params.dt

        # Stance pairs (k, i), node-major.
        self.pk, self.pi = np.nonzero(self.contacts)
        K = self.K = self.pk.size
        # Incidence node ← pair, to sum per-foot terms per node with one matmul.
        self.node_of_pair = np.zeros((N, K))
        self.node_of_pair[self.pk, np.arange(K)] = 1.0

        # Step index that sets each foot's position at each node (−1: the input `feet`).
        last_step = -np.ones((N, 4), dtype=int)
        for s in range(S):
            last_step[self.step_nodes[s]:, self.landing[s]] = s
        self.last_step = last_step
        # Last step at or before each step s for every foot (for footholds after step s).
        self.last_step_after = -np.ones((S, 4), dtype=int)
        for s in range(S):
            self.last_step_after[s:, self.landing[s]] = s

        # dp variables: one xy pair per landing foot per step (only when optimising).
        if self.bilinear:
            self.ds, self.di = np.nonzero(self.landing)
        else:
            self.ds = self.di = np.zeros(0, dtype=int)
        M = self.ds.size
        nd = self.nd = 2 * M
        pair_index = -np.ones((max(S, 1), 4), dtype=int)
        pair_index[self.ds, self.di] = np.arange(M)
        # T[k, i, a, j]: ∂P_{k,i,a}/∂dp_j (cumulative: P⁺ = P + B₂ΔP at each step node).
        T = np.zeros((N, 4, 2, nd))
        Ts = np.zeros((S, 4, 2, nd))
        for m, (s, i) in enumerate(zip(self.ds, self.di)):
            T[self.step_nodes[s]:, i, 0, 2 * m] = 1.0
            T[self.step_nodes[s]:, i, 1, 2 * m + 1] = 1.0
            Ts[s:, i, 0, 2 * m] = 1.0
            Ts[s:, i, 1, 2 * m + 1] = 1.0
        self.T, self.Ts = T, Ts
        # Previous landing pair of the same foot within the horizon (−1: none), for guesses.
        self.prev_pair = np.array([pair_index[self.last_step[self.step_nodes[s] - 1, i], i]
                                   if self.last_step[self.step_nodes[s] - 1, i] >= 0 else -1
                                   for s, i in zip(self.ds, self.di)], dtype=int)

        # Leg reach (params.reach): a two-sided row per axis for every stance node of every
        # foot a landing of the horizon moved (feet still on their current footholds are not
        # bounded: only the CoM could satisfy those rows).
        self.reach = self.bilinear and params.reach is not None and M > 0
        if self.reach:
            moved = T[self.pk, self.pi].any(axis=(1, 2))                     # (K,)
            self.reach_pair = np.flatnonzero(moved)                             # (R,) into pairs
            rk, ri = self.pk[self.reach_pair], self.pi[self.reach_pair]
            self.reach_k, self.reach_i = rk, ri
            self.reach_landing = pair_index[last_step[rk, ri], ri]              # (R,) landing
            if np.any(rk < 1) or np.any(self.reach_landing < 0):
                raise RuntimeError("internal error: a landed foot at node 0 or without its landing")
        else:
            self.reach_pair = np.zeros(0, dtype=int)

        # Foothold regions: nr rows per landing, one slack per row (none without regions).
        self.nr = int(n_region_rows) if M else 0
        ns = self.ns = M * self.nr
        # The QP variable of a slack is t = s / σ, σ = 1 / w_region: its cost w_region·s = t
        # keeps q of order 1 (a 1e3 in q would shrink OSQP's cost scaling, and with it the
        # force QP's curvature, by 1e3).
        self.slack_scale = 1.0 / params.w_region if params.w_region > 0 else 1.0

        # Variable layout z = [X_1..X_N | f pairs | dp | region slacks].
        self.nX, self.nF = 12 * N, 3 * K
        self.f0, self.d0 = self.nX, self.nX + self.nF
        self.s0 = self.d0 + nd
        n = self.n = self.nX + self.nF + nd + ns

        # State-cost multiplicity per boundary state: running (k < N), step nodes, terminal.
        count = np.ones(N + 1)
        np.add.at(count, self.step_nodes, 1.0)
        self.state_count = count
        w_state = params.w_state_array

        # ---- constraint matrix A (dynamics, then friction rows) -------------------
        rows, cols, groups = [], [], []

        def add(r, c, group):
            r, c = np.broadcast_arrays(np.asarray(r), np.asarray(c))
            rows.append(r.ravel()); cols.append(c.ravel()); groups.append((group, r.size))

        kk = np.arange(N)
        d12 = np.arange(12)
        ix = lambda k: 12 * (k - 1)                                   # noqa: E731 column of X_k
        add(12 * kk[:, None] + d12, ix(kk + 1)[:, None] + d12, "minus_eye")
        k1 = kk[1:]
        add(12 * k1[:, None] + d12, ix(k1)[:, None] + d12, "eye")
        add(12 * k1[:, None] + np.arange(3), ix(k1)[:, None] + 6 + np.arange(3), "p_v")
        a3, b3 = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
        add(12 * k1[:, None, None] + 3 + a3, ix(k1)[:, None, None] + 9 + b3, "theta_omega")
        if self.bilinear:
            add(12 * k1[:, None, None] + 9 + a3, ix(k1)[:, None, None] + b3, "omega_p")
        fcol = self.f0 + 3 * np.arange(K)
        add(12 * self.pk[:, None] + 6 + np.arange(3), fcol[:, None] + np.arange(3), "v_f")
        add(12 * self.pk[:, None, None] + 9 + a3, fcol[:, None, None] + b3, "omega_f")
        if self.bilinear:
            # For each stance pair and each dp entry that moves that foot at that node.
            tp, tj = np.nonzero(T[self.pk, self.pi].any(axis=1))      # (pair, j)
            self.tri_pair, self.tri_j = tp, tj
            self.tri_axis = tj % 2
            add(12 * self.pk[tp][:, None] + 9 + np.arange(3), self.d0 + tj[:, None], "omega_dp")
        self.n_dyn = 12 * N
        m_rows = self.n_dyn
        C, b = params.friction_matrix()
        if params.friction == "constraint":
            cr, cc = np.nonzero(C)
            add(m_rows + 6 * np.arange(K)[:, None] + cr, fcol[:, None] + cc, "friction")
            m_rows += 6 * K
        self.friction_end = m_rows
        if self.reach:
            # Row 2r + a of reach pair r, axis a (yaw frame): c − r ≤ e ≤ c + r with
            # e = R_kᵀ(P_ki − p_k). Hard rows: dp is free, so only a CoM that no force can
            # slow to within a box over a stance makes them infeasible (an L1 slack instead
            # made ADMM need 10⁴–10⁵ iterations).
            R = self.reach_pair.size
            rr, rj = np.nonzero(T[self.reach_k, self.reach_i].any(axis=1))     # (entry: pair, dp j)
            self.reach_dp_pair, self.reach_dp_b = rr, rj % 2
            add(m_rows + 2 * rr[:, None] + np.arange(2), self.d0 + rj[:, None], "reach_dp")
            row = m_rows + 2 * np.arange(R)[:, None, None] + np.arange(2)[None, :, None]
            add(row, ix(self.reach_k)[:, None, None] + np.arange(2)[None, None, :], "reach_p")
            self.reach_rows = slice(m_rows, m_rows + 2 * R)
            m_rows += 2 * R
        self.n_fric = self.friction_end - self.n_dyn
        # Region rows (§11), after the friction rows: for landing m (foot i after step s) and
        # row j, a_j·(Ts[s, i]·dp) − s_mj ≤ b_j − a_j·feet[i]; then the rows s ≥ 0. p_i
        # depends on every dp of foot i up to step s (the entries of Ts[s, i]).
        self.r0 = m_rows
        if ns:
            reg_m, reg_a, reg_c = np.nonzero(Ts[self.ds, self.di])              # (landing, axis, dp)
            self.reg_m, self.reg_a = reg_m, reg_a
            add(m_rows + self.nr * reg_m[:, None] + np.arange(self.nr), self.d0 + reg_c[:, None], "region_dp")
            add(m_rows + np.arange(ns), self.s0 + np.arange(ns), "region_slack")
            add(m_rows + ns + np.arange(ns), self.s0 + np.arange(ns), "slack_bound")
            m_rows += 2 * ns
        self.m = m_rows
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        self.A, self.A_perm = _csc_from_coo(rows, cols, (self.m, n))
        offsets = np.cumsum([0] + [size for _, size in groups])
        self.A_slices = {g: slice(offsets[j], offsets[j + 1]) for j, (g, _) in enumerate(groups)}
        self.A_vals = np.zeros(rows.size)
        self.A_vals[self.A_slices["minus_eye"]] = -1.0
        self.A_vals[self.A_slices["eye"]] = 1.0
        self.A_vals[self.A_slices["p_v"]] = dt
        self.A_vals[self.A_slices["v_f"]] = dt / params.mass
        if "friction" in self.A_slices:
            self.A_vals[self.A_slices["friction"]] = np.tile(C[cr, cc], K)
        self.l = np.zeros(self.m)
        self.u = np.zeros(self.m)
        if params.friction == "constraint":
            self.l[self.n_dyn:self.friction_end] = -OSQP_INF
            self.u[self.n_dyn:self.friction_end] = np.tile(b, K)
        if self.reach:
            # Box per foot: x within ±rx of the standing foot, y from r_in inward (toward the
            # body's centre line, where a leg would cross under the trunk) to r_out outward.
            rx, r_out, r_in = params.reach
            centre = np.asarray(params.reach_center, dtype=float)                 # (4, 2)
            out = np.sign(centre[:, 1])
            box_c = centre + np.stack([np.zeros(4), out * 0.5 * (r_out - r_in)], axis=1)
            box_h = np.broadcast_to([rx, 0.5 * (r_out + r_in)], (4, 2))
            self.reach_center, self.reach_half = box_c[self.reach_i], box_h[self.reach_i]   # (R, 2)
        if ns:
            self.A_vals[self.A_slices["region_slack"]] = -self.slack_scale
            self.A_vals[self.A_slices["slack_bound"]] = 1.0
            self.l[self.r0:self.r0 + ns] = -OSQP_INF      # u: per cycle (the assigned regions)
            self.u[self.r0:self.r0 + ns] = OSQP_INF
            self.u[self.r0 + ns:] = OSQP_INF              # s ≥ 0

        # ---- Hessian P (upper triangle) ----------------------------------------
        prow, pcol, pgroups = [], [], []

        def addp(r, c, group):
            r, c = np.broadcast_arrays(np.asarray(r), np.asarray(c))
            prow.append(r.ravel()); pcol.append(c.ravel()); pgroups.append((group, r.size))

        addp(np.arange(self.nX), np.arange(self.nX), "state")
        self.penalty = params.friction == "penalty"
        if self.penalty:
            ua, ub = np.triu_indices(3)
            self.triu3 = (ua, ub)
            addp(fcol[:, None] + ua, fcol[:, None] + ub, "force")
        else:
            addp(fcol[:, None] + np.arange(3), fcol[:, None] + np.arange(3), "force")
        if nd:
            ua, ub = np.triu_indices(nd)
            self.triu_nd = (ua, ub)
            addp(self.d0 + ua, self.d0 + ub, "dp")
        prow, pcol = np.concatenate(prow), np.concatenate(pcol)
        self.P, self.P_perm = _csc_from_coo(prow, pcol, (n, n))
        poff = np.cumsum([0] + [size for _, size in pgroups])
        self.P_slices = {g: slice(poff[j], poff[j + 1]) for j, (g, _) in enumerate(pgroups)}
        self.P_vals = np.zeros(prow.size)
        self.P_vals[self.P_slices["state"]] = (count[1:, None] * w_state).ravel()
        if not self.penalty:
            self.P_vals[self.P_slices["force"]] = params.w_force

        # Constant parts of the dp Hessian: jump, shoulder (dynamic and step nodes), last.
        w_sh = np.asarray(params.w_shoulder)
        self.w_sh = w_sh
        if nd:
            Tp = T[self.pk, self.pi]                                  # (K, 2, nd)
            Tl = Ts[self.ds, self.di]                                 # (M, 2, nd) after-jump
            H = params.w_step * np.eye(nd)
            H += np.einsum("kaj,a,kal->jl", Tp, w_sh, Tp)
            H += np.einsum("kaj,a,kal->jl", Tl, w_sh, Tl)
            self.H_dp = H
            # Last-position term: first dynamic node after the first step node, feet L_1.
            if S:
                k_first = self.step_nodes[0]
                feet1 = np.flatnonzero(self.landing[0])
                Tf = T[k_first, feet1]                                # (|L1|, 2, nd)
                self.T_last, self.last_feet = Tf, feet1
                self.H_last = np.einsum("kaj,kal->jl", Tf, Tf)
            else:
                self.T_last, self.last_feet, self.H_last = np.zeros((0, 2, nd)), np.zeros(0, int), 0.0
            self.Tp, self.Tl = Tp, Tl
            # Flattened, weighted maps: the per-cycle gradient terms become matrix products.
            self.Tp_w = (Tp * w_sh[None, :, None]).reshape(-1, nd).T       # (nd, 2K)
            self.Tl_w = (Tl * w_sh[None, :, None]).reshape(-1, nd).T       # (nd, 2M)
            self.T_last_flat = self.T_last.reshape(-1, nd).T               # (nd, 2|L1|)
        self.T_flat = T.reshape(N * 8, nd)
        self.Ts_flat = Ts.reshape(S * 8, nd)
        # Cached per-pattern arrays of the per-cycle update.
        n_stance = np.maximum(self.contacts.sum(axis=1), 1)
        self.f_cold = np.zeros((K, 3))
        self.f_cold[:, 2] = params.mass * params.g / n_stance[self.pk]
        self.count_w = count[:, None] * w_state                           # (N+1, 12)
        fixed = np.where(last_step >= 0, last_step * 4 + np.arange(4), S * 4 + np.arange(4))
        self.fixed_index = fixed.ravel()                                  # into [footholds; feet]
        self.P_changes = self.penalty or nd > 0
        self.solver: osqp.OSQP | None = None
        self.scaling: tuple | None = None              # (D, E, c) of a region pattern (setup)
        self.guess_maps: dict = {}

    def fresh_copy(self) -> "_Pattern":
        """This pattern as built: the index structure shared, the arrays a solve writes
        copied, no workspace."""
        new = copy.copy(self)
        new.P, new.A = self.P.copy(), self.A.copy()
        new.P_vals, new.A_vals, new.l, new.u = self.P_vals.copy(), self.A_vals.copy(), self.l.copy(), self.u.copy()
        new.solver, new.scaling, new.guess_maps = None, None, {}
        return new

    # ------------------------------------------------------------------ helpers
    def feet_at_nodes(self, feet: np.ndarray, dp: np.ndarray) -> np.ndarray:
        """(N, 4, 2) foot positions at every dynamic node for a given dp."""
        if self.nd == 0:
            return np.broadcast_to(feet, (self.N, 4, 2)).copy()
        return feet + (self.T_flat @ dp).reshape(self.N, 4, 2)

    def footholds_after_steps(self, feet: np.ndarray, dp: np.ndarray) -> np.ndarray:
        if self.nd == 0:
            return np.broadcast_to(feet, (self.S, 4, 2)).copy()
        return feet + (self.Ts_flat @ dp).reshape(self.S, 4, 2)

    def setup(self, q: np.ndarray, l: np.ndarray, u: np.ndarray) -> None:
        p = self.params
        self.P.data = self.P_vals[self.P_perm]
        self.A.data = self.A_vals[self.A_perm]
        # The region slacks have no curvature: the polishing KKT system regularises them by
        # OSQP's delta only, and 3 refinement steps (the default) leave it inaccurate, so the
        # polish is rejected; 20 make it succeed (only patterns with regions, only if polishing).
        extra = dict(polish_refine_iter=20) if self.ns else {}
        P, A = self.P, self.A
        if self.ns:
            # Region patterns: equilibrated here (OSQP's Ruiz scaling, computed once from the
            # first values, then the region rows weighted by REGION_ROW_WEIGHT); OSQP runs
            # unscaled on the result, so its tolerances apply to the scaled residuals.
            D, E, c = _ruiz(P, A, q)
            E[self.r0:] *= REGION_ROW_WEIGHT                 # region rows and slack bounds
            self.scaling = (D, E, c)
            P_cols = np.repeat(np.arange(self.n), np.diff(P.indptr))
            A_cols = np.repeat(np.arange(self.n), np.diff(A.indptr))
            self.P_fac = c * D[P.indices] * D[P_cols]
            self.A_fac = E[A.indices] * D[A_cols]
            P = sp.csc_matrix((P.data * self.P_fac, P.indices, P.indptr), shape=P.shape)
            A = sp.csc_matrix((A.data * self.A_fac, A.indices, A.indptr), shape=A.shape)
            q, l, u = self._scale_vectors(q, l, u)
            extra["scaling"] = 0
        self.solver = _osqp_setup(P, q, A, l, u, verbose=False,
                                  eps_abs=p.eps_abs, eps_rel=p.eps_rel, polishing=p.polishing,
                                  max_iter=int(p.max_osqp_iter), warm_starting=True,
                                  check_termination=int(p.check_termination), rho=float(p.rho),
                                  # a fixed interval keeps the iterations (and results) deterministic;
                                  # OSQP's default adapts rho on a wall-clock criterion
                                  adaptive_rho_interval=25, **extra)

    def _scale_vectors(self, q, l, u):
        D, E, c = self.scaling
        inf_l, inf_u = l <= -OSQP_INF, u >= OSQP_INF          # infinite bounds stay infinite
        return c * D * q, np.where(inf_l, l, E * l), np.where(inf_u, u, E * u)

    # OSQP's Python interface (``osqp.OSQP``) around its compiled solver costs ≈ 60 µs a cycle:
    # ``update`` looks a constant up through importlib twice and keeps a copy of the problem
    # for derivatives; ``solve`` copies every field of the info into a namespace. The three
    # calls below go to the compiled solver (``osqp.OSQP._solver``, what the interface
    # itself calls) with the same arguments; tests/test_mpc.py checks that the two paths give
    # the same solutions and iterations, and the OSQP version is pinned (constraints.txt).
    # Bounds are already within ±OSQP_INF, which equals OSQP's infinity (1e30): the clip the
    # interface applies to l and u changes nothing here.

    def update(self, q, l, u, Ax, Px=None) -> None:
        """``solver.update(q=, l=, u=, Ax=[, Px=])`` with this pattern's scaling (none
        without regions)."""
        if self.scaling is not None:
            q, l, u = self._scale_vectors(q, l, u)
            Ax = Ax * self.A_fac
            Px = None if Px is None else Px * self.P_fac
        ext = self.solver._solver
        ext.update_data_vec(q=q, l=l, u=u)
        ext.update_data_mat(P_x=Px, P_i=None, A_x=Ax, A_i=None)

    def solve(self):
        """``(x, y, info)`` of one OSQP solve (``x``/``y`` scaled as OSQP sees the problem:
        :meth:`unscale` them; ``info`` OSQP's own info object)."""
        ext = self.solver._solver
        ext.solve()
        return ext.solution.x, ext.solution.y, ext.info

    def warm_start(self, x, y) -> None:
        if self.scaling is None:
            self.solver.warm_start(x=x, y=y)
        else:
            D, E, c = self.scaling
            self.solver.warm_start(x=x / D, y=c * y / E)

    def matrices(self, Px, Ax, q, l, u) -> tuple:
        """``(P, q, A, l, u)`` of this pattern's QP with the values ``Px``, ``Ax`` (CSC, in
        OSQP's order: ``P`` the upper triangle), unscaled: the form another solver takes."""
        P = sp.csc_matrix((Px, self.P.indices, self.P.indptr), shape=self.P.shape)
        A = sp.csc_matrix((Ax, self.A.indices, self.A.indptr), shape=self.A.shape)
        return P, q, A, l, u

    def unscale(self, x, y):
        """OSQP's solution in the QP's own units."""
        if self.scaling is None or x is None or y is None:
            return x, y
        D, E, c = self.scaling
        return D * x, E * y / c


class FootstepMPC:
    """Footstep-optimising MPC (``docs/formulation.md`` §10), or the plain force MPC with
    ``params.optimize_footsteps=False``.

    :param params: all weights, limits and solver tolerances (:class:`MPCParams`).
    """

    def __init__(self, params: MPCParams | None = None):
        self.params = params if params is not None else MPCParams()
        p = self.params
        if p.reach is not None and p.reach_center is None:
            raise ValueError("MPCParams.reach_center (4 x 2, m) is required with reach")
        self._inertia_inv = np.linalg.inv(p.inertia_matrix)
        self._C, self._b = p.friction_matrix()
        self._g_vec = np.array([0.0, 0.0, -p.g])
        self._patterns: dict[bytes, _Pattern] = {}
        self._prev: Plan | None = None
        self._prev_pat: _Pattern | None = None
        self._prev_z: np.ndarray | None = None
        # Regions of the previous call and its assignment per landing (for the freeze, §11).
        self._prev_regions: RegionSet | None = None
        self._prev_assign: np.ndarray | None = None
        self._last: tuple | None = None              # the last QP (see last_qp)
        self._prev_region_y: tuple | None = None     # (A_reg, b_reg, multipliers) of the last call
        self._region_cache: tuple | None = None      # (key, RegionSet) of the last regions
        self.stats = {"solves": 0, "failures": 0, "not_converged": 0, "rescued": 0}

    def reset(self) -> None:
        """Forget the previous plan (the next call starts cold); keep the workspaces."""
        self._prev = self._prev_pat = self._prev_z = None
        self._prev_regions = self._prev_assign = self._prev_region_y = None

    # ------------------------------------------------------------------ API
    def solve(self, x0, feet, gait, x_ref, shoulders, feet_last=None, footholds=None,
              max_iterations: int = 1, regions=None) -> Plan:
        """Solve the MPC problem from state ``x0``; see ``docs/formulation.md`` §10 for the arguments.

        Never raises for a failed QP: the shifted previous plan is returned with
        ``fallback=True`` and ``status="fallback: <osqp status>"``. The same happens when
        ``max_iterations > 1`` and the SQP does not converge (``params.sqp_fallback``);
        ``max_iterations=1`` (real-time iteration) is not a convergence test.

        :param regions: foothold regions (``docs/formulation.md`` §11): a list of ``(A, b)``
            pairs, convex polygons ``{p : A·p ≤ b}`` in world xy (``A`` (r >= 3, 2) outward
            normals, ``b`` (r,); :func:`mpc.regions.polygon_halfspaces` builds them from
            vertices). Each landing is constrained (with an L1 slack) to the region the
            greedy rule assigns it. ``None``: no terrain, the problem of §1–§10 exactly.
            Only with ``optimize_footsteps=True``.
        """
        t_start = time.perf_counter()
        params = self.params
        pat, prob, rset = self._check(x0, feet, gait, x_ref, shoulders, feet_last, footholds, max_iterations,
                                      regions)
        x0, feet, x_ref, shoulders, feet_last, footholds = prob
        N = pat.N
        R = yaw_rotation(x_ref[:N, 5])                                    # (N, 3, 3)
        Iw_inv = R @ self._inertia_inv @ np.swapaxes(R, 1, 2)             # I_w⁻¹ per node
        P_fixed = None if pat.bilinear else self._fixed_feet(pat, feet, footholds)

        # Linearisation point: the time-shifted previous solution (``docs/formulation.md`` §5, RTI). The plain
        # force MPC in constraint mode is linear, so it needs no guess unless ADMM starts
        # from it (a new workspace, or osqp_warm_start="shifted").
        fresh_pattern = pat.solver is None
        need_guess = pat.bilinear or pat.penalty or params.osqp_warm_start == "shifted" or fresh_pattern
        z, target = self._initial_guess(pat, x0, feet, x_ref, shoulders) if need_guess else (None, None)

        # Cost gradient terms that do not depend on the iterate.
        q = np.zeros(pat.n)
        q[:pat.nX] = -(pat.count_w[1:] * x_ref[1:]).ravel()
        freeze = feet_last is not None
        if pat.nd:
            res_dyn = feet[pat.pi] - shoulders[pat.pk, pat.pi]            # (K, 2) at dp = 0
            res_step = feet[pat.di] - shoulders[pat.step_nodes[pat.ds], pat.di]
            q_dp = pat.Tp_w @ res_dyn.ravel() + pat.Tl_w @ res_step.ravel()
            H_dp = pat.H_dp
            if freeze:
                res_last = feet[pat.last_feet] - feet_last[pat.last_feet]
                q_dp += params.w_last * (pat.T_last_flat @ res_last.ravel())
                H_dp = H_dp + params.w_last * pat.H_last
            q[pat.d0:pat.s0] = q_dp
            pat.P_vals[pat.P_slices["dp"]] = H_dp[pat.triu_nd]
        assign = A_reg = b_reg = None
        if pat.ns:
            boxes = self._reach_boxes(pat, z, x_ref) if pat.reach else None
            assign = self._assign_regions(pat, rset, target, freeze, boxes)
            A_reg, b_reg = rset.A_qp[assign], rset.b_qp[assign]              # (M, nr, 2), (M, nr)
            pat.A_vals[pat.A_slices["region_dp"]] = A_reg[pat.reg_m, :, pat.reg_a].ravel()
            u_reg = b_reg - np.einsum("mja,ma->mj", A_reg, feet[pat.di])
            pat.u[pat.r0:pat.r0 + pat.ns] = np.minimum(u_reg, OSQP_INF).ravel()
            q[pat.s0:] = params.w_region * pat.slack_scale
            # slacks of the guess (its landings are `target`): a consistent ADMM start
            z[pat.s0:] = np.maximum(np.einsum("mja,ma->mj", A_reg, target) - b_reg, 0.0).ravel() / pat.slack_scale

        solve_time = update_time = setup_time = 0.0
        status, iterations, osqp_iter, rescues = "unsolved", 0, 0, 0
        converged, ok, step = False, False, np.inf
        for iterations in range(1, max_iterations + 1):
            if pat.bilinear:
                dp_lin = z[pat.d0:pat.s0]
                P_lin = pat.feet_at_nodes(feet, dp_lin)                   # (N, 4, 2)
                p_lin = np.empty((N, 3))
                p_lin[0] = x0[:3]
                p_lin[1:] = z[:pat.nX - 12].reshape(N - 1, 12)[:, :3]
                f_lin = z[pat.f0:pat.d0].reshape(pat.K, 3)
            else:                                  # lever arms about x_ref, footholds fixed
                P_lin, p_lin, f_lin = P_fixed, x_ref[:N, :3], None
            f_iter = z[pat.f0:pat.d0].reshape(pat.K, 3) if pat.penalty else None
            lin = Linearisation(P_lin, p_lin, f_lin, f_iter, R, Iw_inv)
            q_it, l, u = self._update_values(pat, q, prob, lin)
            fresh = pat.solver is None
            if fresh:
                pat.setup(q_it, l, u)
                Px, Ax = pat.P.data, pat.A.data
            elif pat.P_changes:
                Px, Ax = pat.P_vals[pat.P_perm], pat.A_vals[pat.A_perm]
                pat.update(q=q_it, l=l, u=u, Px=Px, Ax=Ax)
            else:
                Px, Ax = pat.P.data, pat.A_vals[pat.A_perm]
                pat.update(q=q_it, l=l, u=u, Ax=Ax)
            # A new workspace starts from the guess: from zero, the ill-conditioned force QP
            # stops at the tolerance far from its optimum (6% of m·g off when standing).
            if iterations == 1 and (params.osqp_warm_start == "shifted" or fresh):
                y_guess = self._dual_guess(pat)
                if pat.ns:
                    y_guess[pat.r0:] = self._region_dual_guess(pat, A_reg, b_reg)
                pat.warm_start(x=z, y=y_guess)
            ok = False
            if rescues == 0:
                res_x, res_y, info = pat.solve()                 # the status is checked below
                res_x, res_y = pat.unscale(res_x, res_y)
                solve_time += info.solve_time + info.polish_time
                if fresh:
                    setup_time += info.setup_time
                else:
                    update_time += info.update_time
                osqp_iter += info.iter
                status = info.status
                x_new = res_x
                self._last = (pat, Px, Ax, q_it, l, u, x_new, res_y)
                ok = info.status_val in _SOLVED and x_new is not None and np.isfinite(x_new.sum())
            if not ok and pat.ns and params.qp_rescue == "clarabel":
                # A region QP that ADMM leaves unsolved: the same QP by interior point. The
                # call's later SQP iterations go to Clarabel directly (ADMM, even started at
                # the rescued solution, crawls again on the next linearisation); ADMM's
                # workspace is moved to the solution for the next call.
                rescued = solve_clarabel(*pat.matrices(Px, Ax, q_it, l, u))
                if rescued is not None:
                    x_new, res_y, seconds = rescued
                    solve_time += seconds
                    pat.warm_start(x=x_new, y=res_y)
                    if rescues == 0:
                        status = f"solved by clarabel (osqp: {status})"
                    self._last = (pat, Px, Ax, q_it, l, u, x_new, res_y)
                    self.stats["rescued"] += 1
                    rescues += 1
                    ok = True
            if not ok:
                break
            step = float(np.max(np.abs(x_new - z))) if z is not None else np.inf
            z, y = x_new, res_y
            if step <= params.sqp_tol:
                converged = True
                break
        self.stats["solves"] += 1
        sqp_failed = ok and max_iterations > 1 and not converged and params.sqp_fallback
        if sqp_failed:
            self.stats["not_converged"] += 1
            status = f"SQP not converged in {iterations} iterations (last step {step:.1e})"
        region_rows = (A_reg, b_reg) if pat.ns else None
        if not ok or sqp_failed:
            self.stats["failures"] += 1
            plan = self._fallback(pat, x0, feet, x_ref, status)
            self._prev_z = None                      # the next cycle linearises cold
        else:
            plan = self._extract(pat, z, prob, P_fixed, region_rows)
            plan.status = status
            if params.osqp_warm_start == "shifted":
                plan.duals = y.copy()
            if max_iterations > 1 and not converged:      # kept with sqp_fallback=False
                self.stats["not_converged"] += 1
            self._prev_z = z
        plan.iterations, plan.converged, plan.step_size = iterations, converged and ok, step
        plan.solve_time, plan.update_time, plan.setup_time = solve_time, update_time, setup_time
        plan.osqp_iterations, plan.rescued_qps = osqp_iter, rescues
        plan.region_assignment = -np.ones((pat.S, 4), dtype=int)
        if pat.ns:
            plan.region_assignment[pat.ds, pat.di] = rset.index[assign]
            plan.region_violation = self._region_violation(pat, plan.footholds, A_reg, b_reg)
        self._prev_regions, self._prev_assign = (rset, assign) if pat.ns else (None, None)
        self._prev_region_y = (A_reg, b_reg, y[pat.r0:]) if pat.ns and ok and not plan.fallback else None
        self._prev, self._prev_pat = plan, pat
        plan.wall_time = time.perf_counter() - t_start
        return plan

    # ------------------------------------------------------------------ internals
    def _check(self, x0, feet, gait, x_ref, shoulders, feet_last, footholds, max_iterations,
               regions=None) -> tuple[_Pattern, Problem, RegionSet | None]:
        """Validate the arguments of :meth:`solve` (ValueError naming the argument).

        :returns: the gait's pattern, the validated :class:`Problem` (its ``feet_last`` None
            where the gait has no landing to freeze) and the prepared regions (None without
            terrain).
        """
        gait = np.asarray(gait)
        if gait.ndim != 2 or gait.shape[1] != 5 or gait.dtype.kind not in "iu":
            raise ValueError(f"gait must be an int array (R, 5), got shape {gait.shape} dtype {gait.dtype}")
        gait = gait.astype(np.int64, copy=False)
        rset = None
        if regions is not None:
            if not self.params.optimize_footsteps:
                raise ValueError("regions needs optimize_footsteps=True (the force MPC's footholds "
                                 "are fixed inputs: place them on the terrain instead)")
            # The terrain usually hands the same stones for several cycles: the checks and
            # the geometry of an identical set (same rows, same offsets) are reused.
            stacked = stack_regions(regions)
            key = (stacked[0].tobytes(), stacked[1].tobytes(), stacked[2].tobytes())
            if self._region_cache is not None and self._region_cache[0] == key:
                rset = self._region_cache[1]
            else:
                rset = prepare_regions(regions, self.params.m_region, stacked)
                self._region_cache = (key, rset)
        # One pattern per gait matrix and number of region rows per landing; without regions
        # the key (and so the pattern) is the gait's alone, as before regions existed.
        key = gait.tobytes() if rset is None else (gait.tobytes(), rset.n_rows)
        pat = self._patterns.get(key)
        if pat is None:
            if np.any(gait[:, 0] < 1) or np.any((gait[:, 1:] != 0) & (gait[:, 1:] != 1)):
                raise ValueError("gait rows must be [n >= 1, c_FL, c_FR, c_HL, c_HR] with c in {0, 1}")
            pat = self._patterns[key] = _new_pattern(self.params, np.ascontiguousarray(gait),
                                                     0 if rset is None else rset.n_rows)
        N = pat.N

        def arr(name, value, shape):
            a = np.asarray(value, dtype=float)
            if a.shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
            return a

        x0 = arr("x0", x0, (12,))
        feet = arr("feet", feet, (4, 2))
        x_ref = arr("x_ref", x_ref, (N + 1, 12))
        shoulders = arr("shoulders", shoulders, (N + 1, 4, 2))
        named = [("x0", x0), ("feet", feet), ("x_ref", x_ref), ("shoulders", shoulders)]
        if feet_last is not None:
            feet_last = arr("feet_last", feet_last, (4, 2))
            named.append(("feet_last", feet_last))
        if not self.params.optimize_footsteps and pat.S:
            if footholds is None:
                raise ValueError(f"footholds is required with optimize_footsteps=False: "
                                 f"shape ({pat.S}, 4, 2) for this gait")
            footholds = arr("footholds", footholds, (pat.S, 4, 2))
            named.append(("footholds", footholds))
        elif footholds is not None:
            footholds = np.asarray(footholds, dtype=float)
        if not np.isfinite(sum(float(a.sum()) for _, a in named)):    # one test on the fast path
            bad = next(name for name, a in named if not np.all(np.isfinite(a)))
            raise ValueError(f"{bad} must be finite (no NaN or inf)")
        if int(max_iterations) < 1:
            raise ValueError(f"max_iterations must be >= 1, got {max_iterations}")
        if pat.S == 0 or pat.nd == 0:              # no step node: the freeze term has nothing to hold
            feet_last = None
        return pat, Problem(x0, feet, x_ref, shoulders, feet_last, footholds), rset

    @staticmethod
    def _fixed_feet(pat: _Pattern, feet, footholds) -> np.ndarray:
        """(N, 4, 2) foot positions per node from the fixed footholds (force MPC)."""
        table = feet if pat.S == 0 else np.concatenate([footholds.reshape(-1, 2), feet])
        if pat.S == 0:
            return np.broadcast_to(feet, (pat.N, 4, 2))
        return table[pat.fixed_index].reshape(pat.N, 4, 2)

    def _guess_map(self, prev: _Pattern, pat: _Pattern):
        """Index maps from the previous pattern's z to this pattern's (cached per pair).

        ``shift`` is 1 when this horizon is the previous one rolled by a node, 0 when it is
        the same, ``None`` when they do not match (cold guess)."""
        key = id(prev)
        cached = pat.guess_maps.get(key)
        if cached is not None and cached[0] is prev:
            return cached[1]
        shift = None
        if prev.N == pat.N:
            if np.array_equal(prev.contacts[1:], pat.contacts[:-1]):
                shift = 1
            elif np.array_equal(prev.contacts, pat.contacts):
                shift = 0
        maps = None
        if shift is not None:
            N = pat.N
            # States X_1..X_N ← X_{1+s}..X_N, X_N repeated.
            src_k = np.minimum(np.arange(1, N + 1) + shift, N)
            x_idx = (12 * (src_k - 1))[:, None] + np.arange(12)
            # Forces of pair (k, i) ← pair (min(k+s, N-1), i) when that foot was in stance there.
            prev_pair = -np.ones((N, 4), dtype=int)
            prev_pair[prev.pk, prev.pi] = np.arange(prev.K)
            f_src = prev_pair[np.minimum(pat.pk + shift, N - 1), pat.pi]
            # Landing of (step at node k, foot i) ← the previous landing at node k+s of foot i.
            prev_land = -np.ones((N + 1, 4), dtype=int)
            prev_land[prev.step_nodes[prev.ds], prev.di] = np.arange(prev.ds.size)
            land_src = prev_land[np.minimum(pat.step_nodes[pat.ds] + shift, N), pat.di]
            maps = (x_idx.ravel(), f_src, land_src, shift)
        pat.guess_maps[key] = (prev, maps)
        return maps

    def _initial_guess(self, pat: _Pattern, x0, feet, x_ref, shoulders) -> tuple[np.ndarray, np.ndarray]:
        """z of the shifted previous solution where it matches this horizon, else cold:
        x_ref states, m·g shared by the stance feet, landings under the shoulders (region
        slacks 0). Returns ``(z, target)``, ``target`` (M, 2) the guessed landings."""
        z = np.empty(pat.n)
        z[pat.s0:] = 0.0
        target = shoulders[pat.step_nodes[pat.ds], pat.di]                # (M, 2) landings
        prev, z_prev = self._prev_pat, self._prev_z
        maps = self._guess_map(prev, pat) if prev is not None and z_prev is not None else None
        if maps is None:
            z[:pat.nX] = x_ref[1:].ravel()
            z[pat.f0:pat.d0] = pat.f_cold.ravel()
        else:
            x_idx, f_src, land_src, _ = maps
            z[:pat.nX] = z_prev[x_idx]
            f_prev = z_prev[prev.f0:prev.d0].reshape(prev.K, 3)
            f = np.where((f_src >= 0)[:, None], f_prev[np.maximum(f_src, 0)], pat.f_cold)
            z[pat.f0:pat.d0] = f.ravel()
            if pat.nd and prev.nd:
                landed_prev = self._prev.footholds[prev.ds, prev.di]      # (M', 2)
                hit = land_src >= 0
                target[hit] = landed_prev[land_src[hit]]
        if pat.nd:
            before = np.where(pat.prev_pair[:, None] >= 0, target[np.maximum(pat.prev_pair, 0)],
                              feet[pat.di])
            z[pat.d0:pat.s0] = (target - before).ravel()
        return z, target

    def _dual_guess(self, pat: _Pattern) -> np.ndarray:
        """Multipliers of the shifted previous plan (``osqp_warm_start="shifted"``)."""
        y = np.zeros(pat.m)
        prev = self._prev_pat
        maps = self._guess_map(prev, pat) if prev is not None and self._prev.duals is not None else None
        if maps is not None:
            _, f_src, _, shift = maps
            y_prev = self._prev.duals
            N = pat.N
            rows = (12 * np.minimum(np.arange(N) + shift, N - 1))[:, None] + np.arange(12)
            y[:pat.n_dyn] = y_prev[rows.ravel()]
            if pat.n_fric and prev.n_fric:            # friction rows only (reach and region rows start at 0)
                y_f = y_prev[prev.n_dyn:prev.friction_end].reshape(prev.K, 6)
                y[pat.n_dyn:pat.friction_end] = np.where((f_src >= 0)[:, None], y_f[np.maximum(f_src, 0)], 0.0).ravel()
        return y

    @staticmethod
    def _reach_boxes(pat: _Pattern, z, x_ref) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where each landing's foot is within reach (§12) if the CoM follows the guess ``z``.

        Landing ``m``'s box is the intersection, over its stance nodes ``k``, of its reach
        box about the guessed ``X_k``, taken in the yaw frame of its first stance node.

        :return: ``(centre (M, 2) world, half (M, 2), yaw (M,))``; a landing whose boxes do
            not intersect gets the box between them with zero width along that axis.
        """
        M = pat.ds.size
        first = np.full(M, pat.N)
        np.minimum.at(first, pat.reach_landing, pat.reach_k)
        yaw = x_ref[first, 5]
        com = z[:pat.nX].reshape(pat.N, 12)[pat.reach_k - 1, :2]           # X_k of each reach pair
        centre = rotate_xy(-yaw[pat.reach_landing], com) + pat.reach_center  # (R, 2) yaw-frame boxes
        lo = np.full((M, 2), -np.inf)
        hi = np.full((M, 2), np.inf)
        np.maximum.at(lo, pat.reach_landing, centre - pat.reach_half)
        np.minimum.at(hi, pat.reach_landing, centre + pat.reach_half)
        mid, half = 0.5 * (lo + hi), np.maximum(0.5 * (hi - lo), 0.0)
        return rotate_xy(yaw, mid), half, yaw

    def _assign_regions(self, pat: _Pattern, rset: RegionSet, target: np.ndarray, freeze: bool,
                        boxes=None) -> np.ndarray:
        """Greedy region of every landing (``docs/formulation.md`` §11), (M,) into ``rset``.

        ``target`` holds the landings of the previous plan (shifted; its constrained
        footholds, see docs/formulation.md §11) or, without one, the shoulder reference. With
        the leg reach, ``boxes`` (:meth:`_reach_boxes`): only regions that meet a landing's
        box inset by :data:`REACH_ASSIGN_INSET` are candidates (all of them where none does),
        and the guess is first clipped into that inset box. With the freeze on, the landings
        of the first step node keep the region they had at the previous call when it is still
        in ``rset`` (matched by its rows, so the caller may pass a different list)."""
        allowed = None
        if boxes is not None:
            centre, half, yaw = boxes
            inset = np.maximum(half - REACH_ASSIGN_INSET, 0.0)
            allowed = rset.overlaps_boxes(centre, inset, yaw)
            target = centre + rotate_xy(yaw, np.clip(rotate_xy(-yaw, target - centre), -inset, inset))
        assign = rset.assign(target, allowed)
        prev = self._prev_pat
        if not (freeze and self._prev_assign is not None and prev is not None and self._prev_z is not None):
            return assign
        maps = self._guess_map(prev, pat)
        if maps is None:
            return assign
        first = np.flatnonzero(pat.ds == 0)
        src = maps[2][first]                                   # previous landing index, −1: none
        first, src = first[src >= 0], src[src >= 0]
        if first.size:
            old, j = self._prev_regions, self._prev_assign[src]
            if old is rset:                                     # the same (cached) set
                assign[first] = j
            else:
                same = rset.matches(old.A[j], old.b[j])         # (F, R)
                found = same.any(axis=1)
                assign[first[found]] = np.argmax(same[found], axis=1)
        return assign

    def _region_dual_guess(self, pat: _Pattern, A_reg, b_reg) -> np.ndarray:
        """Multipliers of the region rows and slack bounds (2·ns) for a warm start: those of
        the previous call for a landing that keeps the same region (the same touchdown
        through the shift maps, the same rows), else 0; the slack bounds' from stationarity
        in the slack, ``y_bound = σ·(λ − w_region)`` (σ: ``_Pattern.slack_scale``)."""
        lam = np.zeros((pat.ds.size, pat.nr))
        prev, old = self._prev_pat, self._prev_region_y
        maps = self._guess_map(prev, pat) if prev is not None and old is not None and self._prev_z is not None else None
        if maps is not None and prev.nr == pat.nr:
            A_old, b_old, y_old = old
            src = maps[2]
            hit = src >= 0
            s = np.maximum(src, 0)
            same = hit & np.all(np.abs(A_old[s] - A_reg) <= 1e-12, axis=(1, 2)) & np.all(
                (b_old[s] == b_reg) | (np.abs(b_old[s] - b_reg) <= 1e-12), axis=1)
            lam_old = y_old[:prev.ns].reshape(-1, prev.nr)
            lam[same] = lam_old[s[same]]
        lam = np.clip(lam, 0.0, self.params.w_region)
        return np.concatenate([lam.ravel(), pat.slack_scale * (lam.ravel() - self.params.w_region)])

    @staticmethod
    def _region_violation(pat: _Pattern, holds: np.ndarray, A_reg, b_reg) -> float:
        """Largest violation (m) of the assigned region rows by the landings of ``holds``."""
        viol = np.einsum("mja,ma->mj", A_reg, holds[pat.ds, pat.di]) - b_reg
        return max(float(viol.max()), 0.0)

    def last_qp(self) -> dict:
        """The QP that OSQP solved last, for checks with another solver (tests, debugging).

        :return: ``dict(P, q, A, l, u, x, y)``: ``P`` the upper triangle of the Hessian and
            ``A`` the constraint matrix (CSC), ``l ≤ A·z ≤ u`` (±1e30 for infinite), OSQP's
            primal ``x`` and dual ``y``; the layout is ``z = [X_1..X_N | f | dp | slacks]``
            (``_Pattern``: ``f0``, ``d0``, ``s0``).
        """
        if self._last is None:
            raise RuntimeError("no QP solved yet")
        pat, Px, Ax, q, l, u, x, y = self._last
        P, q, A, l, u = pat.matrices(Px, Ax, q.copy(), l.copy(), u.copy())
        return dict(P=P, q=q, A=A, l=l, u=u, x=None if x is None else x.copy(),
                    y=None if y is None else y.copy(), pattern=pat, scaling=pat.scaling)

    def _update_values(self, pat: _Pattern, q: np.ndarray, prob: Problem, lin: Linearisation):
        """Write the linearisation at ``lin`` (p̄, P̄, f̄) into A, P, q and l = u (vectorised).

        :param q: the cost gradient's constant part (not changed; a copy is returned when
            the friction penalty adds to it).
        :returns: ``(q_it, l, u)`` of this SQP iteration.
        """
        N, p, dt = pat.N, self.params, self.params.dt
        x0, feet = prob.x0, prob.feet
        P_lin, p_lin, f_lin, f_iter, R, Iw_inv = lin
        vals = pat.A_vals
        Rt = np.swapaxes(R, 1, 2)
        vals[pat.A_slices["theta_omega"]] = (dt * Rt[1:]).ravel()
        # Lever arm r̄ = [P̄; z] − p̄ per stance pair; ∂τ/∂f = skew(r̄).
        r_bar = np.empty((pat.K, 3))
        r_bar[:, :2] = P_lin[pat.pk, pat.pi]
        r_bar[:, 2] = p.foot_z
        r_bar -= p_lin[pat.pk]
        Iw_pair = Iw_inv[pat.pk]                                           # (K, 3, 3)
        vals[pat.A_slices["omega_f"]] = (dt * Iw_pair @ skew(r_bar)).ravel()
        c = np.zeros((N, 12))
        c[:, 6:9] = dt * self._g_vec
        if pat.bilinear:
            Q = dt * Iw_pair @ skew(f_lin)                                 # dt·I_w⁻¹·skew(f̄)
            Qp = (pat.node_of_pair @ Q.reshape(pat.K, 9)).reshape(N, 3, 3) # ω ← p per node
            vals[pat.A_slices["omega_p"]] = Qp[1:].ravel()
            vals[pat.A_slices["omega_dp"]] = -Q[pat.tri_pair, :, pat.tri_axis].ravel()
            # Constant of the linearised torque: −skew(f̄)([P0 − P̄; 0] + p̄) (``docs/formulation.md`` §5).
            P0 = np.zeros((pat.K, 3))
            P0[:, :2] = feet[pat.pi] - P_lin[pat.pk, pat.pi]
            P0 += p_lin[pat.pk]
            c[:, 9:12] -= pat.node_of_pair @ (Q @ P0[:, :, None])[:, :, 0]
            c[0, 9:12] += Qp[0] @ x0[:3]                                   # p_0 is fixed
        c[0, :3] += x0[:3] + dt * x0[6:9]
        c[0, 3:6] += x0[3:6] + dt * Rt[0] @ x0[9:12]
        c[0, 6:12] += x0[6:12]
        l = pat.l.copy()
        l[:pat.n_dyn] = -c.ravel()
        u = l                                      # dynamics rows are equalities
        if pat.m > pat.n_dyn:                      # friction rows: l = −inf, u = b
            u = pat.u.copy()
            u[:pat.n_dyn] = l[:pat.n_dyn]
        if pat.reach:
            self._reach_values(pat, feet, R, l, u)
        q_it = q
        if pat.penalty:
            C, b = self._C, self._b
            q_it = q.copy()
            active = (f_iter @ C.T - b) > 0                               # Gauss–Newton active set
            Hf = p.w_force * np.eye(3) + p.w_friction * np.einsum("kr,ra,rb->kab", active, C, C)
            pat.P_vals[pat.P_slices["force"]] = Hf[:, pat.triu3[0], pat.triu3[1]].ravel()
            q_it[pat.f0:pat.d0] = (-p.w_friction * (active * b) @ C).ravel()
        return q_it, l, u

    @staticmethod
    def _reach_values(pat: _Pattern, feet, R, l, u) -> None:
        """Reach rows of this cycle: yaw-frame coefficients and their bounds (in place)."""
        vals = pat.A_vals
        Rk = R[pat.reach_k, :2, :2]                                        # (R, 2, 2) yaw at node k
        # Row a of a pair: e_a = Σ_b Rk[b, a]·(P_b − p_b).
        vals[pat.A_slices["reach_dp"]] = Rk[pat.reach_dp_pair, pat.reach_dp_b, :].ravel()
        vals[pat.A_slices["reach_p"]] = -np.swapaxes(Rk, 1, 2).ravel()
        const = np.einsum("rba,rb->ra", Rk, feet[pat.reach_i])              # e at dp = 0, p = 0
        l[pat.reach_rows] = (pat.reach_center - pat.reach_half - const).ravel()
        u[pat.reach_rows] = (pat.reach_center + pat.reach_half - const).ravel()

    @staticmethod
    def reach_excess(pat: _Pattern, X, feet_nodes, x_ref) -> np.ndarray:
        """(M,) per landing, how far (m, max over its stance nodes and axes) the landed foot
        leaves its reach box (0 inside; empty without reach)."""
        if not pat.reach:
            return np.zeros(0)
        yaw = x_ref[pat.reach_k, 5]
        d = feet_nodes[pat.reach_k, pat.reach_i] - X[pat.reach_k, :2]       # (R, 2) world
        c, s = np.cos(yaw), np.sin(yaw)
        e = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1) - pat.reach_center
        viol = np.max(np.maximum(np.abs(e) - pat.reach_half, 0.0), axis=1)
        out = np.zeros(pat.ds.size)
        np.maximum.at(out, pat.reach_landing, viol)
        return out

    def _extract(self, pat: _Pattern, z, prob: Problem, P_fixed, region_rows=None) -> Plan:
        """The plan of the QP solution ``z`` (its cost with ``prob.feet_last``'s freeze term
        when that is given)."""
        N = pat.N
        x0, feet, x_ref, footholds = prob.x0, prob.feet, prob.x_ref, prob.footholds
        X = np.empty((N + 1, 12))
        X[0] = x0
        X[1:] = z[:pat.nX].reshape(N, 12)
        forces = np.zeros((N, 4, 3))
        forces[pat.pk, pat.pi] = z[pat.f0:pat.d0].reshape(pat.K, 3)
        dp = z[pat.d0:pat.s0]
        if pat.bilinear:
            feet_nodes = pat.feet_at_nodes(feet, dp)
            holds = pat.footholds_after_steps(feet, dp)
        else:
            feet_nodes = P_fixed
            holds = footholds if footholds is not None else np.zeros((0, 4, 2))
        cost, terms = self.cost(pat, Trajectory(X, forces, feet_nodes, holds, dp), prob, region_rows)
        reach = float(self.reach_excess(pat, X, feet_nodes, x_ref).max(initial=0.0))
        return Plan(states=X, forces=forces, footholds=holds, feet_per_node=feet_nodes,
                    step_nodes=pat.step_nodes, landing=pat.landing, contacts=pat.contacts,
                    cost=cost, cost_terms=terms, status="", iterations=0, converged=False,
                    solve_time=0.0, update_time=0.0, setup_time=0.0, wall_time=0.0,
                    reach_violation=reach)

    def cost(self, pat: _Pattern, traj: Trajectory, prob: Problem, region_rows=None) -> tuple[float, dict]:
        """The cost of ``docs/formulation.md`` §4 of a trajectory, split by term (node 0's constant terms
        included, so the total compares with an independent solver's).

        :param pat: the gait's pattern.
        :param traj: the trajectory.
        :param prob: the problem (its ``x_ref``, ``shoulders`` and ``feet_last``: the
            last-position term only when given).
        :param region_rows: ``(A_reg (M, nr, 2), b_reg (M, nr))`` the rows of each landing's
            assigned region (§11): adds the term ``"region"``, ``w_region·Σ max(0, a·p − b)``
            (the optimal slacks); ``None``: no region term (no key either)."""
        p = self.params
        X, forces, feet_nodes, holds, dp = traj
        x_ref, shoulders, feet_last = prob.x_ref, prob.shoulders, prob.feet_last
        err = X - x_ref
        terms = {"state": 0.5 * float(np.vdot(pat.count_w, err * err))}
        f = forces[pat.pk, pat.pi]
        terms["force"] = 0.5 * p.w_force * float(np.vdot(f, f))
        terms["friction"] = 0.0
        if pat.penalty:
            viol = np.maximum(0.0, f @ self._C.T - self._b)
            terms["friction"] = 0.5 * p.w_friction * float(np.vdot(viol, viol))
        terms["shoulder"] = terms["step"] = terms["last"] = 0.0
        if pat.bilinear:
            w_sh = pat.w_sh
            r_dyn = feet_nodes[pat.pk, pat.pi] - shoulders[pat.pk, pat.pi]
            sh = float(np.vdot(r_dyn * r_dyn, np.broadcast_to(w_sh, r_dyn.shape)))
            if pat.S:
                r_step = holds[pat.ds, pat.di] - shoulders[pat.step_nodes[pat.ds], pat.di]
                sh += float(np.vdot(r_step * r_step, np.broadcast_to(w_sh, r_step.shape)))
            terms["shoulder"] = 0.5 * sh
            terms["step"] = 0.5 * p.w_step * float(np.vdot(dp, dp))
            if feet_last is not None and pat.S:
                k1 = pat.step_nodes[0]
                r_last = feet_nodes[k1, pat.last_feet] - feet_last[pat.last_feet]
                terms["last"] = 0.5 * p.w_last * float(np.sum(r_last ** 2))
        if region_rows is not None:
            A_reg, b_reg = region_rows
            viol = np.einsum("mja,ma->mj", A_reg, holds[pat.ds, pat.di]) - b_reg
            terms["region"] = p.w_region * float(np.maximum(viol, 0.0).sum())
        return sum(terms.values()), terms

    def _fallback(self, pat: _Pattern, x0, feet, x_ref, status: str) -> Plan:
        """The previous plan shifted by one node (or a standing guess when there is none)."""
        prev = self._prev
        N = pat.N
        if prev is not None and prev.states.shape[0] == N + 1:
            X = np.vstack([prev.states[1:], prev.states[-1:]])
            forces = np.concatenate([prev.forces[1:], prev.forces[-1:]])
            forces = forces * pat.contacts[..., None]
            label = "fallback"
            feet_nodes = np.concatenate([prev.feet_per_node[1:], prev.feet_per_node[-1:]])
        else:
            X = x_ref.copy()
            forces = np.zeros((N, 4, 3))
            forces[pat.pk, pat.pi] = pat.f_cold
            feet_nodes = np.broadcast_to(feet, (N, 4, 2)).copy()
            label = "cold fallback"
        X[0] = x0
        holds = feet_nodes[np.minimum(pat.step_nodes, N - 1)] if pat.S else np.zeros((0, 4, 2))
        return Plan(states=X, forces=forces, footholds=holds, feet_per_node=feet_nodes,
                    step_nodes=pat.step_nodes, landing=pat.landing, contacts=pat.contacts,
                    cost=float("nan"), cost_terms={}, status=f"{label}: {status}", iterations=0,
                    converged=False, solve_time=0.0, update_time=0.0, setup_time=0.0,
                    wall_time=0.0, fallback=True)
