"""Reference states and shoulder tracks."""

import numpy as np
import pytest
from scipy.integrate import quad_vec

from mpc.references import SOLO12_SHOULDERS, ReferenceHorizon, arc_displacement, build_reference, rotate_xy, yaw_rotation


def twist_integral(yaw0: float, v_xy, wz: float, t: float) -> np.ndarray:
    """The oracle of the arc: ``∫_0^t R_z(yaw0 + wz·s)·v ds`` by adaptive quadrature."""
    v = np.asarray(v_xy, dtype=float)
    return quad_vec(lambda s: rotate_xy(yaw0 + wz * s, v), 0.0, t, epsabs=1e-14, epsrel=1e-13)[0]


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
        (dict(command=(np.nan, 0, 0)), r"command must be a finite \(vx, vy, wz\) vector of 3 values"),
        (dict(command=(0, 0)), r"command must be a finite \(vx, vy, wz\) vector of 3 values"),
        (dict(p0=[0, 0, 0, 0]), r"p0 must be a finite vector of length 2 or 3, got 4 values"),
        (dict(p0=[0, np.inf]), r"p0 must be a finite vector of length 2 or 3"),
        (dict(yaw0=np.nan), r"yaw0 must be finite"),
        (dict(n_nodes=0), r"n_nodes must be an integer >= 1"),
        (dict(n_nodes=2.5), r"n_nodes must be an integer >= 1"),
        (dict(dt=-0.02), r"dt must be a finite number > 0 \(s\)"),
        (dict(dt=np.nan), r"dt must be a finite number > 0 \(s\)"),
        (dict(height=np.inf), r"height must be a finite number \(m\)"),
        (dict(v_shift_gain="fast"), r"v_shift_gain must be a finite number \(s\)"),
        (dict(shoulders_base=np.zeros((3, 2))), r"shoulders_base must be"),
    ],
)
def test_build_reference_errors(kwargs, match):
    args = dict(p0=[0, 0], yaw0=0.0, command=(0, 0, 0))
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        build_reference(**args)


@pytest.mark.parametrize("yaw0, v, wz, t", [(0.3, (0.4, -0.2), 0.8, 0.32), (-2.0, (0.0, 0.5), -3.0, 1.1),
                                            (1.0, (0.3, 0.1), 1e-9, 0.5), (0.7, (0.2, 0.3), 0.0, 0.25),
                                            (0.0, (1.0, 0.0), 2 * np.pi, 1.0)])
def test_arc_displacement_integrates_the_twist(yaw0, v, wz, t):
    np.testing.assert_allclose(arc_displacement(yaw0, v, wz, t), twist_integral(yaw0, v, wz, t), atol=1e-13)


def test_arc_displacement_broadcasts():
    rng = np.random.default_rng(3)
    yaw0 = rng.uniform(-3, 3, size=(3, 1))
    v = rng.normal(size=(4, 2))
    wz = rng.normal(size=4)
    t = np.array([0.0, 0.1, 0.3, 1.0])
    out = arc_displacement(yaw0, v, wz, t)
    assert out.shape == (3, 4, 2)
    for i, j in np.ndindex(3, 4):
        np.testing.assert_allclose(out[i, j], twist_integral(yaw0[i, 0], v[j], wz[j], t[j]), atol=1e-13)
    np.testing.assert_array_equal(arc_displacement(0.4, [0.3, 0.2], 1.0, 0.0), [0.0, 0.0])
    assert np.all(np.isnan(arc_displacement(np.nan, [0.3, 0.2], 1.0, 0.1)))
    with pytest.raises(ValueError, match=r"v_xy must have shape \(\.\.\., 2\)"):
        arc_displacement(0.0, [0.3, 0.2, 0.1], 1.0, 0.1)
    with pytest.raises(ValueError):   # shapes that do not broadcast
        arc_displacement(np.zeros(3), np.zeros((4, 2)), 0.0, 0.1)


def test_reference_positions_follow_the_twist():
    """Every node of a turning, side-stepping reference against the quadrature oracle."""
    p0, yaw0, cmd = np.array([0.5, -1.0]), -0.4, (0.35, 0.15, -1.2)
    x_ref, _ = build_reference(p0, yaw0, cmd, n_nodes=16, dt=0.02)
    expected = [p0 + twist_integral(yaw0, cmd[:2], cmd[2], k * 0.02) for k in range(17)]
    np.testing.assert_allclose(x_ref[:, :2], expected, atol=1e-13)


def test_reference_horizon_is_validated_once_and_matches_build_reference():
    base = SOLO12_SHOULDERS + 0.01
    horizon = ReferenceHorizon(n_nodes=8, dt=0.025, height=0.2, shoulders_base=np.c_[base, np.ones(4)],
                               v_shift_gain=0.05)
    assert horizon.n_nodes == 8 and isinstance(horizon.n_nodes, int)
    assert horizon.shoulders_base.shape == (4, 2) and not horizon.shoulders_base.flags.writeable
    np.testing.assert_array_equal(horizon.shoulders_base, base)
    np.testing.assert_array_equal(ReferenceHorizon().shoulders_base, SOLO12_SHOULDERS)
    for p0, yaw0, cmd in (([0.1, 0.2, 0.3], 0.3, (0.3, -0.1, 0.5)), ([0.0, 0.0], -1.0, (0.0, 0.2, 0.0))):
        got = horizon.build(p0, yaw0, cmd)
        want = build_reference(p0, yaw0, cmd, n_nodes=8, dt=0.025, height=0.2, shoulders_base=base,
                               v_shift_gain=0.05)
        for a, b in zip(got, want):
            np.testing.assert_array_equal(a, b)
    with pytest.raises(AttributeError):
        horizon.dt = 0.01
