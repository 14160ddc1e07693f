"""Cross-check of the SQP/OSQP footstep MPC against the independent crocoddyl solver
(``docs/formulation.md`` §9, first check).

Both solvers are written from docs/formulation.md independently (``mpc/footstep_mpc.py`` and
``tests/oracles/crocoddyl_reference.py``). In ``penalty`` mode the problem is a smooth-ish NLP
(piecewise quadratic friction penalty, bilinear torque), so the converged SQP and the
crocoddyl DDP/FDDP solution must be the same stationary point: same total cost (1e-4
relative), same cost term by term, same footholds (1 mm), same first forces (0.1 N).

Besides the agreement, each problem checks two things that pin the comparison down:

* the cost the SQP reports equals crocoddyl's evaluation of the SQP trajectory
  (:func:`total_cost`), term by term: both cost implementations read §4 the same way;
* the SQP states are the exact (bilinear) rollout of the SQP forces and footholds through
  crocoddyl's dynamic/step models: at convergence the linearised dynamics of §5 are exact.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

crocoddyl = pytest.importorskip("crocoddyl")

from mpc.footstep_mpc import FootstepMPC  # noqa: E402
from mpc.params import MPCParams  # noqa: E402
from tests.oracles.crocoddyl_reference import (  # noqa: E402
    TERM_NAMES,
    build_problem,
    solve_reference,
    total_cost,
)
from tests.problems import random_problem as shared_random_problem  # noqa: E402

#: Tight OSQP: the problem is ill-conditioned (w_force 1e-4 against state weights up to 4).
PARAMS = MPCParams(friction="penalty", eps_abs=1e-8, eps_rel=1e-8, polishing=True,
                   max_osqp_iter=200_000, sqp_tol=1e-7)

COST_RTOL = 1e-4        # total cost, relative (docs/formulation.md §9)
TERM_RTOL = 1e-4        # each cost term, relative to itself ...
TERM_ATOL_REL = 1e-6    # ... or absolute, relative to the total cost (terms that are ~0)
FOOTHOLD_ATOL = 1e-3    # m
FORCE_ATOL = 0.1        # N
STATE_ATOL = 1e-3       # state trajectories (m, rad, m/s, rad/s); loose: the SQP stops on
                        # its step size, and where it converges slowly (bound without the
                        # freeze, ~370 iterations) a 1e-7 step leaves ~1e-4 to the solution
ROLLOUT_ATOL = 1e-8     # SQP states vs exact rollout of the SQP inputs

N_TROT = 32
#: Gait phases (number of rolls) of the random problems: a seeded permutation, so that any
#: 16 consecutive seeds cover every phase (1- and 2-step horizons, all freeze distances).
PHASES = np.random.default_rng(7).permutation(16)


def random_problem(seed: int, gait_name: str = "trot", double_support: bool = False,
                   freeze: bool | None = None):
    """A random problem (:func:`tests.problems.random_problem`) of phase ``PHASES[seed % 16]``;
    ``feet_last`` (freeze active) on every other seed, alternating between the two blocks of
    16 seeds so that every phase is tried with and without the freeze, unless ``freeze``
    says otherwise."""
    if freeze is None:
        freeze = bool((seed + seed // 16) % 2)
    return shared_random_problem(1000 + seed, PHASES[seed % 16], freeze, gait_name, double_support)


def rollout_states(params, prob, forces, footholds) -> np.ndarray:
    """(N+1, 12) exact rollout of given forces/footholds through crocoddyl's models."""
    problem, layout = build_problem(params, prob["x0"], prob["feet"], prob["gait"],
                                    prob["x_ref"], prob["shoulders"], prob["feet_last"])
    P = np.asarray(prob["feet"], dtype=float).copy()
    us = []
    for mdl, info in zip(problem.runningModels, layout):
        if info.kind == "dynamic":
            us.append(np.asarray(forces[info.k, mdl.stance], dtype=float).reshape(-1))
        else:
            us.append((footholds[info.step, mdl.feet] - P[mdl.feet]).reshape(-1))
            P[mdl.feet] = footholds[info.step, mdl.feet]
    xs = problem.rollout(us)
    N = layout[-1].k
    states = np.zeros((N + 1, 12))
    for t, info in enumerate(layout[:-1]):
        if info.kind == "dynamic":
            states[info.k] = np.asarray(xs[t])[:12]
    states[N] = np.asarray(xs[-1])[:12]
    return states


def compare(prob, max_iterations: int = 50, params: MPCParams = PARAMS) -> dict:
    """Solve ``prob`` with both solvers, assert the §9 agreement, return the figures."""
    plan = FootstepMPC(params).solve(prob["x0"], prob["feet"], prob["gait"], prob["x_ref"],
                                     prob["shoulders"], feet_last=prob["feet_last"],
                                     max_iterations=max_iterations)
    ref = solve_reference(params, prob["x0"], prob["feet"], prob["gait"], prob["x_ref"],
                          prob["shoulders"], feet_last=prob["feet_last"])
    assert not plan.fallback, plan.status
    assert plan.converged, (f"SQP not converged in {plan.iterations} iterations "
                            f"(last step {plan.step_size:.2e}, status {plan.status})")
    assert ref.converged, f"crocoddyl not converged (grad {ref.grad_norm:.2e})"

    # The freeze term is active exactly when feet_last is given.
    assert (ref.cost_terms["last"] > 0) == (prob["feet_last"] is not None)

    # 1. the SQP's own cost evaluation == crocoddyl's evaluation of the SQP trajectory
    c_eval, t_eval = total_cost(params, prob["x0"], prob["feet"], prob["gait"], prob["x_ref"],
                                prob["shoulders"], plan.states, plan.forces, plan.footholds,
                                prob["feet_last"])
    assert plan.cost == pytest.approx(c_eval, rel=1e-9)
    assert set(plan.cost_terms) == set(TERM_NAMES)
    for name in TERM_NAMES:
        assert plan.cost_terms[name] == pytest.approx(t_eval[name], rel=1e-9, abs=1e-14), name

    # 2. the SQP trajectory is dynamically exact (bilinear torque, not its linearisation)
    np.testing.assert_allclose(plan.states, rollout_states(params, prob, plan.forces,
                                                           plan.footholds),
                               rtol=0, atol=ROLLOUT_ATOL)

    # 3. agreement with crocoddyl (docs/formulation.md §9)
    rel_cost = abs(plan.cost - ref.cost) / abs(ref.cost)
    assert rel_cost <= COST_RTOL
    for name in TERM_NAMES:
        assert plan.cost_terms[name] == pytest.approx(
            ref.cost_terms[name], rel=TERM_RTOL, abs=TERM_ATOL_REL * ref.cost), name
    assert plan.footholds.shape == ref.footholds.shape
    d_hold = float(np.max(np.abs(plan.footholds - ref.footholds))) if plan.footholds.size else 0.0
    assert d_hold <= FOOTHOLD_ATOL
    d_f0 = float(np.max(np.abs(plan.forces[0] - ref.forces[0])))
    assert d_f0 <= FORCE_ATOL
    d_f = float(np.max(np.abs(plan.forces - ref.forces)))
    assert d_f <= FORCE_ATOL
    d_x = float(np.max(np.abs(plan.states - ref.states)))
    assert d_x <= STATE_ATOL
    d_terms = max(abs(plan.cost_terms[k] - ref.cost_terms[k]) for k in TERM_NAMES) / ref.cost
    return dict(rel_cost=rel_cost, rel_terms=d_terms, foothold_mm=1e3 * d_hold, force0_N=d_f0,
                force_N=d_f, state=d_x, sqp_iterations=plan.iterations,
                osqp_iterations=plan.osqp_iterations, croc_iterations=ref.iterations,
                freeze=prob["feet_last"] is not None, gait=prob["gait"][:, 0].tolist())


#: seeds of the random trot problems in the fast subset (``-m "not slow"``); the others are slow
N_TROT_FAST = 8


@pytest.mark.parametrize("seed", [s if s < N_TROT_FAST else pytest.param(s, marks=pytest.mark.slow)
                                  for s in range(N_TROT)])
def test_trot_agrees_with_crocoddyl(seed):
    compare(random_problem(seed, "trot"))


def test_trot_problems_cover_freeze_and_phases():
    """The random set exercises the freeze, several gait phases and 1- and 2-step horizons."""
    probs = [random_problem(seed) for seed in range(N_TROT)]
    assert sum(p["feet_last"] is not None for p in probs) == N_TROT // 2
    assert len({(p["gait"].tobytes(), p["feet_last"] is None) for p in probs}) == 32
    assert {p["gait"].shape[0] for p in probs} == {2, 3}


@pytest.mark.parametrize("seed", [0, 1])
def test_trot_double_support_agrees_with_crocoddyl(seed):
    compare(random_problem(seed, "trot", double_support=True))


#: Walk/bound/pace: tighter still. With eps 1e-8 OSQP's polishing often fails on these
#: QPs and the primal error of the ill-conditioned force directions (curvature w_force =
#: 1e-4) stalls the SQP step at ~1e-6..1e-4 (the solutions still agree to < 1e-4 mm).
PARAMS_TIGHT = replace(PARAMS, eps_abs=1e-10, eps_rel=1e-10)


@pytest.mark.slow
@pytest.mark.parametrize("seed,freeze", [(0, True), (4, True)])
def test_walk_agrees_with_crocoddyl(seed, freeze):
    compare(random_problem(seed, "walk", freeze=freeze), max_iterations=100, params=PARAMS_TIGHT)


@pytest.mark.slow
@pytest.mark.parametrize("seed,freeze", [(3, True), (0, False)])
def test_bound_agrees_with_crocoddyl(seed, freeze):
    # Bounding excites pitch: the full-step Gauss–Newton SQP (no curvature of the bilinear
    # torque in the QP Hessian) converges linearly, slowly without the freeze term
    # (seed 0 without freeze: ~370 SQP iterations).
    compare(random_problem(seed, "bound", freeze=freeze), max_iterations=500, params=PARAMS_TIGHT)


@pytest.mark.slow
def test_pace_agrees_with_crocoddyl():
    compare(random_problem(1, "pace", freeze=True), max_iterations=200, params=PARAMS_TIGHT)
