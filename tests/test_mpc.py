"""Behaviour of :class:`mpc.footstep_mpc.FootstepMPC` (``docs/formulation.md`` §5, §7, §9, §10).

The agreement with an independent solver (first check of §9) is in
``test_mpc_crosscheck.py``; this file holds the physical checks of §9 in both friction
modes, the plain force MPC, the hard friction pyramid, warm starting, the fallback on a
failed QP and input validation.
"""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import osqp
import pytest

from mpc.footstep_mpc import FootstepMPC, gait_structure
from mpc.gait import make_gait, roll_gait
from mpc.params import MPCParams
from mpc.references import build_reference
from tests.helpers import osqp_info_copy

MODES = ("penalty", "constraint")
P0 = np.array([0.0, 0.0, 0.216])
TROT = make_gait("trot")                 # [[8,1,0,0,1],[8,0,1,1,0]], no double support
MG = MPCParams().mass * MPCParams().g
#: Tight OSQP for the checks that need exact constraint satisfaction.
TIGHT = dict(eps_abs=1e-8, eps_rel=1e-8, polishing=True, max_osqp_iter=100_000)


def rest_problem(command=(0.0, 0.0, 0.0), yaw=0.0, gait=TROT):
    """Robot standing at the reference start, feet under the shoulders."""
    x_ref, shoulders = build_reference(P0, yaw, command)
    x0 = x_ref[0].copy()
    x0[6:9] = 0.0                                   # at rest, whatever the command
    x0[9:12] = 0.0
    return dict(x0=x0, feet=shoulders[0].copy(), gait=np.asarray(gait), x_ref=x_ref,
                shoulders=shoulders)


def solve(params, prob, **kw):
    mpc = FootstepMPC(params)
    return mpc.solve(prob["x0"], prob["feet"], prob["gait"], prob["x_ref"], prob["shoulders"], **kw)


def all_phases(gait=TROT):
    out, G = [], np.asarray(gait)
    for _ in range(int(G[:, 0].sum())):
        out.append(G)
        G = roll_gait(G)
    return out


def pyramid_violation(params, plan) -> float:
    """Largest violation of |fx|, |fy| <= mu fz, fz_min <= fz <= fz_max on stance forces."""
    f = plan.forces[plan.contacts]
    mu = params.mu
    return float(max(np.max(np.abs(f[:, 0]) - mu * f[:, 2]), np.max(np.abs(f[:, 1]) - mu * f[:, 2]),
                     np.max(params.fz_min - f[:, 2]), np.max(f[:, 2] - params.fz_max)))


# ---------------------------------------------------------------------------------------
# docs/formulation.md §10 interface
# ---------------------------------------------------------------------------------------
def test_spec_interface_import():
    """docs/formulation.md §10: ``from mpc import FootstepMPC, MPCParams``."""
    from mpc import FootstepMPC as F  # noqa: F401
    from mpc import MPCParams as M
    assert F is FootstepMPC and M is MPCParams


@pytest.mark.parametrize("mode", MODES)
def test_plan_shapes_and_fields(mode):
    prob = rest_problem((0.3, 0.1, 0.2), gait=roll_gait(roll_gait(TROT)))
    plan = solve(MPCParams(friction=mode), prob, max_iterations=2)
    N, S = 16, 2
    assert plan.states.shape == (N + 1, 12)
    assert plan.forces.shape == (N, 4, 3)
    assert plan.footholds.shape == (S, 4, 2)
    np.testing.assert_array_equal(plan.states[0], prob["x0"])
    assert np.isfinite(plan.cost)
    assert set(plan.cost_terms) == {"state", "force", "friction", "shoulder", "step", "last"}
    assert plan.cost == pytest.approx(sum(plan.cost_terms.values()), rel=1e-12)
    if mode == "constraint":
        assert plan.cost_terms["friction"] == 0.0          # the term is dropped (§5)
    assert plan.iterations in (1, 2) and not plan.fallback
    assert isinstance(plan.status, str) and plan.status
    assert 0.0 <= plan.solve_time <= plan.wall_time


# ---------------------------------------------------------------------------------------
# docs/formulation.md §9: standing, commands, catching the motion
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("max_iterations", [1, 10])
def test_standing_still(mode, max_iterations):
    prob = rest_problem()
    plan = solve(MPCParams(friction=mode), prob, max_iterations=max_iterations)
    assert not plan.fallback
    # footholds under the shoulders (the shoulder track is constant at rest)
    assert plan.footholds.shape == (1, 4, 2)
    np.testing.assert_allclose(plan.footholds[0], prob["shoulders"][0], rtol=0, atol=1e-3)
    # first-node vertical forces carry the weight, swing feet carry nothing
    assert plan.forces[0, :, 2].sum() == pytest.approx(MG, rel=0.01)
    assert np.all(plan.forces[~plan.contacts] == 0.0)


@pytest.mark.parametrize("mode", MODES)
def test_standing_still_double_support_footholds(mode):
    """With double-support nodes the footholds still stay under the shoulders (the first
    forces are not m·g then, docs/formulation.md §9)."""
    prob = rest_problem(gait=make_gait("trot", double_support=True))
    plan = solve(MPCParams(friction=mode), prob, max_iterations=10)
    for hold in plan.footholds:
        np.testing.assert_allclose(hold, prob["shoulders"][0], rtol=0, atol=1e-3)


def _landing_shift(mode, gait, command=(0.0, 0.0, 0.0), v0=None):
    """Landing-foot displacements (per step node) vs the standing solution."""
    params = MPCParams(friction=mode)
    base = solve(params, rest_problem(gait=gait), max_iterations=10)
    prob = rest_problem(command, gait=gait)
    if v0 is not None:
        prob["x0"][6:9] = v0
    plan = solve(params, prob, max_iterations=10)
    assert not plan.fallback and not base.fallback
    d = plan.footholds - base.footholds
    return [d[s, plan.landing[s]] for s in range(d.shape[0])]


CASES = {
    "lateral command": dict(command=(0.0, 0.3, 0.0), axis=1),
    "forward command": dict(command=(0.3, 0.0, 0.0), axis=0),
    "moving vy, zero command": dict(v0=(0.0, 0.3, 0.0), axis=1),
}


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("case", list(CASES))
def test_landing_feet_follow_command(mode, case):
    """docs/formulation.md §9: from rest a lateral (forward) command moves the landing feet toward +y
    (+x) compared with the standing solution; moving at vy > 0 with a zero command they
    move toward +y (they catch the motion). Canonical trot phase: every landing foot."""
    c = dict(CASES[case])
    axis = c.pop("axis")
    shifts = _landing_shift(mode, TROT, **c)
    for d in shifts:
        assert np.all(d[:, axis] > 2e-3), (case, d)


@pytest.mark.slow
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("case", list(CASES))
def test_landing_feet_follow_command_all_phases(mode, case):
    """Over every phase of the trot the landing feet move toward the command on average,
    and every foot of the last step node of the horizon does.

    (Not every foot of the first step: a foot touching down within a few nodes is also
    used to shift the centre of pressure for the initial acceleration — e.g. a lateral
    command from rest pulls the outer foot of the accelerating side *against* the command,
    which the crocoddyl reference reproduces; in the controller such a foot is frozen.)"""
    c = dict(CASES[case])
    axis = c.pop("axis")
    for G in all_phases():
        shifts = _landing_shift(mode, G, **c)
        allfeet = np.concatenate(shifts)
        assert allfeet[:, axis].mean() > 5e-3, (case, G.tolist(), shifts)
        assert np.all(shifts[-1][:, axis] > 1e-3), (case, G.tolist(), shifts)


# ---------------------------------------------------------------------------------------
# plain force MPC (optimize_footsteps=False)
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("friction", MODES)
def test_force_mpc_standing_equilibrium(friction):
    params = MPCParams.force_mpc(friction=friction)
    assert not params.optimize_footsteps
    prob = rest_problem()
    _, step_nodes, _ = gait_structure(TROT)
    footholds = prob["shoulders"][step_nodes]
    plan = solve(params, prob, footholds=footholds)
    assert not plan.fallback, plan.status
    assert plan.forces[0, :, 2].sum() == pytest.approx(MG, rel=0.01)
    assert np.all(plan.forces[~plan.contacts] == 0.0)
    np.testing.assert_allclose(plan.footholds, footholds)       # fixed inputs, returned as is
    assert plan.cost_terms["shoulder"] == plan.cost_terms["step"] == plan.cost_terms["last"] == 0.0
    # it stays standing
    np.testing.assert_allclose(plan.states[:, :3], prob["x_ref"][:, :3], atol=1e-3)


def test_force_mpc_without_step_nodes_needs_no_footholds():
    plan = solve(MPCParams.force_mpc(), rest_problem(gait=make_gait("static")))
    assert not plan.fallback and plan.footholds.shape == (0, 4, 2)
    assert plan.forces[0, :, 2].sum() == pytest.approx(MG, rel=0.01)


# ---------------------------------------------------------------------------------------
# hard friction pyramid, swing feet
# ---------------------------------------------------------------------------------------
def demanding_problem(gait):
    """Fast command with the robot moving the other way and tumbling."""
    x_ref, shoulders = build_reference(P0, 0.3, (1.5, 0.3, 1.0))
    x0 = x_ref[0].copy()
    x0[3:5] = (0.05, -0.05)
    x0[6:9] = (-0.8, -0.5, 0.0)
    x0[9:12] = (1.0, -1.0, -1.5)
    return dict(x0=x0, feet=shoulders[0].copy(), gait=np.asarray(gait), x_ref=x_ref,
                shoulders=shoulders)


GAITS = {
    "trot": TROT,
    "trot rolled": roll_gait(roll_gait(roll_gait(TROT))),
    "trot double support": make_gait("trot", double_support=True),
    "bound": make_gait("bound"),
    "walk": make_gait("walk"),
}


def _solve_mode(params, prob, max_iterations=5):
    kw = {}
    if not params.optimize_footsteps:
        _, step_nodes, _ = gait_structure(prob["gait"])
        kw["footholds"] = prob["shoulders"][step_nodes]
    mpc = FootstepMPC(params)
    plans = [mpc.solve(prob["x0"], prob["feet"], prob["gait"], prob["x_ref"], prob["shoulders"],
                       max_iterations=max_iterations, **kw) for _ in range(2)]   # cold + warm
    return plans


@pytest.mark.parametrize("gait", list(GAITS))
@pytest.mark.parametrize("footsteps", [True, False], ids=["footstep-mpc", "force-mpc"])
def test_constraint_mode_respects_friction_pyramid(gait, footsteps):
    base = MPCParams() if footsteps else MPCParams.force_mpc()
    params = replace(base, friction="constraint", **TIGHT)
    prob = demanding_problem(GAITS[gait])
    for plan in _solve_mode(params, prob):
        assert not plan.fallback, plan.status
        assert pyramid_violation(params, plan) <= 1e-6
        assert np.all(plan.forces[~plan.contacts] == 0.0)
    # the command is demanding: without the hard rows the pyramid would be violated
    if footsteps:
        pen = _solve_mode(replace(params, friction="penalty"), prob)[0]
        assert pyramid_violation(params, pen) > 1e-2


@pytest.mark.parametrize("footsteps", [True, False], ids=["footstep-mpc", "force-mpc"])
def test_constraint_mode_default_tolerances(footsteps):
    """With the default OSQP tolerances (eps_rel 1e-4) the pyramid holds to OSQP's accuracy
    only (~eps_rel·|f|): measured ≤ 1.1e-3 N on these problems (3.3e-4 N at 1e-5), within
    2·eps_rel·fz_max."""
    params = replace(MPCParams() if footsteps else MPCParams.force_mpc(), friction="constraint")
    for gait in GAITS.values():
        for plan in _solve_mode(params, demanding_problem(gait)):
            assert not plan.fallback, plan.status
            assert pyramid_violation(params, plan) <= 2 * params.eps_rel * params.fz_max


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("gait", list(GAITS))
def test_swing_feet_get_zero_forces(mode, gait):
    prob = demanding_problem(GAITS[gait])
    plan = _solve_mode(MPCParams(friction=mode), prob, max_iterations=1)[1]
    expected = np.repeat(np.asarray(GAITS[gait])[:, 1:].astype(bool), np.asarray(GAITS[gait])[:, 0], axis=0)
    np.testing.assert_array_equal(plan.contacts, expected)
    assert np.all(plan.forces[~expected] == 0.0)


# ---------------------------------------------------------------------------------------
# warm start (docs/formulation.md §5, §10)
# ---------------------------------------------------------------------------------------
def _nudged(prob, scale=1e-3):
    out = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in prob.items()}
    out["x0"][6:9] += scale * np.array([2.0, -1.0, 0.0])
    out["x0"][9:12] += scale * np.array([5.0, 0.0, 2.0])
    return out


WARM = ("workspace", "shifted")


def _pair(mode, warm, max_iterations, scale):
    """(first, warm, cold) plans: a solve, the next solve of the same gait pattern on the
    same planner (x0 nudged by ``scale``), and that next problem on a fresh planner."""
    params = MPCParams(friction=mode, osqp_warm_start=warm)
    prob = rest_problem((0.3, 0.1, 0.2))
    prob["x0"] = prob["x_ref"][0].copy()
    nxt = _nudged(prob, scale)
    mpc = FootstepMPC(params)
    first = mpc.solve(prob["x0"], prob["feet"], prob["gait"], prob["x_ref"], prob["shoulders"],
                      max_iterations=max_iterations)
    assert len(mpc._patterns) == 1
    (pattern,) = mpc._patterns.values()
    solver = pattern.solver
    assert solver is not None and first.setup_time > 0
    warm_plan = mpc.solve(nxt["x0"], nxt["feet"], nxt["gait"], nxt["x_ref"], nxt["shoulders"],
                          max_iterations=max_iterations)
    assert len(mpc._patterns) == 1
    assert next(iter(mpc._patterns.values())) is pattern       # same cache entry ...
    assert pattern.solver is solver                            # ... same OSQP workspace
    assert warm_plan.setup_time == 0.0 and warm_plan.update_time > 0.0
    cold = FootstepMPC(params).solve(nxt["x0"], nxt["feet"], nxt["gait"], nxt["x_ref"],
                                     nxt["shoulders"], max_iterations=max_iterations)
    assert cold.setup_time > 0.0
    assert not (first.fallback or warm_plan.fallback or cold.fallback)
    return first, warm_plan, cold


@pytest.mark.parametrize("warm", WARM)
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("max_iterations", [1, 10])
def test_warm_start_reuses_workspace(mode, warm, max_iterations):
    """Repeated calls with the same gait pattern reuse the workspace and never need more
    ADMM iterations than a cold solve of the same problem."""
    _, warm_plan, cold = _pair(mode, warm, max_iterations, 1e-3)
    assert warm_plan.osqp_iterations <= cold.osqp_iterations


@pytest.mark.parametrize("warm", WARM)
@pytest.mark.parametrize("mode", MODES)
def test_warm_start_repeated_problem_is_cheaper(mode, warm):
    """The same problem solved again (SQP run to its tolerance): far fewer ADMM iterations
    warm than cold, and the same solution."""
    _, warm_plan, cold = _pair(mode, warm, 10, 0.0)
    assert warm_plan.osqp_iterations < cold.osqp_iterations
    np.testing.assert_allclose(warm_plan.footholds, cold.footholds, atol=1e-3)
    np.testing.assert_allclose(warm_plan.forces[0], cold.forces[0], atol=0.1)


@pytest.mark.parametrize("warm", WARM)
def test_warm_start_rti_constraint_mode_is_cheaper(warm):
    """Real-time iteration, hard friction rows, next cycle's x0 nudged: fewer ADMM
    iterations warm. (In penalty mode the QP has equality rows only and ADMM needs two
    termination checks, 50 iterations, from any start: warm and cold tie there.)"""
    _, warm_plan, cold = _pair("constraint", warm, 1, 1e-3)
    assert warm_plan.osqp_iterations < cold.osqp_iterations


def test_workspaces_cached_per_gait_pattern():
    mpc = FootstepMPC(MPCParams())
    prob = rest_problem((0.3, 0.0, 0.0))
    phases = all_phases()[:3]
    for G in phases + phases:
        mpc.solve(prob["x0"], prob["feet"], G, prob["x_ref"], prob["shoulders"])
    assert len(mpc._patterns) == 3
    before = {k: (v, v.solver) for k, v in mpc._patterns.items()}
    mpc.solve(prob["x0"], prob["feet"], phases[1], prob["x_ref"], prob["shoulders"])
    key = np.ascontiguousarray(phases[1], dtype=np.int64).tobytes()
    assert mpc._patterns[key] is before[key][0] and mpc._patterns[key].solver is before[key][1]


# ---------------------------------------------------------------------------------------
# fallback on a failed QP (docs/formulation.md §5)
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", MODES)
def test_forced_failure_cold_fallback(mode):
    params = MPCParams(friction=mode, max_osqp_iter=1, eps_abs=1e-12, eps_rel=1e-12)
    mpc = FootstepMPC(params)
    prob = rest_problem((0.3, 0.0, 0.0))
    plan = mpc.solve(prob["x0"], prob["feet"], prob["gait"], prob["x_ref"], prob["shoulders"],
                     max_iterations=3)
    assert plan.fallback is True
    assert plan.status.startswith("cold fallback")
    assert not plan.converged
    assert mpc.stats["failures"] == 1 and mpc.stats["solves"] == 1
    assert plan.states.shape == (17, 12) and plan.forces.shape == (16, 4, 3)
    assert plan.footholds.shape == (1, 4, 2)
    np.testing.assert_array_equal(plan.states[0], prob["x0"])
    assert np.all(np.isfinite(plan.states)) and np.all(np.isfinite(plan.forces))
    assert np.all(plan.forces[~plan.contacts] == 0.0)
    plan2 = mpc.solve(prob["x0"], prob["feet"], prob["gait"], prob["x_ref"], prob["shoulders"])
    assert plan2.fallback and mpc.stats["failures"] == 2


def _break_osqp(monkeypatch, how):
    """Make every OSQP solve fail: status 'maximum iterations reached', or NaN solution."""
    import mpc.footstep_mpc as fm

    real_solve = fm._Pattern.solve

    def broken(self):
        x, y, info = real_solve(self)
        if how == "status":
            return x, y, osqp_info_copy(info, status_val=osqp.SolverStatus.OSQP_MAX_ITER_REACHED,
                                    status="maximum iterations reached (forced)")
        return np.full_like(x, np.nan), y, info

    monkeypatch.setattr(fm._Pattern, "solve", broken)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("how", ["status", "nan"])
def test_forced_failure_falls_back_to_shifted_plan(monkeypatch, mode, how):
    mpc = FootstepMPC(MPCParams(friction=mode))
    prob = rest_problem((0.3, 0.1, 0.0))
    prev = mpc.solve(prob["x0"], prob["feet"], prob["gait"], prob["x_ref"], prob["shoulders"],
                     max_iterations=3)
    assert not prev.fallback
    _break_osqp(monkeypatch, how)
    nxt = _nudged(prob, 1e-2)
    plan = mpc.solve(nxt["x0"], nxt["feet"], nxt["gait"], nxt["x_ref"], nxt["shoulders"],
                     max_iterations=3)                       # never raises
    assert plan.fallback is True
    assert plan.status.startswith("fallback") and not plan.status.startswith("cold")
    assert not plan.converged
    assert mpc.stats["failures"] == 1 and mpc.stats["solves"] == 2
    # the previous plan shifted by one node, starting from the new x0
    np.testing.assert_array_equal(plan.states[0], nxt["x0"])
    np.testing.assert_allclose(plan.states[1:-1], prev.states[2:])
    np.testing.assert_allclose(plan.forces[:-1], prev.forces[1:] * plan.contacts[:-1, :, None])
    assert np.all(plan.forces[~plan.contacts] == 0.0)
    # back to normal once OSQP works again
    monkeypatch.undo()
    again = mpc.solve(nxt["x0"], nxt["feet"], nxt["gait"], nxt["x_ref"], nxt["shoulders"])
    assert not again.fallback and mpc.stats["failures"] == 1


# ---------------------------------------------------------------------------------------
# input validation
# ---------------------------------------------------------------------------------------
BAD_INPUTS = [
    ("x0", np.zeros(11)),
    ("x0", np.full(12, np.nan)),
    ("feet", np.zeros((4, 3))),
    ("feet", np.full((4, 2), np.inf)),
    ("gait", np.array([[8, 1, 0, 0, 2], [8, 0, 1, 1, 0]])),       # contact flag 2
    ("gait", np.array([[0, 1, 0, 0, 1], [16, 0, 1, 1, 0]])),      # row of 0 nodes
    ("gait", np.array([[8, 1, 0, 0], [8, 0, 1, 1]])),             # 4 columns
    ("gait", np.array([8, 1, 0, 0, 1])),                          # 1-D
    ("gait", np.array([[8, 1, 0, 0, 1], [8, 0, 1, -1, 0]])),      # contact flag -1
    ("x_ref", np.zeros((16, 12))),
    ("x_ref", "nan"),
    ("shoulders", np.zeros((17, 4, 3))),
    ("shoulders", "nan"),
    ("feet_last", np.zeros((2, 4))),
    ("feet_last", np.full((4, 2), np.nan)),
    ("max_iterations", 0),
]


@pytest.mark.parametrize("arg,value", BAD_INPUTS,
                         ids=[f"{a}-{i}" for i, (a, _) in enumerate(BAD_INPUTS)])
def test_bad_inputs_raise_value_error_naming_argument(arg, value):
    prob = rest_problem()
    kwargs = dict(x0=prob["x0"], feet=prob["feet"], gait=prob["gait"], x_ref=prob["x_ref"],
                  shoulders=prob["shoulders"])
    if isinstance(value, str) and value == "nan":
        value = kwargs[arg].copy()
        value.flat[3] = np.nan
    kwargs[arg] = value
    with pytest.raises(ValueError, match=re.escape(arg)):
        FootstepMPC(MPCParams()).solve(**kwargs)


def test_force_mpc_footholds_missing_or_wrong():
    prob = rest_problem()
    args = (prob["x0"], prob["feet"], prob["gait"], prob["x_ref"], prob["shoulders"])
    mpc = FootstepMPC(MPCParams.force_mpc())
    with pytest.raises(ValueError, match="footholds"):
        mpc.solve(*args)                                        # missing
    with pytest.raises(ValueError, match="footholds"):
        mpc.solve(*args, footholds=np.zeros((2, 4, 2)))         # S = 1 for this gait
    with pytest.raises(ValueError, match="footholds"):
        mpc.solve(*args, footholds=np.zeros((1, 4, 3)))
    with pytest.raises(ValueError, match="footholds"):
        mpc.solve(*args, footholds=np.full((1, 4, 2), np.nan))
    assert mpc.stats["failures"] == 0


BAD_PARAMS = [
    ("dt", 0.0), ("dt", np.nan), ("mass", -1.0), ("mu", 0.0), ("g", 0.0), ("eps_abs", 0.0),
    ("eps_rel", -1e-5), ("fz_min", -1.0), ("fz_max", 0.0), ("w_force", -1.0),
    ("w_friction", -0.5), ("w_step", -1.0), ("w_last", np.nan), ("t_freeze", -0.1),
    ("sqp_tol", -1.0), ("w_state", (1.0,) * 11), ("w_state", (-1.0,) + (1.0,) * 11),
    ("w_state", (np.nan,) * 12), ("w_shoulder", (0.1, 0.2, 0.3)), ("w_shoulder", (-0.1, 0.2)),
    ("inertia", np.eye(2)), ("inertia", [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]),
    ("inertia", -np.eye(3)), ("friction", "cone"), ("max_osqp_iter", 0),
    ("osqp_warm_start", "none"),
]


@pytest.mark.parametrize("field,value", BAD_PARAMS,
                         ids=[f"{f}-{i}" for i, (f, _) in enumerate(BAD_PARAMS)])
def test_params_validation_names_field(field, value):
    with pytest.raises(ValueError, match=re.escape(field)):
        MPCParams(**{field: value})
    with pytest.raises(ValueError, match=re.escape(field)):
        replace(MPCParams(), **{field: value})


def test_params_replace_unknown_field():
    with pytest.raises(TypeError, match="w_foo"):
        replace(MPCParams(), w_foo=1.0)


def test_non_converged_sqp_falls_back_and_is_counted():
    """max_iterations > 1 without convergence: the shifted previous plan, counted; never raises."""
    from mpc.gait import make_gait
    from mpc.references import build_reference

    params = MPCParams(sqp_tol=1e-14, sqp_fallback=True)       # unreachable: never converges
    mpc = FootstepMPC(params)
    x0 = np.zeros(12); x0[2] = 0.216
    x_ref, sh = build_reference(x0[:3], 0.0, (0.3, 0.0, 0.0))
    gait = make_gait("trot")
    first = mpc.solve(x0, sh[0], gait, x_ref, sh, max_iterations=1)   # RTI: no convergence test
    assert not first.fallback
    plan = mpc.solve(x0, sh[0], gait, x_ref, sh, max_iterations=3)
    assert plan.fallback and plan.status.startswith("fallback: SQP not converged")
    assert mpc.stats["not_converged"] == 1 and mpc.stats["failures"] == 1
    np.testing.assert_allclose(plan.forces[:-1], first.forces[1:] * plan.contacts[:-1, :, None])
    kept = FootstepMPC(replace(params, sqp_fallback=False)).solve(x0, sh[0], gait, x_ref, sh, max_iterations=3)
    assert not kept.fallback and not kept.converged


def test_direct_osqp_calls_equal_the_osqp_interface(monkeypatch):
    """``_Pattern.update`` / ``solve`` call OSQP's compiled solver directly (the interface's
    overhead is ≈ 60 µs a cycle) and ``_osqp_setup`` sets it up without the interface's
    checks; through ``osqp.OSQP.setup`` / ``update`` / ``solve`` the same sequence of
    warm-started solves (a nudged problem each time, both friction modes, footstep RTI and
    force MPC) gives bit-identical plans and ADMM iterations."""
    import mpc.footstep_mpc as fm

    def interface_setup(P, q, A, l, u, **settings):
        solver = osqp.OSQP()
        solver.setup(P, q, A, l, u, **settings)
        return solver

    def interface_update(self, q, l, u, Ax, Px=None):
        if self.scaling is not None:
            q, l, u = self._scale_vectors(q, l, u)
            Ax = Ax * self.A_fac
            Px = None if Px is None else Px * self.P_fac
        kwargs = dict(q=q, l=l, u=u, Ax=Ax) if Px is None else dict(q=q, l=l, u=u, Ax=Ax, Px=Px)
        self.solver.update(**kwargs)

    def interface_solve(self):
        res = self.solver.solve(raise_error=False)
        return res.x, res.y, res.info

    def run(optimize, mode):
        planner = FootstepMPC(MPCParams(friction=mode, optimize_footsteps=optimize))
        prob = rest_problem((0.3, 0.1, 0.2))
        plans = []
        for k in range(6):
            prob = _nudged(prob, 0.01 * (k + 1))
            holds = None if optimize else np.broadcast_to(prob["feet"], (len(gait_structure(prob["gait"])[1]), 4, 2))
            plans.append(planner.solve(prob["x0"], prob["feet"], prob["gait"], prob["x_ref"],
                                       prob["shoulders"], footholds=holds))
        return plans

    for optimize in (True, False):
        for mode in MODES:
            direct = run(optimize, mode)
            with monkeypatch.context() as m:
                m.setattr(fm._Pattern, "update", interface_update)
                m.setattr(fm._Pattern, "solve", interface_solve)
                m.setattr(fm, "_osqp_setup", interface_setup)
                via_interface = run(optimize, mode)
            for a, b in zip(direct, via_interface):
                assert a.osqp_iterations == b.osqp_iterations > 0
                np.testing.assert_array_equal(a.forces, b.forces)
                np.testing.assert_array_equal(a.states, b.states)
                np.testing.assert_array_equal(a.footholds, b.footholds)


def test_new_planner_copies_pristine_patterns(monkeypatch):
    """A planner with the parameters of an earlier one copies its patterns from the shared
    templates (no workspace, nothing of the earlier planner's solves): its plans are
    bit-identical to those of a planner that builds every pattern itself."""
    import mpc.footstep_mpc as fm

    def sequence():
        mpc = FootstepMPC(MPCParams())
        prob = rest_problem((0.3, 0.1, 0.2))
        plans = []
        for k, G in enumerate(all_phases()[:3] * 2):
            prob = _nudged(prob, 0.01 * (k + 1))
            plans.append(mpc.solve(prob["x0"], prob["feet"], G, prob["x_ref"], prob["shoulders"]))
        return mpc, plans

    first, _ = sequence()                        # fills the templates, then solves on copies
    second, copied = sequence()
    assert all(a is not b and a.solver is not b.solver and a.A_vals is not b.A_vals
               for a, b in zip(first._patterns.values(), second._patterns.values()))
    monkeypatch.setattr(fm, "_TEMPLATES", {})
    monkeypatch.setattr(fm, "_new_pattern", lambda params, gait, rows: fm._Pattern(params, gait, rows))
    _, built = sequence()
    for a, b in zip(copied, built):
        assert a.osqp_iterations == b.osqp_iterations > 0
        np.testing.assert_array_equal(a.forces, b.forces)
        np.testing.assert_array_equal(a.footholds, b.footholds)
