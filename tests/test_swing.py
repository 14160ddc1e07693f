"""Swing-foot trajectories: boundary conditions, apex, continuity under replanning."""

import numpy as np
import pytest

from mpc.swing import SwingTrajectory

ALL = np.ones(4, dtype=bool)
T = np.array([0.16, 0.16, 0.14, 0.2])


def random_state(seed=0):
    rng = np.random.default_rng(seed)
    return (rng.normal(scale=0.2, size=(4, 2)), rng.normal(scale=0.5, size=(4, 2)),
            rng.normal(scale=5.0, size=(4, 2)), rng.normal(scale=0.2, size=(4, 2)))


def test_never_planned_feet_are_zero():
    sw = SwingTrajectory()
    for arr in sw.evaluate(np.full(4, 0.05)):
        assert arr.shape == (4, 3) and np.all(arr == 0)
    p0, v0, a0, pf = random_state()
    sw.replan(np.zeros(4), T, p0, v0, a0, pf, np.array([1, 0, 1, 0], bool))
    pos, vel, acc = sw.evaluate(np.full(4, 0.05))
    assert np.all(pos[[1, 3]] == 0) and np.all(vel[[1, 3]] == 0) and np.all(acc[[1, 3]] == 0)
    assert np.all(pos[[0, 2], 2] > 0)
    assert sw.coeffs.shape == (4, 6, 2)


def test_boundary_conditions_and_apex():
    p0, v0, a0, pf = random_state()
    te = np.array([0.0, 0.03, 0.05, 0.1])
    sw = SwingTrajectory(apex=0.05)
    sw.replan(te, T, p0, v0, a0, pf, ALL)
    pos, vel, acc = sw.evaluate(te)
    np.testing.assert_allclose(pos[:, :2], p0, atol=1e-12)
    np.testing.assert_allclose(vel[:, :2], v0, atol=1e-10)
    np.testing.assert_allclose(acc[:, :2], a0, atol=1e-8)
    pos, vel, acc = sw.evaluate(T)
    np.testing.assert_allclose(pos[:, :2], pf, atol=1e-12)
    np.testing.assert_allclose(vel, 0.0, atol=1e-9)
    np.testing.assert_allclose(acc[:, :2], 0.0, atol=1e-6)
    np.testing.assert_allclose(pos[:, 2], 0.0, atol=1e-15)
    # after touchdown the foot holds the target
    pos2, vel2, acc2 = sw.evaluate(T + 0.01)
    np.testing.assert_allclose(pos2[:, :2], pf, atol=1e-12)
    np.testing.assert_allclose(vel2, 0.0, atol=1e-9)
    np.testing.assert_allclose(acc2, 0.0, atol=1e-6)
    # z: zero height and vertical velocity at lift-off, maximum (the apex) at T/2
    pos, vel, acc = sw.evaluate(np.zeros(4))
    np.testing.assert_allclose(pos[:, 2], 0.0, atol=1e-15)
    np.testing.assert_allclose(vel[:, 2], 0.0, atol=1e-15)
    pos, vel, acc = sw.evaluate(T / 2)
    np.testing.assert_allclose(pos[:, 2], 0.05, atol=1e-14)
    np.testing.assert_allclose(vel[:, 2], 0.0, atol=1e-12)
    assert np.all(acc[:, 2] < 0)
    t = np.linspace(0, 1, 201)[:, None] * T
    z = np.array([sw.evaluate(tk)[0][:, 2] for tk in t])
    assert np.all(z <= 0.05 + 1e-14) and np.all(z >= -1e-15)


def test_derivatives_match_finite_differences():
    p0, v0, a0, pf = random_state(3)
    sw = SwingTrajectory(apex=0.07)
    te = np.array([0.0, 0.02, 0.04, 0.06])
    sw.replan(te, T, p0, v0, a0, pf, ALL)
    h = 1e-6
    for frac in (0.2, 0.5, 0.8):
        t = te + frac * (T - te)
        p_m, v_m, _ = sw.evaluate(t - h)
        p_p, v_p, _ = sw.evaluate(t + h)
        _, v, a = sw.evaluate(t)
        np.testing.assert_allclose((p_p - p_m) / (2 * h), v, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose((v_p - v_m) / (2 * h), a, rtol=1e-5, atol=1e-4)


def test_ground_height_and_foot_radius():
    p0, v0, a0, pf = random_state()
    sw = SwingTrajectory(apex=0.05, foot_radius=0.0171)
    sw.replan(np.zeros(4), T, p0, v0, a0, pf, ALL, z0=[0.0, 0.1, 0.0, -0.02])
    pos, _, _ = sw.evaluate(np.zeros(4))
    np.testing.assert_allclose(pos[:, 2], np.array([0.0, 0.1, 0.0, -0.02]) + 0.0171)
    pos, _, _ = sw.evaluate(T / 2)
    np.testing.assert_allclose(pos[:, 2], np.array([0.0, 0.1, 0.0, -0.02]) + 0.0171 + 0.05)
    sw.replan(np.zeros(4), T, p0, v0, a0, pf, ALL, foot_radius=0.0)
    np.testing.assert_allclose(sw.evaluate(np.zeros(4))[0][:, 2], 0.0)


@pytest.mark.parametrize("new_target", [False, True])
def test_replanning_mid_swing_is_continuous(new_target):
    p0, v0, a0, pf = random_state(5)
    sw = SwingTrajectory()
    sw.replan(np.zeros(4), T, p0, v0, a0, pf, ALL)
    t_mid = np.array([0.05, 0.07, 0.02, 0.12])
    before = sw.evaluate(t_mid)
    target = pf + (0.03 if new_target else 0.0)
    sw.replan(t_mid, T, before[0][:, :2], before[1][:, :2], before[2][:, :2], target, ALL)
    after = sw.evaluate(t_mid)
    for b, a in zip(before, after):
        np.testing.assert_allclose(a, b, atol=1e-9)
    if not new_target:  # same target and time: the same polynomial
        t = t_mid + 0.5 * (T - t_mid)
        before_plan = SwingTrajectory()
        before_plan.replan(np.zeros(4), T, p0, v0, a0, pf, ALL)
        for b, a in zip(before_plan.evaluate(t), sw.evaluate(t)):
            np.testing.assert_allclose(a, b, atol=1e-9)
    np.testing.assert_allclose(sw.evaluate(T)[0][:, :2], target, atol=1e-12)
    # many small replans at 1 kHz toward a moving target stay smooth
    sw2 = SwingTrajectory()
    sw2.replan(np.zeros(4), T, p0, v0, a0, pf, ALL)
    t = np.zeros(4)
    last = sw2.evaluate(t)
    for step in range(1, 100):
        t = np.minimum(step * 1e-3, T)
        cur = sw2.evaluate(t)
        assert np.all(np.abs(cur[0] - last[0]) < 0.01)
        sw2.replan(t, T, cur[0][:, :2], cur[1][:, :2], cur[2][:, :2], pf + 1e-4 * step, ALL)
        last = cur


def test_short_remaining_time_snaps_to_target():
    p0, v0, a0, pf = random_state()
    sw = SwingTrajectory(min_remaining=1e-3)
    sw.replan(T - 1e-5, T, p0, v0, a0, pf, ALL)
    pos, vel, acc = sw.evaluate(T - 1e-5)
    assert np.all(np.isfinite(pos)) and np.all(np.isfinite(sw.coeffs))
    np.testing.assert_allclose(pos[:, :2], pf)
    np.testing.assert_allclose(vel[:, :2], 0.0)
    sw.replan(T + 0.01, T, p0, v0, a0, pf, ALL)  # past the end: tau clipped to 0
    np.testing.assert_allclose(sw.evaluate(T + 0.02)[0][:, :2], pf)


def test_errors():
    p0, v0, a0, pf = random_state()
    sw = SwingTrajectory()
    with pytest.raises(ValueError, match=r"apex must be a finite value >= 0"):
        SwingTrajectory(apex=-0.01)
    with pytest.raises(ValueError, match=r"mask must have shape \(4,\)"):
        sw.replan(np.zeros(4), T, p0, v0, a0, pf, np.ones(3, bool))
    with pytest.raises(ValueError, match=r"t_total must be > 0"):
        sw.replan(np.zeros(4), np.zeros(4), p0, v0, a0, pf, ALL)
    with pytest.raises(ValueError, match=r"pos0 must have shape \(4, 2\)"):
        sw.replan(np.zeros(4), T, np.zeros((4, 3)), v0, a0, pf, ALL)
    with pytest.raises(ValueError, match=r"t_elapsed must be >= 0"):
        sw.replan(-np.ones(4), T, p0, v0, a0, pf, ALL)
    before = sw.coeffs.copy()
    for k, name in enumerate(("pos0", "vel0", "acc0", "target")):
        args = [p0.copy(), v0.copy(), a0.copy(), pf.copy()]
        args[k][2, 1] = np.nan
        with pytest.raises(ValueError, match=f"{name} must be finite"):
            sw.replan(np.zeros(4), T, *args, ALL, foot_radius=0.01)
    with pytest.raises(ValueError, match="z0 must be finite"):
        sw.replan(np.zeros(4), T, p0, v0, a0, pf, ALL, z0=np.inf)
    np.testing.assert_array_equal(sw.coeffs, before)          # a refused replan changes nothing
    assert sw.foot_radius == 0.0
    # a masked-out foot may carry junk timing
    sw.replan(np.array([0, -1, 0, 0.0]), np.array([0.16, 0, 0.16, 0.16]), p0, v0, a0, pf, np.array([1, 0, 1, 1], bool))
