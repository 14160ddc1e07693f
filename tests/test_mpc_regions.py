"""Foothold regions of the footstep MPC (``docs/formulation.md`` §11).

Fast, no simulation: the QP with region rows satisfies its KKT conditions and agrees with
a second QP solver (Clarabel, the MPC's rescue solver); a landing in a gap moves onto its stone; one
region covering the plane changes nothing; the freeze keeps a landing's region; bad input
raises; an unreachable region is absorbed by the slack and reported; without regions the
problem (pattern, cost, plan) is exactly the one before regions existed.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from mpc.footstep_mpc import FootstepMPC, _Pattern
from mpc.gait import make_gait, roll_gait
from mpc.params import MPCParams
from mpc.references import build_reference
from mpc.regions import point_polygon_distance, polygon_halfspaces, prepare_regions
from mpc.rescue import solve_clarabel
from tests.problems import random_problem as shared_random_problem

TROT = make_gait("trot")
#: Tight OSQP (polished) for the checks against exact optima.
TIGHT = dict(eps_abs=1e-9, eps_rel=1e-9, polishing=True, max_osqp_iter=200_000)
#: Recorded plans of the code before regions (see :func:`test_no_regions_same_plan_as_before`).
REFERENCE = Path(__file__).with_name("data") / "mpc_no_regions_reference.npz"


def random_problem(seed: int, freeze: bool | None = None):
    """A random trot problem (:func:`tests.problems.random_problem`) of phase ``seed % 16``,
    with ``feet_last`` on odd seeds (or as ``freeze`` says)."""
    return shared_random_problem(5000 + seed, seed % 16, bool(seed % 2) if freeze is None else freeze)


def square(center, half: float):
    """(A, b) of the axis-aligned square of half-width ``half`` around ``center``."""
    c = np.asarray(center, dtype=float)
    return polygon_halfspaces(c + half * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]))


def stone_grid(center, size: float = 0.12, gap: float = 0.06, n: int = 4, offset=(0.0, 0.0)):
    """Square stones of side ``size`` with ``gap`` between them, (2n+1)² around ``center``."""
    pitch = size + gap
    c0 = np.round(np.asarray(center, dtype=float) / pitch) * pitch + np.asarray(offset)
    i, j = np.meshgrid(np.arange(-n, n + 1), np.arange(-n, n + 1), indexing="ij")
    centers = c0 + pitch * np.stack([i.ravel(), j.ravel()], axis=1)
    return [square(c, size / 2) for c in centers]


def solve(mpc, prob, **kw):
    return mpc.solve(prob["x0"], prob["feet"], prob["gait"], prob["x_ref"], prob["shoulders"],
                     feet_last=prob["feet_last"], **kw)


def landings(plan):
    """(M, 2) landing footholds and (M,) assigned regions, step-node order."""
    s, i = np.nonzero(plan.landing)
    return plan.footholds[s, i], plan.region_assignment[s, i]


def shrunk(region, margin):
    A, b = region
    n = np.linalg.norm(A, axis=1)
    return A / n[:, None], b / n - margin


# ---------------------------------------------------------------------------------------
# geometry helpers (mpc.regions)
# ---------------------------------------------------------------------------------------
def test_polygon_halfspaces_either_orientation():
    v = np.array([[0.0, 0.0], [0.3, 0.0], [0.4, 0.2], [0.1, 0.25]])
    for verts in (v, v[::-1]):
        A, b = polygon_halfspaces(verts)
        np.testing.assert_allclose(np.linalg.norm(A, axis=1), 1.0)
        # every vertex on two edges, the centroid strictly inside
        slack = verts @ A.T - b
        assert np.all(slack <= 1e-12) and np.all(np.sum(np.abs(slack) < 1e-12, axis=1) == 2)
        assert np.all(A @ verts.mean(axis=0) - b < 0)


def test_polygon_halfspaces_any_order_and_points_on_edges():
    """The hull of the corners: given counter-clockwise, row k is the edge from corner k to
    k + 1; their order does not change the set of rows; a point on an edge adds no row."""
    v = np.array([[0.0, 0.0], [0.3, -0.05], [0.45, 0.2], [0.2, 0.35], [-0.05, 0.2]])
    A, b = polygon_halfspaces(v)
    assert A.shape == (5, 2)
    for k in range(5):
        edge = v[(k + 1) % 5] - v[k]
        normal = np.array([edge[1], -edge[0]]) / np.linalg.norm(edge)     # right of a CCW edge: outward
        np.testing.assert_allclose(A[k], normal, atol=1e-14)
        np.testing.assert_allclose(b[k], normal @ v[k], atol=1e-14)

    def rows(Ab):
        table = np.column_stack(Ab)
        return table[np.lexsort(table.T[::-1])]

    rng = np.random.default_rng(2)
    for verts in [v[::-1]] + [v[rng.permutation(5)] for _ in range(3)]:
        np.testing.assert_allclose(rows(polygon_halfspaces(verts)), rows((A, b)), atol=1e-14)
    A_cw, _ = polygon_halfspaces(v[::-1])      # clockwise: still counter-clockwise rows
    nxt = np.roll(A_cw, -1, axis=0)
    assert np.all(A_cw[:, 0] * nxt[:, 1] - A_cw[:, 1] * nxt[:, 0] > 0)
    with_midpoint = np.insert(v, 1, 0.5 * (v[0] + v[1]), axis=0)
    np.testing.assert_allclose(np.column_stack(polygon_halfspaces(with_midpoint)), np.column_stack((A, b)),
                               atol=1e-14)


def test_point_polygon_distance_matches_dense_boundary():
    """Against the distance to a densely sampled boundary (inside: 0)."""
    rng = np.random.default_rng(0)
    verts = np.array([[0.0, 0.0], [0.3, -0.05], [0.45, 0.2], [0.2, 0.35], [-0.05, 0.2]])
    A, b = polygon_halfspaces(verts)
    t = np.linspace(0.0, 1.0, 4001)[:, None, None]
    boundary = (verts + t * (np.roll(verts, -1, axis=0) - verts)).reshape(-1, 2)
    pts = rng.uniform(-0.5, 0.9, (400, 2))
    d = point_polygon_distance(pts, A, b)
    inside = np.all(pts @ A.T - b <= 0, axis=1)
    brute = np.linalg.norm(pts[:, None] - boundary[None], axis=-1).min(axis=1)
    assert np.all(d[inside] == 0.0) and inside.any() and (~inside).any()
    np.testing.assert_allclose(d[~inside], brute[~inside], atol=2e-4)   # sampling step 1e-4
    # stacked polygons, unnormalised rows, a single point
    D = point_polygon_distance(pts, np.stack([A, 3 * A]), np.stack([b, 3 * b + 0.3]))
    np.testing.assert_allclose(D[:, 0], d)
    assert point_polygon_distance(np.array([0.6, 0.2]), A, b) == pytest.approx(
        np.linalg.norm(np.array([0.6, 0.2]) - boundary, axis=1).min(), abs=2e-4)


def test_greedy_assignment_contains_else_nearest():
    """RegionSet.assign: the region containing the point (the deepest of overlapping ones),
    else the nearest by Euclidean distance, on overlapping grids of different stones."""
    rng = np.random.default_rng(1)
    regions = stone_grid((0.1, 0.2), n=3) + stone_grid((0.05, 0.1), size=0.3, gap=0.1, n=2)
    rs = prepare_regions(regions, 0.02)
    pts = rng.uniform(-0.8, 0.8, (2000, 2))
    got = rs.assign(pts)
    A, b = rs.A, rs.b
    dist = np.stack([point_polygon_distance(pts, A[k], b[k]) for k in range(len(b))], axis=1)
    depth = -np.max(np.einsum("na,Rja->nRj", pts, A) - b[None], axis=-1)
    inside = dist.min(axis=1) == 0
    assert inside.any() and (~inside).any()
    np.testing.assert_array_equal(got[inside], np.argmax(depth[inside], axis=1))
    np.testing.assert_array_equal(got[~inside], np.argmin(dist[~inside], axis=1))


# ---------------------------------------------------------------------------------------
# the QP with region rows: KKT conditions and a second solver
# ---------------------------------------------------------------------------------------
def kkt_residuals(qp) -> dict:
    """OSQP's termination residuals of ``(x, y)``, in the metric its tolerances apply to, the
    scales they are tested against (``eps_abs + eps_rel·scale``), and complementarity.

    Region patterns are equilibrated by the planner (``qp["scaling"] = (D, E, c)``, OSQP run
    with ``scaling=0``): OSQP's problem is ``c·D·P·D, c·D·q, E·A·D, E·l, E·u`` in ``x̃ = x/D``,
    ``ỹ = c·y/E``, so its residuals are ``E·(A·x − z)`` and ``c·D·(P·x + q + Aᵀ·y)``.
    """
    P, q, A, l, u, x, y = (qp[k] for k in "P q A l u x y".split())
    n, m = x.size, y.size
    D, E, c = qp["scaling"] if qp["scaling"] is not None else (np.ones(n), np.ones(m), 1.0)
    Pfull = P + sp.triu(P, 1).T
    Ax = A @ x
    z = np.clip(Ax, l, u)
    prim = np.max(np.abs(E * (Ax - z)))
    Px, Aty = Pfull @ x, A.T @ y
    dual = np.max(np.abs(c * D * (Px + q + Aty)))
    big = 1e20
    # y > 0 only on rows at their (finite) upper bound, y < 0 only at their lower one:
    # |ỹ_i|·(scaled gap), relative to max(1, ‖ỹ‖∞) (ADMM's ỹ is complementary to z̃ ≈ Ã·x̃)
    ys = c * y / E
    y_scale = max(1.0, np.max(np.abs(ys)))
    comp_u = np.max(np.where((y > 0) & (u < big), ys * E * np.abs(u - Ax), 0.0)) / y_scale
    comp_l = np.max(np.where((y < 0) & (l > -big), -ys * E * np.abs(Ax - l), 0.0)) / y_scale
    # no multiplier pushes on an infinite bound
    sign = max(np.max(np.where(u >= big, ys, 0.0)), np.max(np.where(l <= -big, -ys, 0.0)))
    return dict(prim=prim, dual=dual, comp=max(comp_u, comp_l), sign=sign,
                prim_scale=max(np.max(np.abs(E * Ax)), np.max(np.abs(E * z))),
                dual_scale=max(np.max(np.abs(c * D * Px)), np.max(np.abs(c * D * Aty)), np.max(np.abs(c * D * q))))


SEEDS = range(6)


@pytest.mark.parametrize("friction", ["penalty", "constraint"])
@pytest.mark.parametrize("seed", SEEDS)
def test_kkt_conditions_hold(seed, friction):
    eps = 1e-7
    params = MPCParams(friction=friction, eps_abs=eps, eps_rel=eps, max_osqp_iter=100_000)
    prob = random_problem(seed)
    regions = stone_grid(prob["x0"][:2], offset=np.random.default_rng(seed).uniform(0, 0.18, 2))
    mpc = FootstepMPC(params)
    for _ in range(2):                       # a fresh workspace, then the update path
        plan = solve(mpc, prob, regions=regions)
        assert not plan.fallback, plan.status
        qp = mpc.last_qp()
        r = kkt_residuals(qp)
        assert r["prim"] <= eps + eps * r["prim_scale"], r
        assert r["dual"] <= eps + eps * r["dual_scale"], r
        assert r["comp"] <= 10 * (eps + eps * r["prim_scale"]), r
        assert r["sign"] <= 10 * (eps + eps * r["dual_scale"]), r
        # the slack part: s = σ·t = max(0, a·p − b) at the optimum, multipliers in [0, w_region]
        pat = qp["pattern"]
        s = pat.slack_scale * qp["x"][pat.s0:]
        rows = slice(pat.r0, pat.r0 + pat.ns)
        a_dp = (qp["A"] @ qp["x"])[rows] + s                      # a·(Ts·dp) of each row
        viol = a_dp - np.minimum(qp["u"][rows], 1e20)
        np.testing.assert_allclose(s, np.maximum(viol, 0.0), atol=1e-6)
        lam = qp["y"][rows]
        assert np.all(lam >= -1e-6) and np.all(lam <= params.w_region * (1 + 1e-6))
        assert plan.region_violation == pytest.approx(max(float(s.max()), 0.0), abs=1e-6)


def clarabel_solve(qp):
    """The same QP with Clarabel (interior point, the MPC's rescue solver) at tight tolerances."""
    out = solve_clarabel(qp["P"], qp["q"], qp["A"], qp["l"], qp["u"], max_iter=500, tol=1e-10)
    assert out is not None, "Clarabel did not solve the QP"
    return out[0]


def qp_objective(qp, x):
    P = qp["P"]
    return float(0.5 * x @ ((P + sp.triu(P, 1).T) @ x) + qp["q"] @ x)


@pytest.mark.parametrize("friction", ["penalty", "constraint"])
@pytest.mark.parametrize("seed", SEEDS)
def test_second_solver_agrees(seed, friction):
    """Clarabel on the assembled QP: objective to 1e-5 (relative), footholds to 0.1 mm."""
    params = MPCParams(friction=friction, **TIGHT)
    prob = random_problem(seed)
    # stones shifted so that several landings start in a gap: active rows and slacks
    regions = stone_grid(prob["x0"][:2], offset=np.random.default_rng(10 + seed).uniform(0, 0.18, 2))
    mpc = FootstepMPC(params)
    plan = solve(mpc, prob, regions=regions)
    assert not plan.fallback, plan.status
    qp = mpc.last_qp()
    x_cl = clarabel_solve(qp)
    f_osqp, f_cl = qp_objective(qp, qp["x"]), qp_objective(qp, x_cl)
    assert abs(f_osqp - f_cl) <= 1e-5 * abs(f_cl)
    pat = qp["pattern"]
    holds_cl = pat.footholds_after_steps(prob["feet"], x_cl[pat.d0:pat.s0])
    assert np.max(np.abs(holds_cl - plan.footholds)) <= 1e-4


# ---------------------------------------------------------------------------------------
# behaviour
# ---------------------------------------------------------------------------------------
def test_landing_in_a_gap_moves_onto_its_stone():
    """Stones placed so that every unconstrained landing lies in the middle of a gap: with
    the regions every landing stands inside its (shrunk) stone."""
    params = MPCParams(**TIGHT)
    prob = random_problem(3, freeze=False)
    free = solve(FootstepMPC(params), prob, max_iterations=5)
    pts, _ = landings(free)
    size, gap = 0.12, 0.06
    # one stone on each side (in x) of every landing, the landing centred in the gap
    regions = []
    for p in pts:
        regions += [square(p + [-(gap + size) / 2, 0.0], size / 2), square(p + [(gap + size) / 2, 0.0], size / 2)]
    plan = solve(FootstepMPC(params), prob, max_iterations=5, regions=regions)
    assert not plan.fallback, plan.status
    held, assigned = landings(plan)
    assert np.all(assigned >= 0)
    assert plan.region_violation < 1e-4
    for p, r, p_free in zip(held, assigned, pts):
        A, b = shrunk(regions[r], params.m_region)
        assert np.all(A @ p - b <= 1e-4)
        assert np.linalg.norm(p - p_free) >= gap / 2 + params.m_region - 1e-4   # it had to move


@pytest.mark.parametrize("max_iterations", [1, 4])
@pytest.mark.parametrize("seed", range(4))
def test_region_covering_the_plane_changes_nothing(seed, max_iterations):
    """One huge square: its rows are inactive and the slacks 0 at the optimum, so the QP's
    optimum is the unconstrained one, and so is every SQP iterate (same linearisation
    points). ADMM alone would agree only to its tolerance along the QP's flat directions
    (forces: ~1e-4 N at eps 1e-9 here, footholds ~1e-6 m), but both solves are polished:
    the same active set solved exactly, measured agreement ~1e-13 m (footholds), ~1e-10 N
    (forces). The bounds leave room for a polish that a different platform rejects."""
    params = MPCParams(**TIGHT)
    prob = random_problem(seed)
    free = solve(FootstepMPC(params), prob, max_iterations=max_iterations)
    plan = solve(FootstepMPC(params), prob, max_iterations=max_iterations,
                 regions=[square(prob["x0"][:2], 1e3)])
    assert not plan.fallback and not free.fallback
    np.testing.assert_allclose(plan.footholds, free.footholds, rtol=0, atol=1e-6)
    np.testing.assert_allclose(plan.forces, free.forces, rtol=0, atol=1e-4)
    assert plan.cost == pytest.approx(free.cost, rel=1e-9)
    assert plan.cost_terms["region"] == 0.0 and plan.region_violation == 0.0
    _, assigned = landings(plan)
    assert np.all(assigned == 0)
    assert np.all(plan.region_assignment[~plan.landing] == -1)


def _freeze_case():
    """Gait phase with its first touchdown 3 nodes ahead; the problem of the next cycle."""
    gait = TROT
    for _ in range(5):
        gait = roll_gait(gait)                       # first step node at node 3
    x_ref, shoulders = build_reference(np.array([0.0, 0.0, 0.216]), 0.0, (0.3, 0.0, 0.0))
    x0 = x_ref[0].copy()
    prob = dict(x0=x0, feet=shoulders[0].copy(), gait=gait, x_ref=x_ref, shoulders=shoulders, feet_last=None)
    nxt = dict(prob, gait=roll_gait(gait))
    return prob, nxt


@pytest.mark.parametrize("freeze", [True, False])
def test_freeze_keeps_the_region(freeze):
    """The first landing of the next cycle is frozen (``feet_last`` given): it keeps the
    region of the previous call although its guess now lies nearer another region (a new
    stone under it, listed first). Without the freeze it is re-assigned to that stone."""
    params = MPCParams(w_region=1e-3)            # weak: the landing stays off its far stone
    prob, nxt = _freeze_case()
    mpc = FootstepMPC(params)
    free = solve(FootstepMPC(params), prob)
    s0, i0 = 0, np.flatnonzero(free.landing[0])
    far = [square(free.footholds[0, i] + [0.25, 0.0], 0.06) for i in i0]
    first = solve(mpc, prob, regions=far)
    assert np.all(first.region_assignment[s0, i0] == np.arange(len(i0)))
    held = first.footholds[s0, i0]
    for k, p in enumerate(held):
        assert point_polygon_distance(p, *shrunk(far[k], params.m_region)) > 0.1   # guess far from it
    near = [square(p, 0.06) for p in held]         # stones right under the guesses
    regions = near + far                            # the old ones now at indices len(i0)...
    nxt = dict(nxt, feet_last=first.footholds[0] if freeze else None)
    plan = solve(mpc, nxt, regions=regions)
    assert not plan.fallback, plan.status
    s, i = 0, np.flatnonzero(plan.landing[0])
    np.testing.assert_array_equal(i, i0)          # the same touchdown, one node closer
    expected = len(i0) + np.arange(len(i0)) if freeze else np.arange(len(i0))
    np.testing.assert_array_equal(plan.region_assignment[s, i], expected)
    # the later landings are re-assigned greedily in both cases
    later = plan.region_assignment[1:][plan.landing[1:]]
    assert np.all(later >= 0)
    # the next cycle with the same list (its checks and geometry reused): still kept
    cached = mpc._region_cache[1]
    third = solve(mpc, dict(nxt, gait=roll_gait(nxt["gait"])), regions=regions)
    assert mpc._region_cache[1] is cached
    np.testing.assert_array_equal(third.region_assignment[0, i0], expected)


@pytest.mark.parametrize("w_region,distance", [(1.0, 3.0), (1.0, 0.5), (10.0, 3.0)])
def test_unreachable_region_is_absorbed_by_the_slack(w_region, distance):
    """A single stone out of reach. The planar model has no leg-length limit (``dp`` is
    free), so "unreachable" means: reaching it costs more than ``w_region`` per metre of
    slack (with the default 1e3 only a stone several metres away is). OSQP still solves,
    the slack takes the rest, the plan reports it and is flagged."""
    prob = random_problem(2, freeze=False)
    mpc = FootstepMPC(MPCParams(w_region=w_region))
    far = square(prob["x0"][:2] + [distance, 0.0], 0.06)
    for _ in range(3):                           # fresh workspace, then warm
        plan = solve(mpc, prob, regions=[far])
        assert not plan.fallback and plan.status == "solved", plan.status
        assert plan.region_violation > 0.3 * distance and plan.region_flagged
        assert plan.cost_terms["region"] >= w_region * plan.region_violation
        _, assigned = landings(plan)
        assert np.all(assigned == 0)


def test_far_region_is_never_infeasible():
    """The same stone 2 m away at the default weight is reached (not flagged); 100 m away
    (an absurd target: the foot would move 100 m) the QP stays feasible thanks to the
    slack: OSQP never reports infeasibility, though ADMM may run out of iterations (the
    plan is then the fallback, see docs/formulation.md §11)."""
    prob = random_problem(2, freeze=False)
    plan = solve(FootstepMPC(MPCParams()), prob, regions=[square(prob["x0"][:2] + [2.0, 0.0], 0.06)])
    assert plan.status == "solved" and not plan.region_flagged and plan.region_violation < 1e-3
    mpc = FootstepMPC(MPCParams())
    for _ in range(2):
        plan = solve(mpc, prob, regions=[square(prob["x0"][:2] + [100.0, 0.0], 0.06)])
        assert "infeasible" not in plan.status, plan.status
        assert plan.region_violation > 1.0 and plan.region_flagged


def test_small_regions_are_ignored_and_indices_kept():
    """A stone smaller than the margin is not walkable: never assigned; the indices of the
    others are those of the caller's list."""
    prob = random_problem(4, freeze=False)
    c = prob["shoulders"][8].mean(axis=0)
    tiny = square(c, 0.015)                         # 3 cm < 2·m_region
    regions = [tiny, square(c, 0.5), tiny]
    plan = solve(FootstepMPC(MPCParams()), prob, regions=regions)
    _, assigned = landings(plan)
    assert np.all(assigned == 1)
    rs = prepare_regions(regions, 0.02)
    np.testing.assert_array_equal(rs.index, [1])
    with pytest.raises(ValueError, match="regions"):
        solve(FootstepMPC(MPCParams()), prob, regions=[tiny, tiny])


def test_mixed_polygon_sizes_padded():
    """Regions with different numbers of edges share one pattern (rows padded)."""
    prob = random_problem(6, freeze=False)
    c = prob["x0"][:2]
    hexagon = polygon_halfspaces(c + 0.4 * np.stack([np.cos(np.arange(6) * np.pi / 3),
                                                     np.sin(np.arange(6) * np.pi / 3)], axis=1))
    tri = polygon_halfspaces(c + np.array([[2.0, 2.0], [2.5, 2.0], [2.2, 2.5]]))
    mpc = FootstepMPC(MPCParams())
    plan = solve(mpc, prob, regions=[tri, hexagon])
    assert not plan.fallback and plan.region_violation < 1e-3
    (pat,) = mpc._patterns.values()
    assert pat.nr == 6 and pat.ns == 6 * int(plan.landing.sum())


# ---------------------------------------------------------------------------------------
# without regions: the problem of §1-§10 exactly
# ---------------------------------------------------------------------------------------
def _reference_plans(mpc_cls, params_cls):
    """The plans of the reference problems (penalty and constraint mode, RTI and SQP)."""
    out = {}
    for friction in ("penalty", "constraint"):
        for it in (1, 3):
            # rho 0.1, OSQP's default, with which the reference was recorded (the problem is
            # what this guards; a different rho moves plans within the solver tolerance)
            mpc = mpc_cls(params_cls(friction=friction, rho=0.1))
            for seed in range(8):
                prob = random_problem(seed)
                plan = mpc.solve(prob["x0"], prob["feet"], prob["gait"], prob["x_ref"], prob["shoulders"],
                                 feet_last=prob["feet_last"], max_iterations=it)
                key = f"{friction}_{it}_{seed}"
                out[key + "_cost"] = np.array(plan.cost)
                out[key + "_footholds"] = plan.footholds
                out[key + "_forces"] = plan.forces
                out[key + "_states"] = plan.states
                out[key + "_osqp_iterations"] = np.array(plan.osqp_iterations)
    return out


def test_no_regions_same_plan_as_before():
    """``tests/data/mpc_no_regions_reference.npz`` holds the plans of commit 2ade8ff (the
    code before regions) on random problems; the plans without regions must be the same:
    cost to 1e-10, arrays to 1e-9 (host rounding), the same ADMM iterations. (Regenerate only when the
    problem of §1–§10 changes on purpose: ``np.savez(REFERENCE, **_reference_plans(
    FootstepMPC, MPCParams))``.)"""
    ref = np.load(REFERENCE)
    new = _reference_plans(FootstepMPC, MPCParams)
    assert set(ref.files) == set(new)
    for key in ref.files:
        if key.endswith("_cost"):
            # 1e-10: the references (x_ref, shoulders) are built in C since (mpc/_native.c),
            # equal to numpy's to the last bit or two, which moves costs by ~3e-12
            assert float(new[key]) == pytest.approx(float(ref[key]), rel=1e-10, abs=0), key
        else:
            # 1e-9, not 1e-12: another CPU type rounds BLAS and OSQP's kernels differently
            # (4e-12 on a VM of the same code), a change of the problem moves plans by far more
            np.testing.assert_allclose(new[key], ref[key], rtol=0, atol=1e-9, err_msg=key)


def test_no_regions_same_pattern_and_no_leak():
    """regions=None uses the gait's own pattern (no region rows, same sizes); a planner that
    solved with regions before gives the same plan as a fresh one once regions are gone."""
    params = MPCParams()
    prob = random_problem(5)
    mpc = FootstepMPC(params)
    plain = solve(mpc, prob)
    key = np.ascontiguousarray(prob["gait"], dtype=np.int64).tobytes()
    pat = mpc._patterns[key]
    fresh = _Pattern(params, np.asarray(prob["gait"], dtype=np.int64))
    assert pat.ns == 0 and pat.nr == 0 and pat.s0 == pat.n
    assert (pat.n, pat.m, pat.A.nnz, pat.P.nnz) == (fresh.n, fresh.m, fresh.A.nnz, fresh.P.nnz)
    assert "region" not in plain.cost_terms and plain.region_violation == 0.0
    assert np.all(plain.region_assignment == -1) and plain.region_assignment.shape == (plain.landing.shape)

    other = FootstepMPC(params)
    with_regions = solve(other, prob, regions=stone_grid(prob["x0"][:2]))
    assert len(other._patterns) == 1 and key not in other._patterns
    other.reset()
    again = solve(other, prob)
    assert other._patterns[key] is not None and len(other._patterns) == 2
    assert again.cost == pytest.approx(plain.cost, rel=1e-12)
    np.testing.assert_allclose(again.footholds, plain.footholds, rtol=0, atol=1e-12)
    assert with_regions.region_assignment.shape == plain.region_assignment.shape


# ---------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------
GOOD = square((0.0, 0.0), 0.3)
BAD_REGIONS = [
    ("not a list", 5),
    ("empty", []),
    ("not a pair", [(GOOD[0],)]),
    ("A 3 columns", [(np.ones((4, 3)), np.ones(4))]),
    ("2 rows", [(GOOD[0][:2], GOOD[1][:2])]),
    ("b length", [(GOOD[0], GOOD[1][:3])]),
    ("nan", [(GOOD[0], np.array([np.nan, 1.0, 1.0, 1.0]))]),
    ("inf", [(np.where(np.eye(4, 2) > 0, np.inf, GOOD[0]), GOOD[1])]),
    ("zero row", [(np.vstack([GOOD[0][:3], [0.0, 0.0]]), GOOD[1])]),
    ("unbounded strip", [(np.array([[1.0, 0.0], [-1.0, 0.0], [1.0, 0.0]]), np.ones(3))]),
    ("all too small", [square((0.0, 0.0), 0.01)]),
    ("empty polygon", [(GOOD[0], -np.ones(4))]),
    ("strings", [("abc", "de")]),
]


@pytest.mark.parametrize("regions", [r for _, r in BAD_REGIONS], ids=[n for n, _ in BAD_REGIONS])
def test_bad_regions_raise_value_error_naming_regions(regions):
    prob = random_problem(0)
    mpc = FootstepMPC(MPCParams())
    with pytest.raises(ValueError, match="regions") as err:
        solve(mpc, prob, regions=regions)
    assert "\n" not in str(err.value)
    assert mpc.stats["solves"] == 0


def test_force_mpc_rejects_regions():
    prob = random_problem(0, freeze=False)
    S = int(np.any(np.diff(np.repeat(prob["gait"][:, 1:], prob["gait"][:, 0], axis=0).astype(int), axis=0) > 0,
                   axis=1).sum())
    mpc = FootstepMPC(MPCParams.force_mpc())
    footholds = np.broadcast_to(prob["feet"], (max(S, 1), 4, 2))
    with pytest.raises(ValueError, match="regions.*optimize_footsteps"):
        mpc.solve(prob["x0"], prob["feet"], prob["gait"], prob["x_ref"], prob["shoulders"],
                  footholds=footholds, regions=[GOOD])


@pytest.mark.parametrize("field,value", [("w_region", -1.0), ("w_region", np.nan), ("m_region", -0.01),
                                         ("m_region", np.inf)])
def test_region_params_validation_names_field(field, value):
    with pytest.raises(ValueError, match=re.escape(field)):
        MPCParams(**{field: value})


@pytest.mark.parametrize("vertices", [np.zeros((2, 2)), np.zeros((4, 3)), [[0, 0], [1, 0], [np.nan, 1]],
                                      [[0, 0], [1, 0], [0.2, 0.2], [0, 1]],          # not convex
                                      [[0, 0], [1, 0], [1, 0], [0, 1]],              # repeated vertex
                                      [[0, 0], [1, 0], [2, 0]]])                     # no area
def test_polygon_halfspaces_bad_vertices(vertices):
    with pytest.raises(ValueError, match="vertices"):
        polygon_halfspaces(vertices)


if __name__ == "__main__":      # pragma: no cover - regenerate the reference (see the test)
    REFERENCE.parent.mkdir(exist_ok=True)
    np.savez(REFERENCE, **_reference_plans(FootstepMPC, MPCParams))


# ---------------------------------------------------------------------------------------
# the rescue solver (MPCParams.qp_rescue)
# ---------------------------------------------------------------------------------------
#: An expert solve on stepping stones (stones suite, seed 100, d ≈ 0.66; recorded with
#: ``MPCExpert`` and the env's planner parameters) that ADMM leaves at its 4 000-iteration
#: cap: a stone and a leg's reach box overlap in a strip of a few cm, both rows active with
#: multipliers of a few hundred. It stalled with the full list of stones before the
#: assignment saw the reach; the two stones that the reach-aware assignment picks instead
#: are left out of the recorded list, so that only thin overlaps remain.
STALL_CASE = Path(__file__).with_name("data") / "mpc_region_stall_case.npz"


def _stall_case(**overrides):
    import json
    d = np.load(STALL_CASE)
    fields = json.loads(str(d["params_json"]))
    fields = {k: tuple(tuple(x) if isinstance(x, list) else x for x in v) if isinstance(v, list) else v
              for k, v in fields.items()}
    params = MPCParams(**{**fields, **overrides})
    regions = list(zip(d["regions_A"], d["regions_b"]))
    feet_last = None if np.isnan(d["feet_last"]).all() else d["feet_last"]
    args = (d["x0"], d["feet"], d["gait"], d["x_ref"], d["shoulders"])
    return params, args, dict(feet_last=feet_last, max_iterations=int(d["max_iterations"]), regions=regions)


def test_stalled_region_qp_is_rescued_by_clarabel():
    """Without the rescue the recorded QP fails (ADMM at its cap, the plan a fallback); with
    it the plan is the QP's optimum: within reach, its region violation the optimal slack
    (no stone of this list is within reach everywhere), and the last QP's solution the one
    Clarabel finds on its own, to 1e-6 of the objective."""
    params, args, kw = _stall_case(qp_rescue=None)
    plan = FootstepMPC(params).solve(*args, **kw)
    assert plan.fallback and "maximum iterations" in plan.status
    assert plan.rescued_qps == 0

    params, args, kw = _stall_case()
    assert params.qp_rescue == "clarabel"          # the default
    mpc = FootstepMPC(params)
    plan = mpc.solve(*args, **kw)
    assert not plan.fallback, plan.status
    assert plan.status.startswith("solved by clarabel (osqp: maximum iterations")
    assert plan.rescued_qps == kw["max_iterations"] and mpc.stats["rescued"] == plan.rescued_qps
    assert plan.reach_violation <= 1e-5
    qp = mpc.last_qp()
    A, x = qp["A"], qp["x"]
    pat = qp["pattern"]
    assert plan.region_violation == pytest.approx(max(float(pat.slack_scale * x[pat.s0:].max()), 0.0), abs=1e-6)
    ax = A @ x
    assert np.all(ax >= np.maximum(qp["l"], -1e20) - 1e-6) and np.all(ax <= np.minimum(qp["u"], 1e20) + 1e-6)
    # stationarity with the returned multipliers (OSQP's sign convention)
    P_full = qp["P"] + sp.triu(qp["P"], 1).T
    assert np.max(np.abs(P_full @ x + qp["q"] + A.T @ qp["y"])) <= 1e-5
    x_cl = clarabel_solve(qp)
    f_rescued, f_cl = qp_objective(qp, x), qp_objective(qp, x_cl)
    assert abs(f_rescued - f_cl) <= 1e-6 * abs(f_cl)


def test_solve_clarabel_solution_and_multipliers():
    """min ½(x² + y²) − x s.t. x + y = 1, 0.2 ≤ y ≤ 5: x = 0.8, y = 0.2; multipliers
    0.2 (equality) and −0.4 (lower bound of y, negative as in OSQP)."""
    P = sp.csc_matrix(np.eye(2))
    q = np.array([-1.0, 0.0])
    A = sp.csc_matrix(np.array([[1.0, 1.0], [0.0, 1.0]]))
    z, y, seconds = solve_clarabel(P, q, A, np.array([1.0, 0.2]), np.array([1.0, 5.0]), tol=1e-10)
    np.testing.assert_allclose(z, [0.8, 0.2], atol=1e-8)
    np.testing.assert_allclose(y, [0.2, -0.4], atol=1e-7)
    assert seconds >= 0.0


def test_solve_clarabel_infeasible_gives_none():
    P = sp.csc_matrix(np.eye(1))
    A = sp.csc_matrix(np.array([[1.0], [1.0]]))
    assert solve_clarabel(P, np.zeros(1), A, np.array([1.0, -1e30]), np.array([1e30, 0.0])) is None


def test_qp_rescue_validation_names_field():
    with pytest.raises(ValueError, match=r"MPCParams\.qp_rescue must be 'clarabel' or None"):
        MPCParams(qp_rescue="proxsuite")


def test_reach_aware_assignment_picks_a_stone_within_reach():
    """The recorded case with its two reachable stones put back: the assignment takes them
    (both lie beyond the stones nearest the guesses), OSQP solves without the rescue, and
    every landing stands on its stone within reach."""
    params, args, kw = _stall_case(qp_rescue=None)
    d = np.load(STALL_CASE)
    reachable = list(zip(d["reachable_A"], d["reachable_b"]))
    regions = kw["regions"] + reachable
    plan = FootstepMPC(params).solve(*args, **{**kw, "regions": regions})
    assert not plan.fallback and plan.rescued_qps == 0, plan.status
    landed = plan.region_assignment[plan.region_assignment >= 0]
    assert set(landed.tolist()) <= {len(regions) - 2, len(regions) - 1}
    assert plan.region_violation <= 1e-4
    assert plan.reach_violation <= 1e-4


def test_overlaps_boxes_agrees_with_sampling():
    """Separating-axis test against dense sampling of random rotated boxes and squares: a
    box with a sampled point inside a region overlaps it, and a region reported to overlap a
    box comes within half a sampling cell of the box's samples."""
    rng = np.random.default_rng(3)
    regions = [square(rng.uniform(-0.5, 0.5, 2), rng.uniform(0.03, 0.1)) for _ in range(12)]
    rset = prepare_regions(regions, 0.0)
    M = 40
    centre = rng.uniform(-0.6, 0.6, (M, 2))
    half = rng.uniform(0.0, 0.15, (M, 2))
    yaw = rng.uniform(-np.pi, np.pi, M)
    over = rset.overlaps_boxes(centre, half, yaw)
    u = np.linspace(-1.0, 1.0, 41)
    grid = np.stack(np.meshgrid(u, u), axis=-1).reshape(-1, 2)
    for m in range(M):
        c, s = np.cos(yaw[m]), np.sin(yaw[m])
        local = grid * half[m]
        pts = centre[m] + np.stack([c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1]], axis=1)
        dist, _ = rset.distances(pts)
        hit = (dist <= 1e-12).any(axis=0)
        assert np.all(over[m][hit]), m
        # an overlapping region comes within half a grid cell's diagonal of some sample
        cell = np.hypot(*(2.0 * half[m] / 40.0))
        assert np.all(dist.min(axis=0)[over[m]] <= 0.5 * cell + 1e-12), m
    assert over.any() and (~over).any()


def test_assign_keeps_to_the_allowed_regions():
    """A point inside region 0 but allowed only region 1 gets region 1; a point with no
    allowed region keeps the plain rule (the region containing it)."""
    rset = prepare_regions([square((0.0, 0.0), 0.1), square((0.5, 0.0), 0.1)], 0.0)
    points = np.array([[0.0, 0.0], [0.01, 0.0]])
    allowed = np.array([[False, True], [False, False]])
    np.testing.assert_array_equal(rset.assign(points, allowed), [1, 0])
    np.testing.assert_array_equal(rset.assign(points), [0, 0])
