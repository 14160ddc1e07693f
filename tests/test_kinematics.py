"""The compiled kinematics against pinocchio, PyBullet and finite differences."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from envs import _native
from envs.kinematics import Kinematics, native_model, quat_to_matrix
from envs.robot_model import (
    FOOT_RADIUS,
    STANDING_BASE_HEIGHT,
    STANDING_Q,
    TOTAL_MASS,
    lean_urdf_path,
)
from envs.sim import Solo12Sim


@pytest.fixture(scope="module")
def kin() -> Kinematics:
    return Kinematics()


@pytest.fixture(scope="module")
def sim():
    with Solo12Sim() as s:
        yield s


def _random_state(rng: np.random.Generator) -> dict:
    quat = rng.normal(size=4)
    return dict(
        base_pos=rng.uniform(-1.0, 1.0, 3) + [0.0, 0.0, 1.0],
        base_quat=quat / np.linalg.norm(quat),
        q=rng.uniform(-np.pi, np.pi, 12),
        dq=rng.normal(scale=3.0, size=12),
        base_lin_vel=rng.normal(size=3),
        base_ang_vel=rng.normal(scale=2.0, size=3),
    )


def _pin_rotation(quat_xyzw) -> np.ndarray:
    """The oracle: pinocchio's rotation of a quaternion (its constructor takes w, x, y, z)."""
    x, y, z, w = quat_xyzw
    return pin.Quaternion(w, x, y, z).toRotationMatrix()


def _update(kin: Kinematics, s) -> None:
    kin.update(s.base_pos, s.base_quat, s.q, s.base_lin_vel, s.base_ang_vel, s.dq)


def test_update_equals_pinocchio_at_random_states(kin):
    """Every output equals pinocchio's own algorithms (the reference of the compiled update):
    frame placements and LOCAL_WORLD_ALIGNED frame Jacobians of the feet, generalized
    gravity, CoM, base rotation."""
    model, data = kin.model, kin.model.createData()
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    rng = np.random.default_rng(11)
    for _ in range(100):
        s = _random_state(rng)
        kin.update(s["base_pos"], s["base_quat"], s["q"], s["base_lin_vel"], s["base_ang_vel"], s["dq"])
        cfg = np.concatenate([s["base_pos"], s["base_quat"], s["q"]])
        rot = _pin_rotation(s["base_quat"])
        v = np.concatenate([rot.T @ s["base_lin_vel"], rot.T @ s["base_ang_vel"], s["dq"]])
        pin.computeJointJacobians(model, data, cfg)
        pin.updateFramePlacements(model, data)
        jac = np.array([pin.getFrameJacobian(model, data, f, lwa)[:3] for f in kin.foot_frame_ids])
        np.testing.assert_allclose(kin.foot_pos, [data.oMf[f].translation for f in kin.foot_frame_ids],
                                   rtol=0, atol=1e-14)
        np.testing.assert_allclose(kin.foot_vel, jac @ v, rtol=0, atol=1e-12)
        for leg in range(4):
            np.testing.assert_allclose(kin.leg_jacobians[leg], jac[leg, :, 6 + 3 * leg:9 + 3 * leg],
                                       rtol=0, atol=1e-14)
        np.testing.assert_allclose(kin.gravity, pin.computeGeneralizedGravity(model, data, cfg)[6:],
                                   rtol=0, atol=1e-13)
        np.testing.assert_allclose(kin.com, pin.centerOfMass(model, data, cfg), rtol=0, atol=1e-14)
        np.testing.assert_allclose(kin.rotation, rot, rtol=0, atol=1e-14)
        np.testing.assert_array_equal(kin.base_pos, s["base_pos"])


def test_quat_to_matrix_equals_scipy_and_normalises():
    """The one quaternion formula (compiled) against scipy's Rotation, on unit and on scaled
    quaternions (normalised first); the compiled kernel itself takes a scaled one as given,
    like pinocchio."""
    rng = np.random.default_rng(12)
    for _ in range(50):
        quat = rng.normal(size=4)
        scale = rng.uniform(0.2, 5.0)
        expected = Rotation.from_quat(quat).as_matrix()   # scipy: x, y, z, w, normalised
        np.testing.assert_allclose(quat_to_matrix(scale * quat), expected, rtol=0, atol=1e-14)
        np.testing.assert_allclose(_native.quat_to_matrix(scale * quat), _pin_rotation(scale * quat),
                                   rtol=0, atol=1e-12 * scale ** 2)


@pytest.mark.parametrize(("quat", "message"), [
    ((0.0, 0.0, 0.0, 0.0), "quat_xyzw must be a non-zero quaternion"),
    ((0.0, 0.0, 1.0), r"quat_xyzw must be 4 finite real numbers x, y, z, w, got shape \(3,\)"),
    ((0.0, 0.0, float("nan"), 1.0), "quat_xyzw must be 4 finite real numbers x, y, z, w, with no NaN"),
])
def test_quat_to_matrix_refuses_bad_quaternions(quat, message):
    with pytest.raises(ValueError, match=message):
        quat_to_matrix(quat)
    if len(quat) != 4:
        with pytest.raises(ValueError, match="quat must have 4 values, got 3"):
            _native.quat_to_matrix(np.asarray(quat))


def test_model_of_another_shape_is_refused(kin):
    with pytest.raises(ValueError, match="foot frame FR_FOOT hangs from joint 7, expected 4"):
        native_model(kin.model, kin.foot_frame_ids[1:] + kin.foot_frame_ids[:1])
    s = _random_state(np.random.default_rng(0))
    with pytest.raises(ValueError, match="q must have 12 values, got 11"):
        kin.update(s["base_pos"], s["base_quat"], s["q"][:11], s["base_lin_vel"], s["base_ang_vel"], s["dq"])


def test_feet_match_pybullet_at_random_states(kin, sim):
    rng = np.random.default_rng(0)
    for _ in range(10):
        st = sim.reset(**_random_state(rng))
        _update(kin, st)
        np.testing.assert_allclose(kin.foot_pos, sim.foot_positions(), atol=1e-6)
        np.testing.assert_allclose(kin.foot_vel, sim.foot_velocities(), atol=1e-6)


def test_feet_match_pybullet_after_stepping(kin, sim):
    """Same check on states PyBullet produced itself (contacts, falling), not teleports."""
    sim.reset()
    rng = np.random.default_rng(1)
    for _ in range(50):
        sim.step(rng.normal(scale=1.0, size=12))
    st = sim.state()
    _update(kin, st)
    np.testing.assert_allclose(kin.foot_pos, sim.foot_positions(), atol=1e-6)
    np.testing.assert_allclose(kin.foot_vel, sim.foot_velocities(), atol=1e-6)


def test_leg_jacobians_match_finite_differences(kin):
    rng = np.random.default_rng(2)
    s = _random_state(rng)
    kin.update(s["base_pos"], s["base_quat"], s["q"], np.zeros(3), np.zeros(3), np.zeros(12))
    jac = kin.leg_jacobians.copy()
    assert jac.shape == (4, 3, 3)
    eps = 1e-6
    for j in range(12):
        leg, col = divmod(j, 3)
        qp, qm = s["q"].copy(), s["q"].copy()
        qp[j] += eps
        qm[j] -= eps
        kin.update(s["base_pos"], s["base_quat"], qp, np.zeros(3), np.zeros(3), np.zeros(12))
        fp = kin.foot_pos.copy()
        kin.update(s["base_pos"], s["base_quat"], qm, np.zeros(3), np.zeros(3), np.zeros(12))
        fd = (fp - kin.foot_pos) / (2 * eps)
        np.testing.assert_allclose(fd[leg], jac[leg][:, col], atol=1e-7)
        # A leg's joints move only that leg's foot.
        others = [i for i in range(4) if i != leg]
        np.testing.assert_allclose(fd[others], 0.0, atol=1e-7)


def test_foot_velocity_is_jacobian_times_joint_rates(kin):
    rng = np.random.default_rng(3)
    s = _random_state(rng)
    kin.update(s["base_pos"], s["base_quat"], s["q"], np.zeros(3), np.zeros(3), s["dq"])
    expected = np.einsum("lij,lj->li", kin.leg_jacobians, s["dq"].reshape(4, 3))
    np.testing.assert_allclose(kin.foot_vel, expected, atol=1e-12)


def test_gravity_is_gradient_of_potential_energy(kin):
    """g(q)_j = ∂(m g z_com)/∂q_j: checks sign, magnitude and joint order at once."""
    rng = np.random.default_rng(4)
    s = _random_state(rng)
    zero3, zero12 = np.zeros(3), np.zeros(12)
    kin.update(s["base_pos"], s["base_quat"], s["q"], zero3, zero3, zero12)
    grav = kin.gravity.copy()
    assert grav.shape == (12,)
    eps = 1e-6
    for j in range(12):
        qp, qm = s["q"].copy(), s["q"].copy()
        qp[j] += eps
        qm[j] -= eps
        kin.update(s["base_pos"], s["base_quat"], qp, zero3, zero3, zero12)
        zp = kin.com[2]
        kin.update(s["base_pos"], s["base_quat"], qm, zero3, zero3, zero12)
        dz = (zp - kin.com[2]) / (2 * eps)
        assert grav[j] == pytest.approx(TOTAL_MASS * 9.81 * dz, abs=1e-6)


def test_gravity_standing_upright(kin):
    kin.update([0, 0, STANDING_BASE_HEIGHT], [0, 0, 0, 1], STANDING_Q, np.zeros(3), np.zeros(3), np.zeros(12))
    g = kin.gravity.reshape(4, 3)
    # The legs hang in their sagittal planes, so HAA only carries the small lateral offset
    # of the leg CoMs (≈ 0.4 kg × 2 cm × g ≈ 0.085 N·m); HFE/KFE mirror front/hind.
    assert np.all(np.abs(g[:, 0]) < 0.15)
    # Mirrors up to the URDF's ±1.4e-5 m CoM x offsets of the upper legs.
    np.testing.assert_allclose(g[0], g[1] * [-1, 1, 1], atol=1e-4)  # left/right mirror
    np.testing.assert_allclose(g[0, 1:], -g[2, 1:], atol=1e-4)  # front/hind mirror
    assert np.all(np.abs(g[:, 1:]) > 1e-3)


def test_com_base_frame_helpers_and_constants(kin):
    rng = np.random.default_rng(5)
    s = _random_state(rng)
    kin.update(s["base_pos"], s["base_quat"], s["q"], s["base_lin_vel"], s["base_ang_vel"], s["dq"])
    cfg = np.concatenate([s["base_pos"], s["base_quat"], s["q"]])
    data = kin.model.createData()
    np.testing.assert_allclose(kin.com, pin.centerOfMass(kin.model, data, cfg), atol=1e-12)
    rot = _pin_rotation(s["base_quat"])
    np.testing.assert_allclose(kin.rotation, rot, atol=1e-12)
    np.testing.assert_allclose(kin.foot_pos_base(), (kin.foot_pos - s["base_pos"]) @ rot, atol=1e-12)
    np.testing.assert_allclose(
        kin.shoulder_positions_base(),
        [[0.1946, 0.0875, 0], [0.1946, -0.0875, 0], [-0.1946, 0.0875, 0], [-0.1946, -0.0875, 0]],
        atol=1e-9,
    )
    feet = kin.standing_feet_base()
    np.testing.assert_allclose(np.abs(feet[:, :2]), [[0.1946, 0.14695]] * 4, atol=1e-6)
    np.testing.assert_allclose(feet[:, 2], FOOT_RADIUS - STANDING_BASE_HEIGHT, atol=1e-9)
    assert kin.total_mass == pytest.approx(TOTAL_MASS) == pytest.approx(2.5, abs=1e-3)


def test_lean_urdf_has_same_kinematics(kin):
    lean = Kinematics(lean_urdf_path())
    rng = np.random.default_rng(6)
    s = _random_state(rng)
    for k in (kin, lean):
        k.update(s["base_pos"], s["base_quat"], s["q"], s["base_lin_vel"], s["base_ang_vel"], s["dq"])
    np.testing.assert_allclose(lean.foot_pos, kin.foot_pos, atol=1e-12)
    np.testing.assert_allclose(lean.gravity, kin.gravity, atol=1e-12)
