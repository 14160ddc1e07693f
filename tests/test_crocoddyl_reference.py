"""Tests of the crocoddyl cross-check of the footstep MPC (``tests/oracles/crocoddyl_reference.py``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

crocoddyl = pytest.importorskip("crocoddyl")

from mpc.params import MPCParams  # noqa: E402
from tests.oracles.crocoddyl_reference import (  # noqa: E402
    DynamicNodeModel,
    StepNodeModel,
    TerminalNodeModel,
    build_problem,
    parse_gait,
    reduced_gradient,
    solve_reference,
    total_cost,
)

OFFSETS = np.array([[0.1946, 0.147], [0.1946, -0.147], [-0.1946, 0.147], [-0.1946, -0.147]])
TROT = np.array([[8, 1, 0, 0, 1], [8, 0, 1, 1, 0]])
TROT_DS = np.array([[1, 1, 1, 1, 1], [7, 1, 0, 0, 1], [1, 1, 1, 1, 1], [7, 0, 1, 1, 0]])
HEIGHT = 0.216


def _rz2(psi):
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s], [s, c]])


def _rz3(psi):
    R = np.eye(3)
    R[:2, :2] = _rz2(psi)
    return R


def make_reference(x0, v_world, wz, N, dt=0.02, height=HEIGHT):
    """Constant world-velocity command: p_k = p0 + v k dt, ψ_k = ψ0 + wz k dt,
    shoulders = p_k,xy + R_z(ψ_k) · standing offsets."""
    x_ref = np.zeros((N + 1, 12))
    shoulders = np.zeros((N + 1, 4, 2))
    for k in range(N + 1):
        x_ref[k, :2] = x0[:2] + np.asarray(v_world[:2]) * k * dt
        x_ref[k, 2] = height
        x_ref[k, 5] = x0[5] + wz * k * dt
        x_ref[k, 6:8] = v_world[:2]
        x_ref[k, 11] = wz
        shoulders[k] = x_ref[k, :2] + OFFSETS @ _rz2(x_ref[k, 5]).T
    return x_ref, shoulders


@pytest.fixture(scope="module")
def params():
    return MPCParams()


# ---------------------------------------------------------------------------------------
# finite differences
# ---------------------------------------------------------------------------------------
def _fd(fun, z, eps):
    f0 = np.atleast_1d(fun(z))
    J = np.zeros((f0.size, z.size))
    for j in range(z.size):
        dz = np.zeros_like(z)
        dz[j] = eps
        J[:, j] = (np.atleast_1d(fun(z + dz)) - np.atleast_1d(fun(z - dz))) / (2 * eps)
    return J


def _random_state(rng):
    x = np.zeros(20)
    x[0:3] = rng.normal(0, 0.1, 3) + [0, 0, HEIGHT]
    x[3:6] = rng.normal(0, 0.3, 3)
    x[6:9] = rng.normal(0, 0.5, 3)
    x[9:12] = rng.normal(0, 1.0, 3)
    x[12:20] = (OFFSETS + rng.normal(0, 0.05, (4, 2))).reshape(-1)
    return x


def _random_forces(rng, ns):
    f = np.zeros((ns, 3))
    f[:, :2] = rng.normal(0, 8.0, (ns, 2))
    f[:, 2] = rng.uniform(-3.0, 30.0, ns)       # crosses fz_min = 0 and fz_max = 25
    return f.reshape(-1)


def _active_set(model, u):
    if model.nu == 0 or not isinstance(model, DynamicNodeModel):
        return ()
    h = u.reshape(-1, 3) @ model.C.T - model.b
    return tuple((h > 0).reshape(-1))


def _check_derivatives(model, x, u, rel=1e-6):
    data = model.createData()

    def step(xx, uu):
        model.calc(data, xx, uu)
        return np.array(data.xnext), float(data.cost)

    def grads(xx, uu):
        model.calc(data, xx, uu)
        model.calcDiff(data, xx, uu)
        return np.array(data.Lx), np.array(data.Lu)

    model.calc(data, x, u)
    model.calcDiff(data, x, u)
    Fx, Fu = np.array(data.Fx), np.array(data.Fu)
    Lx, Lu = np.array(data.Lx), np.array(data.Lu)
    Lxx, Luu, Lxu = np.array(data.Lxx), np.array(data.Luu), np.array(data.Lxu)

    eps = 1e-6
    Fx_fd = _fd(lambda z: step(z, u)[0], x, eps)
    Lx_fd = _fd(lambda z: step(z, u)[1], x, eps)[0]
    np.testing.assert_allclose(Fx, Fx_fd, rtol=rel, atol=rel * max(1.0, np.abs(Fx).max()))
    np.testing.assert_allclose(Lx, Lx_fd, rtol=rel, atol=rel * max(1.0, np.abs(Lx).max()))
    # Hessians: FD of the analytical gradient (exact inside a fixed friction active set)
    Lxx_fd = _fd(lambda z: grads(z, u)[0], x, eps)
    np.testing.assert_allclose(Lxx, Lxx_fd, rtol=rel, atol=1e-6)
    if model.nu:
        uvec = np.asarray(u, dtype=float)
        for sgn in (-1, 1):   # the FD stencil must not change the friction active set
            assert _active_set(model, uvec + sgn * eps) == _active_set(model, uvec)
        Fu_fd = _fd(lambda z: step(x, z)[0], uvec, eps)
        Lu_fd = _fd(lambda z: step(x, z)[1], uvec, eps)[0]
        np.testing.assert_allclose(Fu, Fu_fd, rtol=rel, atol=rel * max(1.0, np.abs(Fu).max()))
        np.testing.assert_allclose(Lu, Lu_fd, rtol=rel, atol=rel * max(1.0, np.abs(Lu).max()))
        Luu_fd = _fd(lambda z: grads(x, z)[1], uvec, eps)
        Lxu_fd = _fd(lambda z: grads(x, z)[0], uvec, eps)      # ∂Lx/∂u
        np.testing.assert_allclose(Luu, Luu_fd, rtol=rel, atol=1e-6)
        np.testing.assert_allclose(Lxu, Lxu_fd, rtol=rel, atol=1e-6)
    else:
        assert Fu.size == 0 and Lu.size == 0


CONTACT_SETS = [
    (1, 1, 1, 1), (1, 0, 0, 1), (0, 1, 1, 0), (1, 0, 0, 0), (0, 1, 1, 1), (0, 0, 0, 0),
]


@pytest.mark.parametrize("contacts", CONTACT_SETS)
@pytest.mark.parametrize("freeze", [False, True])
def test_dynamic_node_derivatives(params, contacts, freeze):
    rng = np.random.default_rng(hash((contacts, freeze)) % 2**32)
    for _ in range(3):
        x_ref = _random_state(rng)[:12]
        shoulders = OFFSETS + rng.normal(0, 0.05, (4, 2))
        kwargs = {}
        if freeze:
            kwargs = dict(feet_last=OFFSETS + rng.normal(0, 0.05, (4, 2)),
                          last_mask=np.array([0, 1, 1, 0], dtype=bool))
        model = DynamicNodeModel(params, np.array(contacts, dtype=bool), x_ref, shoulders,
                                 rng.uniform(-np.pi, np.pi), **kwargs)
        x = _random_state(rng)
        u = _random_forces(rng, int(sum(contacts)))
        _check_derivatives(model, x, u)


@pytest.mark.parametrize("landing", [(0, 1, 1, 0), (1, 0, 0, 1), (1, 0, 0, 0), (1, 1, 1, 1)])
def test_step_node_derivatives(params, landing):
    rng = np.random.default_rng(sum(landing) + 7 * landing[0])
    for _ in range(3):
        model = StepNodeModel(params, np.array(landing, dtype=bool), _random_state(rng)[:12],
                              OFFSETS + rng.normal(0, 0.05, (4, 2)))
        x = _random_state(rng)
        u = rng.normal(0, 0.05, 2 * sum(landing))
        _check_derivatives(model, x, u)


def test_terminal_node_derivatives(params):
    rng = np.random.default_rng(3)
    model = TerminalNodeModel(params, _random_state(rng)[:12])
    _check_derivatives(model, _random_state(rng), np.zeros(0))


# ---------------------------------------------------------------------------------------
# hand computation of the formulas of docs/formulation.md §3
# ---------------------------------------------------------------------------------------
def test_dynamic_node_matches_spec_formulas(params):
    rng = np.random.default_rng(11)
    p_ = replace(params, foot_z=0.013)      # non-zero foot height exercises the lever arm z
    contacts = np.array([1, 0, 1, 1], dtype=bool)
    x_ref = _random_state(rng)[:12]
    shoulders = OFFSETS + rng.normal(0, 0.05, (4, 2))
    feet_last = OFFSETS + rng.normal(0, 0.05, (4, 2))
    last_mask = np.array([1, 0, 0, 1], dtype=bool)
    psi = 0.7
    model = DynamicNodeModel(p_, contacts, x_ref, shoulders, psi, feet_last, last_mask)
    data = model.createData()
    x = _random_state(rng)
    F = np.array([[3.0, -1.0, 8.0], [20.0, 2.0, 10.0], [0.5, 0.3, 27.0]])  # 2nd violates μ, 3rd fz_max
    model.calc(data, x, F.reshape(-1))

    dt, m = p_.dt, p_.mass
    p, th, v, w = x[0:3], x[3:6], x[6:9], x[9:12]
    P = x[12:20].reshape(4, 2)
    Rz = _rz3(psi)
    Iw = Rz @ p_.inertia_matrix @ Rz.T
    tau = np.zeros(3)
    fsum = np.zeros(3)
    for j, i in enumerate(np.flatnonzero(contacts)):
        lever = np.array([P[i, 0], P[i, 1], p_.foot_z]) - p
        tau += np.cross(lever, F[j])
        fsum += F[j]
    expected = np.concatenate([
        p + dt * v,
        th + dt * Rz.T @ w,
        v + dt * (fsum / m + np.array([0, 0, -p_.g])),
        w + dt * np.linalg.solve(Iw, tau),
        x[12:20],
    ])
    np.testing.assert_allclose(np.array(data.xnext), expected, rtol=1e-12, atol=1e-14)

    e = x[:12] - x_ref
    c_state = 0.5 * np.sum(p_.w_state_array * e * e)
    c_force = 0.5 * p_.w_force * np.sum(F * F)
    C, b = p_.friction_matrix()
    c_fric = 0.5 * p_.w_friction * sum(np.sum(np.maximum(C @ f - b, 0) ** 2) for f in F)
    assert c_fric > 0
    c_sh = 0.5 * sum(np.sum(np.asarray(p_.w_shoulder) * (P[i] - shoulders[i]) ** 2)
                     for i in np.flatnonzero(contacts))
    c_last = 0.5 * p_.w_last * sum(np.sum((P[i] - feet_last[i]) ** 2) for i in np.flatnonzero(last_mask))
    terms = data.terms
    for name, val in dict(state=c_state, force=c_force, friction=c_fric, shoulder=c_sh,
                          last=c_last, step=0.0).items():
        assert terms[name] == pytest.approx(val, rel=1e-12, abs=1e-15), name
    assert data.cost == pytest.approx(c_state + c_force + c_fric + c_sh + c_last, rel=1e-12)


def test_step_node_matches_spec_formulas(params):
    rng = np.random.default_rng(5)
    landing = np.array([0, 1, 1, 0], dtype=bool)
    x_ref = _random_state(rng)[:12]
    shoulders = OFFSETS + rng.normal(0, 0.05, (4, 2))
    model = StepNodeModel(params, landing, x_ref, shoulders)
    data = model.createData()
    x = _random_state(rng)
    dP = np.array([0.01, -0.02, 0.03, 0.04])
    model.calc(data, x, dP)
    Pn = x[12:20].reshape(4, 2).copy()
    Pn[1] += dP[:2]
    Pn[2] += dP[2:]
    np.testing.assert_allclose(np.array(data.xnext), np.concatenate([x[:12], Pn.reshape(-1)]))
    e = x[:12] - x_ref
    w_sh = np.asarray(params.w_shoulder)
    expected = (0.5 * np.sum(params.w_state_array * e * e) + 0.5 * params.w_step * dP @ dP
                + 0.5 * sum(np.sum(w_sh * (Pn[i] - shoulders[i]) ** 2) for i in (1, 2)))
    assert data.cost == pytest.approx(expected, rel=1e-12)


# ---------------------------------------------------------------------------------------
# problem layout
# ---------------------------------------------------------------------------------------
def test_layout_and_freeze_placement(params):
    x0 = np.zeros(12)
    x0[2] = HEIGHT
    N = 16
    x_ref, shoulders = make_reference(x0, [0.2, 0.0], 0.0, N)
    problem, layout = build_problem(params, x0, OFFSETS, TROT_DS, x_ref, shoulders,
                                    feet_last=OFFSETS)
    kinds = [info.kind for info in layout]
    # row 0 (DS, 1 node); row 1 has no landing feet; step before row 2 (FR, HL land);
    # row 3 has no landing (FL, HR lift) -> exactly one step node
    assert kinds.count("step") == 1 and kinds.count("dynamic") == N and kinds[-1] == "terminal"
    assert problem.T == N + 1
    si = kinds.index("step")
    assert layout[si].k == 8 and layout[si].feet == (False, True, True, False)
    # freeze on the dynamic node right after the first step node, for its landing feet
    assert layout[si + 1].kind == "dynamic" and layout[si + 1].last == (False, True, True, False)
    assert sum(any(info.last) for info in layout) == 1
    models = problem.runningModels
    assert [m.nu for m in models[:3]] == [12, 6, 6]
    assert models[si].nu == 4
    rows = parse_gait(TROT)
    assert [tuple(r[2]) for r in rows] == [(False,) * 4, (False, True, True, False)]


# ---------------------------------------------------------------------------------------
# solves
# ---------------------------------------------------------------------------------------
def test_standing_still(params):
    N = 16
    x0 = np.zeros(12)
    x0[2] = HEIGHT
    x_ref = np.tile(x0, (N + 1, 1))
    shoulders = np.tile(OFFSETS, (N + 1, 1, 1))
    sol = solve_reference(params, x0, OFFSETS.copy(), TROT, x_ref, shoulders)
    assert sol.converged
    assert sol.states.shape == (N + 1, 12)
    assert sol.forces.shape == (N, 4, 3)
    assert sol.footholds.shape == (1, 4, 2)
    np.testing.assert_allclose(sol.footholds[0], OFFSETS, atol=1e-3)
    mg = params.mass * params.g
    assert sol.forces[0, :, 2].sum() == pytest.approx(mg, rel=0.01)
    # swing feet of node 0 (FR, HL) carry no force
    assert np.all(sol.forces[0, [1, 2]] == 0.0)
    cost, terms = total_cost(params, x0, OFFSETS, TROT, x_ref, shoulders,
                             sol.states, sol.forces, sol.footholds)
    assert cost == pytest.approx(sol.cost, rel=1e-12)


@pytest.mark.parametrize("gait,freeze", [(TROT, False), (TROT, True), (TROT_DS, True)])
def test_moving_command_converges(params, gait, freeze):
    rng = np.random.default_rng(42)
    N = int(gait[:, 0].sum())
    x0 = np.zeros(12)
    x0[2] = HEIGHT + 0.01
    x0[3:5] = rng.normal(0, 0.03, 2)
    x0[5] = 0.4
    x0[6:9] = [0.15, 0.05, 0.0]
    x0[9:12] = rng.normal(0, 0.2, 3)
    x_ref, shoulders = make_reference(x0, [0.3, -0.2], 0.5, N)
    feet = shoulders[0] + rng.normal(0, 0.02, (4, 2))
    feet_last = feet + rng.normal(0, 0.01, (4, 2)) if freeze else None
    sol = solve_reference(params, x0, feet, gait, x_ref, shoulders, feet_last=feet_last)
    assert sol.converged and sol.grad_norm < 1e-8
    assert sol.feasibility < 1e-9
    assert (sol.cost_terms["last"] > 0) == freeze
    # stationarity measured independently of crocoddyl's stopping criterion
    problem, _ = build_problem(params, x0, feet, gait, x_ref, shoulders, feet_last)
    problem.calc(sol.xs, sol.us)
    problem.calcDiff(sol.xs, sol.us)
    assert np.abs(reduced_gradient(problem)).max() < 1e-8
    # the reported cost and terms are those of total_cost on the extracted trajectory
    cost, terms = total_cost(params, x0, feet, gait, x_ref, shoulders, sol.states,
                             sol.forces, sol.footholds, feet_last)
    assert cost == pytest.approx(sol.cost, rel=1e-10)
    for key in terms:
        assert terms[key] == pytest.approx(sol.cost_terms[key], rel=1e-9, abs=1e-14)
    # DDP and a perturbed warm start reach the same solution
    sol_ddp = solve_reference(params, x0, feet, gait, x_ref, shoulders, feet_last, solver="ddp")
    xs = [x + rng.normal(0, 0.005, x.size) for x in sol.xs]
    us = [u + rng.normal(0, 0.5, u.size) for u in sol.us]
    sol_warm = solve_reference(params, x0, feet, gait, x_ref, shoulders, feet_last, init=(xs, us))
    for other in (sol_ddp, sol_warm):
        assert other.converged
        assert other.cost == pytest.approx(sol.cost, rel=1e-9)
        np.testing.assert_allclose(other.footholds, sol.footholds, atol=1e-7)
        np.testing.assert_allclose(other.forces, sol.forces, atol=1e-5)
    # forces of swing feet are zero, stance rows of node 0 non-trivial
    c0 = gait[0, 1:].astype(bool)
    assert np.all(sol.forces[0, ~c0] == 0.0) and np.all(sol.forces[0, c0, 2] > 0)


def test_constraint_mode_not_implemented(params):
    x0 = np.zeros(12)
    x0[2] = HEIGHT
    x_ref, shoulders = make_reference(x0, [0.0, 0.0], 0.0, 16)
    with pytest.raises(NotImplementedError):
        build_problem(replace(params, friction="constraint"), x0, OFFSETS, TROT, x_ref, shoulders)
