"""Solo12Sim: model files, lifetime, argument checks, standing, contacts and pushes."""

from __future__ import annotations

import math
import os

import numpy as np
import pybullet as p
import pytest

from envs.robot_model import (
    ACTUATED_JOINTS,
    FOOT_LINKS,
    FOOT_NAMES,
    FOOT_RADIUS,
    STANDING_BASE_HEIGHT,
    STANDING_Q,
    TOTAL_MASS,
    lean_urdf_path,
    standing_base_height,
    stock_urdf_path,
)
from envs.sim import STATE_SIZE, STATE_SLICES, Contacts, SimState, Solo12Sim


def _pd(state: SimState) -> np.ndarray:
    """Standing joint PD of the spec: Kp 5, Kd 0.25, clipped at ±3 N·m."""
    return np.clip(5.0 * (STANDING_Q - state.q) - 0.25 * state.dq, -3.0, 3.0)


def _run_pd(sim: Solo12Sim, steps: int) -> SimState:
    for _ in range(steps):
        sim.step(_pd(sim.state()))
    return sim.state()


@pytest.fixture(scope="module")
def sim():
    with Solo12Sim() as s:
        yield s


# --------------------------------------------------------------------------- model files
def test_constants():
    assert ACTUATED_JOINTS == [0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14]
    assert FOOT_LINKS == [3, 7, 11, 15]
    assert FOOT_NAMES == ("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT")
    assert STANDING_Q.shape == (12,) and not STANDING_Q.flags.writeable
    assert TOTAL_MASS == pytest.approx(2.5, abs=1e-3)
    assert STANDING_BASE_HEIGHT == pytest.approx(0.24, abs=1e-3)
    assert standing_base_height("mesh") < STANDING_BASE_HEIGHT  # mesh foot r ≈ 0.016
    with pytest.raises(ValueError, match="collision"):
        standing_base_height("foo")


def test_lean_urdf_is_self_contained_and_loads():
    path = lean_urdf_path()
    assert os.path.isfile(path) and path != stock_urdf_path()
    assert lean_urdf_path() == path  # cached
    text = open(path, encoding="utf-8").read()
    assert "package://" not in text
    assert "<mesh" in text  # visuals are kept (absolute paths) ...
    assert text.count("<sphere") == 4 and text.count("<collision>") == 17  # ... collisions not
    for line in text.splitlines():
        if "filename=" in line:
            assert os.path.isfile(line.split('filename="')[1].split('"')[0])
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(path, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
        assert p.getNumJoints(body, physicsClientId=cid) == 16
        for link in FOOT_LINKS:
            shape = p.getCollisionShapeData(body, link, physicsClientId=cid)[0]
            assert shape[2] == p.GEOM_SPHERE and shape[3][0] == pytest.approx(FOOT_RADIUS)
        for link in [-1] + [i for i in range(16) if i not in FOOT_LINKS]:
            assert p.getCollisionShapeData(body, link, physicsClientId=cid)[0][2] == p.GEOM_BOX
    finally:
        p.disconnect(physicsClientId=cid)


# --------------------------------------------------------------------------- lifetime
def test_close_is_clean_and_idempotent():
    s = Solo12Sim()
    cid = s.client
    assert p.getConnectionInfo(cid)["isConnected"] == 1
    s.close()
    s.close()
    assert s.client == -1
    assert p.getConnectionInfo(cid)["isConnected"] == 0
    with pytest.raises(RuntimeError, match="closed"):
        s.step(np.zeros(12))
    with pytest.raises(RuntimeError, match="closed"):
        s.state()
    with Solo12Sim() as s2:
        cid2 = s2.client
        assert p.getConnectionInfo(cid2)["isConnected"] == 1
    assert p.getConnectionInfo(cid2)["isConnected"] == 0
    s3 = Solo12Sim()
    cid3 = s3.client
    del s3  # __del__ disconnects
    assert p.getConnectionInfo(cid3)["isConnected"] == 0


def test_two_instances_are_independent():
    with Solo12Sim() as a, Solo12Sim() as b:
        assert a.client != b.client
        tau = np.full(12, 100.0)  # clipped to ±2.7 in a ...
        for _ in range(100):
            a.step(tau)
            b.step(np.full(12, 2.7))  # ... so both see the same torques
        np.testing.assert_allclose(a.state().q, b.state().q, atol=1e-9)
        a.apply_push([3.0, 0.0])
        a.step(np.zeros(12))
        b.step(np.zeros(12))
        assert a.state().base_lin_vel[0] - b.state().base_lin_vel[0] > 0.5
        b.reset()
        assert a.state().t == pytest.approx(0.101) and b.state().t == 0.0


# --------------------------------------------------------------------------- arguments
@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(friction=0.0), "friction"),
        (dict(friction=-1.0), "friction"),
        (dict(friction=math.nan), "friction"),
        (dict(friction=5.5), "friction"),
        (dict(friction="slippery"), "friction"),
        (dict(torque_limit=0.0), "torque_limit"),
        (dict(torque_limit=math.inf), "torque_limit"),
        (dict(added_mass=-0.1), "added_mass"),
        (dict(added_mass=6.0), "added_mass"),
        (dict(collision="convex"), "collision"),
        (dict(ground="ice"), "ground"),
        (dict(dt=0.0), "dt"),
        (dict(dt=0.1), "dt"),
    ],
)
def test_bad_constructor_arguments(kwargs, field):
    with pytest.raises(ValueError, match=field):
        Solo12Sim(**kwargs)


def test_step_applies_torques_clipped_to_the_limit():
    """Torques beyond ±torque_limit act as the limit: two sims, one given 10× the limit and
    one the limit itself, stay bit-identical; a list is accepted like an array."""
    with Solo12Sim(torque_limit=2.0) as a, Solo12Sim(torque_limit=2.0) as b:
        a.reset(), b.reset()
        sign = np.tile([1.0, -1.0, 1.0], 4)
        for _ in range(20):
            a.step(20.0 * sign)
            b.step((2.0 * sign).tolist())
        sa, sb = a.state(), b.state()
        np.testing.assert_array_equal(sa.q, sb.q)
        np.testing.assert_array_equal(sa.dq, sb.dq)
        assert np.abs(sa.q - b.reset().q).max() > 1e-3   # the torques did move the joints


def test_bad_call_arguments(sim):
    with pytest.raises(ValueError, match="impulse"):
        sim.apply_push([math.nan, 0.0])
    with pytest.raises(ValueError, match="impulse"):
        sim.apply_push([25.0, 0.0])
    with pytest.raises(ValueError, match="impulse"):
        sim.apply_push([1.0])
    with pytest.raises(ValueError, match="friction"):
        sim.set_friction(0.0)
    with pytest.raises(ValueError, match="tau"):
        sim.step(np.zeros(11))
    with pytest.raises(ValueError, match="tau"):
        sim.step(np.full(12, math.nan))
    for bad in (np.zeros((1, 12)), np.zeros((4, 3)), [0.0] * 13):
        with pytest.raises(ValueError, match=r"tau must have shape \(12,\)"):
            sim.step(bad)
    for i in (0, 5, 11):                               # a NaN anywhere, beside in-range values
        tau = np.zeros(12)
        tau[i] = math.nan
        with pytest.raises(ValueError, match="tau must be finite"):
            sim.step(tau)
    with pytest.raises(ValueError, match="base_quat"):
        sim.reset(base_quat=(0, 0, 0, 0))
    with pytest.raises(ValueError, match="q"):
        sim.reset(q=np.zeros(3))


def test_friction_and_added_mass_are_applied():
    with Solo12Sim(friction=0.6, added_mass=1.0) as s:
        assert p.getDynamicsInfo(s.plane, -1, physicsClientId=s.client)[1] == pytest.approx(0.6)
        s.set_friction(1.2)
        assert s.friction == 1.2
        assert p.getDynamicsInfo(s.plane, -1, physicsClientId=s.client)[1] == pytest.approx(1.2)
        assert s.total_mass == pytest.approx(TOTAL_MASS + 1.0)


# --------------------------------------------------------------------------- physics
def test_reset_puts_feet_on_ground(sim):
    st = sim.reset()
    assert st.base_pos[2] == pytest.approx(STANDING_BASE_HEIGHT)
    np.testing.assert_allclose(st.q, STANDING_Q)
    np.testing.assert_allclose(st.base_quat, [0, 0, 0, 1])
    feet = sim.foot_positions()
    np.testing.assert_allclose(feet[:, 2], FOOT_RADIUS, atol=1e-6)
    np.testing.assert_allclose(np.abs(feet[:, :2]), [[0.1946, 0.14695]] * 4, atol=1e-6)
    assert st.t == 0.0 and st.dq.shape == (12,) and st.base_lin_vel.shape == (3,)


def test_reset_sets_velocities(sim):
    st = sim.reset(base_pos=(0, 0, 1), base_lin_vel=(0.1, 0.2, 0.3), base_ang_vel=(0.4, 0.5, 0.6), dq=np.arange(12.0))
    np.testing.assert_allclose(st.base_lin_vel, [0.1, 0.2, 0.3], atol=1e-9)
    np.testing.assert_allclose(st.base_ang_vel, [0.4, 0.5, 0.6], atol=1e-9)
    np.testing.assert_allclose(st.dq, np.arange(12.0), atol=1e-9)


def test_state_layout_holds_what_pybullet_reports(sim):
    """STATE_SLICES (the compiled module's layout) tiles the state vector, and each slice
    holds what PyBullet's own getters report for that part."""
    spans = sorted((sl.start, sl.stop) for sl in STATE_SLICES.values())
    assert spans[0][0] == 0 and spans[-1][1] == STATE_SIZE == 37
    assert all(stop == start for (_, stop), (start, _) in zip(spans, spans[1:]))
    quat = np.array([0.1, -0.2, 0.3, 0.9]) / np.linalg.norm([0.1, -0.2, 0.3, 0.9])
    q = STANDING_Q + np.linspace(-0.1, 0.1, 12)
    st = sim.reset(base_pos=(0.1, 0.2, 1.0), base_quat=quat, q=q, dq=np.arange(12.0),
                   base_lin_vel=(0.1, 0.2, 0.3), base_ang_vel=(0.4, 0.5, 0.6))
    pos, orn = p.getBasePositionAndOrientation(sim.robot, physicsClientId=sim.client)
    lin, ang = p.getBaseVelocity(sim.robot, physicsClientId=sim.client)
    joints = p.getJointStates(sim.robot, ACTUATED_JOINTS, physicsClientId=sim.client)
    reported = {"base_pos": pos, "base_quat": orn, "base_lin_vel": lin, "base_ang_vel": ang,
                "q": [j[0] for j in joints], "dq": [j[1] for j in joints]}
    assert set(STATE_SLICES) == set(reported)
    for name, value in reported.items():
        np.testing.assert_array_equal(st.vector[STATE_SLICES[name]], value, err_msg=name)
        np.testing.assert_array_equal(getattr(st, name), value, err_msg=name)
    np.testing.assert_allclose(st.base_quat, quat, atol=1e-9)
    np.testing.assert_allclose(st.q, q, atol=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("collision, ground", [("lean", "plane"), ("mesh", "plane"), ("mesh", "stock")])
def test_standing_pd_holds_height_with_feet_only(collision, ground):
    with Solo12Sim(collision=collision, ground=ground) as s:
        zs = []
        for _ in range(2000):  # 2 s
            s.step(_pd(s.state()))
            zs.append(s.state().base_pos[2])
        zs = np.array(zs)
        assert np.all((zs > 0.20) & (zs < 0.26)), (zs.min(), zs.max())
        assert zs[-1] == pytest.approx(0.228, abs=0.005)  # spec: z ≈ 0.228
        c = s.contacts()
        assert isinstance(c, Contacts)
        assert c.foot_contact.tolist() == [True] * 4
        assert not c.body_contact
        assert c.foot_force.sum() == pytest.approx(s.total_mass * 9.81, rel=0.02)


def test_body_contact_when_lying_on_back(sim):
    sim.reset(base_pos=(0, 0, 0.1), base_quat=(1, 0, 0, 0))  # upside down, legs up
    for _ in range(200):
        sim.step(np.zeros(12))
    c = sim.contacts()
    assert c.body_contact
    assert not c.foot_contact.any()
    assert sim.body_contact()
    assert "base_link" in sim.touching_links()
    from envs.termination import fall_cause
    st = sim.state()
    assert fall_cause(sim, np.array([0.0, 0.0, 0.2]), np.array([0.0, 0.0, 0.0, 1.0])).startswith("contact:")


@pytest.mark.parametrize("impulse", [(1.5, 0.0), (0.0, -2.5), (2.0, 1.0, 0.0)])
def test_push_changes_velocity_by_impulse_over_mass(sim, impulse):
    """In flight (no ground forces) with the PD holding the legs: horizontal momentum is
    exactly impulse; the base alone jumps ~20 % more in the first step (the legs lag) and
    settles to the whole-robot value within a few tens of ms."""
    sim.reset(base_pos=(0, 0, 1.0))
    _run_pd(sim, 5)
    v0 = sim.state().base_lin_vel.copy()
    sim.apply_push(impulse)
    after = _run_pd(sim, 30)
    expected = np.asarray(impulse, dtype=float)[:2] / sim.total_mass
    dv = after.base_lin_vel[:2] - v0[:2]
    np.testing.assert_allclose(dv, expected, atol=0.1 * np.abs(expected).max())
    # Whole-robot momentum: Σ m_i v_i over all links (+ base) changed by exactly the impulse.
    cid, robot = sim.client, sim.robot
    links = p.getLinkStates(robot, list(range(16)), computeLinkVelocity=1, physicsClientId=cid)
    masses = [p.getDynamicsInfo(robot, i, physicsClientId=cid)[0] for i in range(-1, 16)]
    vels = np.array([after.base_lin_vel] + [ls[6] for ls in links])
    momentum = (np.array(masses)[:, None] * vels).sum(axis=0)[:2]
    np.testing.assert_allclose(momentum / sim.total_mass - v0[:2], expected, atol=0.02 * np.abs(expected).max())


def test_push_lasts_one_step_only(sim):
    sim.reset(base_pos=(0, 0, 1.0))
    sim.apply_push([2.0, 0.0])
    sim.step(np.zeros(12))
    v1 = sim.state().base_lin_vel[0]
    sim.step(np.zeros(12))
    v2 = sim.state().base_lin_vel[0]
    assert v1 > 0.5 and abs(v2 - v1) < 0.2 * v1  # no second kick


def test_render_returns_rgb(sim):
    sim.reset()
    img = sim.render(64, 48)
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8
    assert img.std() > 1.0  # not a blank frame


def test_only_feet_reach_the_ground_in_walking_postures(sim):
    """Lean shapes: with the lowest foot sphere touching the ground, every other link
    keeps clear of it over walking-like postures (standing ± 0.3/0.5/0.5 rad, tilt ± 0.15)."""
    rng = np.random.default_rng(7)
    cid = sim.client
    worst = np.inf
    for _ in range(100):
        q = np.asarray(STANDING_Q) + rng.uniform(-1.0, 1.0, 12) * np.tile([0.3, 0.5, 0.5], 4)
        quat = p.getQuaternionFromEuler([*rng.uniform(-0.15, 0.15, 2), 0.0])
        sim.reset(base_pos=(0, 0, 1.0), base_quat=quat, q=q)
        drop = sim.foot_positions()[:, 2].min() - FOOT_RADIUS
        sim.reset(base_pos=(0, 0, 1.0 - drop), base_quat=quat, q=q)
        for link in [-1] + [i for i in range(16) if i not in FOOT_LINKS]:
            pts = p.getClosestPoints(sim.robot, sim.plane, 1.0, linkIndexA=link, physicsClientId=cid)
            worst = min(worst, min(pt[8] for pt in pts))
    assert worst > 0.0, worst


@pytest.mark.parametrize("collision", ["lean", "mesh"])
def test_reset_drops_stale_contact_points(collision):
    """PyBullet keeps old contact manifolds across teleports; reset() must clear them, or
    every reset of a standing robot adds points (slower, different contact solve)."""
    with Solo12Sim(collision=collision) as s:
        counts = []
        for _ in range(3):
            s.reset()
            _run_pd(s, 100)
            counts.append(len(p.getContactPoints(s.robot, s.plane, physicsClientId=s.client)))
        assert counts[0] == counts[1] == counts[2], counts
        if collision == "lean":
            assert counts[0] == 4  # one point per foot sphere


def test_reset_is_deterministic():
    with Solo12Sim() as s:
        runs = []
        for _ in range(2):
            s.reset()
            s.apply_push([1.0, 0.5])
            runs.append(_run_pd(s, 300).base_pos)
        np.testing.assert_allclose(runs[0], runs[1], atol=1e-12)


def test_fall_cause_names_the_reason(sim):
    from envs.termination import fall_cause

    st = sim.reset()
    assert fall_cause(sim, st.base_pos, st.base_quat) is None
    assert fall_cause(sim, np.array([0.0, 0.0, 0.1]), st.base_quat) == "height"
    roll = np.array([np.sin(0.35), 0.0, 0.0, np.cos(0.35)])     # 0.7 rad about x
    pitch = np.array([0.0, np.sin(0.35), 0.0, np.cos(0.35)])
    assert fall_cause(sim, st.base_pos, roll) == "roll"
    assert fall_cause(sim, st.base_pos, pitch) == "pitch"
