"""Reference states and shoulder tracks."""

import numpy as np
import pytest

from mpc.references import SOLO12_SHOULDERS, build_reference, rotate_xy, yaw_rotation


def test_yaw_rotation_vectorised():
    yaw = np.array([[0.0, 0.3], [-1.2, np.pi]])
    R = yaw_rotation(yaw)
    assert R.shape == (2, 2, 3, 3)
    for idx in np.ndindex(yaw.shape):
        c, s = np.cos(yaw[idx]), np.sin(yaw[idx])
        np.testing.assert_allclose(R[idx], [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=1e-15)
        np.testing.assert_allclose(R[idx] @ R[idx].T, np.eye(3), atol=1e-14)
    assert yaw_rotation(0.5).shape == (3, 3)


def test_rotate_xy_matches_matrix():
    rng = np.random.default_rng(0)
    yaw = rng.uniform(-3, 3, size=5)
    xy = rng.normal(size=(5, 4, 2))
    out = rotate_xy(yaw[:, None], xy)
    ref = np.einsum("nab,nfb->nfa", yaw_rotation(yaw)[:, :2, :2], xy)
    np.testing.assert_allclose(out, ref, atol=1e-14)
    with pytest.raises(ValueError, match=r"xy must have shape"):
        rotate_xy(0.0, np.zeros(3))


def test_standing_reference():
    x_ref, sh = build_reference([0.1, -0.2, 0.25], 0.0, (0, 0, 0))
    assert x_ref.shape == (17, 12) and sh.shape == (17, 4, 2)
    np.testing.assert_allclose(x_ref[:, :2], [[0.1, -0.2]] * 17)
    np.testing.assert_allclose(x_ref[:, 2], 0.216)
    np.testing.assert_allclose(x_ref[:, 3:], 0.0)
    np.testing.assert_allclose(sh, np.broadcast_to(SOLO12_SHOULDERS + [0.1, -0.2], (17, 4, 2)))
    np.testing.assert_allclose(sh[0, 0], [0.1 + 0.1946, -0.2 + 0.147])
    np.testing.assert_allclose(sh[0, 3], [0.1 - 0.1946, -0.2 - 0.147])


def test_straight_line_with_yaw():
    yaw0 = 0.7
    x_ref, sh = build_reference([0, 0], yaw0, (0.3, 0.1, 0.0), n_nodes=10, dt=0.02, height=0.2)
    t = np.arange(11) * 0.02
    v = rotate_xy(yaw0, [0.3, 0.1])
    np.testing.assert_allclose(x_ref[:, :2], t[:, None] * v, atol=1e-14)
    np.testing.assert_allclose(x_ref[:, 6:8], np.broadcast_to(v, (11, 2)), atol=1e-14)
    np.testing.assert_allclose(x_ref[:, 5], yaw0)
    np.testing.assert_allclose(x_ref[:, 2], 0.2)


def test_turning_reference_is_an_exact_arc():
    vx, wz = 0.4, 0.8
    x_ref, sh = build_reference([1.0, 2.0, 0.0], 0.3, (vx, 0.0, wz), n_nodes=16, dt=0.02)
    # pure forward + yaw rate: a circle of radius vx/wz about the centre left of the robot
    r = vx / wz
    centre = np.array([1.0, 2.0]) + r * np.array([-np.sin(0.3), np.cos(0.3)])
    np.testing.assert_allclose(np.linalg.norm(x_ref[:, :2] - centre, axis=1), r, atol=1e-12)
    yaw = 0.3 + wz * np.arange(17) * 0.02
    np.testing.assert_allclose(x_ref[:, 5], yaw)
    np.testing.assert_allclose(x_ref[:, 11], wz)
    np.testing.assert_allclose(x_ref[:, 6:8], vx * np.column_stack((np.cos(yaw), np.sin(yaw))), atol=1e-14)
    # independent check with lateral velocity: trapezoidal quadrature of the world velocity
    x2, _ = build_reference([1.0, 2.0], 0.3, (vx, -0.2, wz), n_nodes=16, dt=0.02)
    tf = np.linspace(0.0, 0.32, 32001)
    vw = rotate_xy(0.3 + wz * tf, [vx, -0.2])
    pos = np.concatenate(([[0, 0]], np.cumsum(0.5 * (vw[1:] + vw[:-1]) * np.diff(tf)[:, None], axis=0)))
    np.testing.assert_allclose(x2[:, :2], pos[::2000] + [1.0, 2.0], atol=1e-9)
    # shoulders rotate with the yaw
    np.testing.assert_allclose(sh - x_ref[:, None, :2], rotate_xy(yaw[:, None], SOLO12_SHOULDERS[None]), atol=1e-14)


def test_tiny_yaw_rate_is_continuous():
    a, _ = build_reference([0, 0], 0.2, (0.3, -0.2, 1e-12))
    b, _ = build_reference([0, 0], 0.2, (0.3, -0.2, 0.0))
    np.testing.assert_allclose(a[:, :2], b[:, :2], atol=1e-13)


def test_velocity_shift_and_custom_shoulders():
    base = np.array([[0.2, 0.1], [0.2, -0.1], [-0.2, 0.1], [-0.2, -0.1]])
    x_ref, sh = build_reference([0, 0], 0.0, (0.5, 0.0, 0.0), n_nodes=4, shoulders_base=base, v_shift_gain=0.1)
    np.testing.assert_allclose(sh - x_ref[:, None, :2], np.broadcast_to(base + [0.05, 0.0], (5, 4, 2)), atol=1e-14)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(command=(np.nan, 0, 0)), r"command must be finite"),
        (dict(command=(0, 0)), r"command must have length 3"),
        (dict(p0=[0, 0, 0, 0]), r"p0 must have length 2 or 3"),
        (dict(n_nodes=0), r"n_nodes must be an integer >= 1"),
        (dict(dt=-0.02), r"dt must be a finite value > 0"),
        (dict(shoulders_base=np.zeros((3, 2))), r"shoulders_base must be"),
    ],
)
def test_build_reference_errors(kwargs, match):
    args = dict(p0=[0, 0], yaw0=0.0, command=(0, 0, 0))
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        build_reference(**args)
