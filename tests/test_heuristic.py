"""Heuristic footholds (Raibert + capture point)."""

import numpy as np
import pytest

from mpc.heuristic import FootholdHeuristic, heuristic_footholds
from mpc.references import SOLO12_SHOULDERS, rotate_xy

SH = np.array(SOLO12_SHOULDERS)


def call(**kw):
    args = dict(base_xy=[0.0, 0.0], yaw=0.0, v_world=[0.0, 0.0], wz=0.0, command=(0.0, 0.0, 0.0),
                shoulders_base=SH, t_stance=0.16, t_remaining=np.zeros(4))
    args.update(kw)
    return heuristic_footholds(**args)


def test_zero_velocity_gives_shoulders():
    out = call(base_xy=[0.5, -0.3, 0.2], yaw=0.4, t_remaining=[0.1, 0.0, 0.05, 0.16])
    np.testing.assert_allclose(out, [0.5, -0.3] + rotate_xy(0.4, SH), atol=1e-15)
    np.testing.assert_allclose(call(shoulders_base=None), SH)


def test_forward_steady_state_steps_ahead():
    yaw, v = 0.3, 0.3
    vw = np.append(rotate_xy(yaw, [v, 0.0]), 0.01)  # 3-vector, z ignored
    out = call(yaw=yaw, v_world=vw, command=(v, 0.0, 0.0), t_stance=0.16)
    expected = rotate_xy(yaw, SH + [0.08 * v, 0.0])
    np.testing.assert_allclose(out, expected, atol=1e-15)
    # plus the base displacement over the remaining swing
    tr = np.array([0.1, 0.0, 0.0, 0.1])
    out = call(yaw=yaw, v_world=vw, command=(v, 0.0, 0.0), t_stance=0.16, t_remaining=tr)
    np.testing.assert_allclose(out, expected + tr[:, None] * vw[:2], atol=1e-15)


def test_feedback_and_capture_terms():
    # at rest with a forward command: the feedback term pulls the feet back by k·v_cmd
    out = call(command=(0.3, 0.0, 0.0), k=0.03)
    np.testing.assert_allclose(out - SH, np.broadcast_to([-0.009, 0.0], (4, 2)), atol=1e-15)
    # v × ω_cmd: forward motion with a left turn command shifts the feet to the right
    out = call(v_world=[0.3, 0.0], command=(0.3, 0.0, 0.5), t_stance=0.0, height=0.216, g=9.81)
    shift = 0.5 * np.sqrt(0.216 / 9.81) * np.array([0.0, -0.15])
    np.testing.assert_allclose(out - SH, np.broadcast_to(shift, (4, 2)), atol=1e-15)
    # per-foot stance durations
    out = call(v_world=[0.2, 0.0], command=(0.2, 0.0, 0.0), t_stance=[0.1, 0.2, 0.0, 0.16])
    np.testing.assert_allclose((out - SH)[:, 0], 0.1 * np.array([0.1, 0.2, 0.0, 0.16]), atol=1e-15)


def test_clamping():
    out = call(v_world=[5.0, -5.0], command=(0.0, 0.0, 0.0), t_stance=0.16, max_offset=0.155)
    np.testing.assert_allclose(out - SH, np.broadcast_to([0.155, -0.155], (4, 2)), atol=1e-15)
    # the clamp is applied before the predicted displacement
    out = call(v_world=[5.0, 0.0], t_stance=0.16, t_remaining=0.1)
    np.testing.assert_allclose(out - SH, np.broadcast_to([0.155 + 0.5, 0.0], (4, 2)), atol=1e-14)


def test_prediction_with_yaw_rate():
    # no translation, turning at 1 rad/s: the shoulders turn about the base by wz·t_remaining
    tr = np.array([0.0, 0.05, 0.1, 0.2])
    out = call(wz=1.0, t_remaining=tr)
    np.testing.assert_allclose(out, rotate_xy(tr, SH), atol=1e-15)
    # with translation the base follows the exact arc: a circle of radius v/wz, centre to the left
    out = call(v_world=[0.3, 0.0], wz=1.0, command=(0.3, 0.0, 0.0), t_stance=0.0, t_remaining=tr)
    disp = 0.3 * np.column_stack((np.sin(tr), 1.0 - np.cos(tr)))
    np.testing.assert_allclose(out, disp + rotate_xy(tr, SH), atol=1e-15)


def test_rotating_the_inputs_rotates_the_output():
    rng = np.random.default_rng(1)
    for _ in range(5):
        base = rng.normal(size=2)
        yaw = rng.uniform(-3, 3)
        vw = rng.normal(scale=0.5, size=2)
        wz = rng.normal()
        cmd = rng.normal(scale=0.4, size=3)
        ts = rng.uniform(0.1, 0.3, size=4)
        tr = rng.uniform(0.0, 0.16, size=4)
        out = call(base_xy=base, yaw=yaw, v_world=vw, wz=wz, command=cmd, t_stance=ts, t_remaining=tr)
        a = rng.uniform(-np.pi, np.pi)
        out_r = call(base_xy=rotate_xy(a, base), yaw=yaw + a, v_world=rotate_xy(a, vw), wz=wz, command=cmd,
                     t_stance=ts, t_remaining=tr)
        np.testing.assert_allclose(out_r, rotate_xy(a, out), atol=1e-13)
        # translation invariance
        out_t = call(base_xy=base + [1.0, -2.0], yaw=yaw, v_world=vw, wz=wz, command=cmd, t_stance=ts, t_remaining=tr)
        np.testing.assert_allclose(out_t, out + [1.0, -2.0], atol=1e-13)


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(command=(0.0, 0.0)), r"command must be a finite \(vx, vy, wz\)"),
        (dict(command=(np.inf, 0.0, 0.0)), r"command must be a finite"),
        (dict(v_world=[0.0]), r"v_world must be"),
        (dict(t_stance=-0.1), r"t_stance must be finite and >= 0"),
        (dict(t_remaining=np.zeros(3)), r"t_remaining must be a scalar or a \(\.\.\., 4\) array"),
        (dict(shoulders_base=np.zeros((4, 4))), r"shoulders_base must be"),
        (dict(height=0.0), r"height must be a finite number > 0 \(m\)"),
        (dict(max_offset=-1.0), r"max_offset must be a finite number >= 0 \(m\)"),
        (dict(k=np.nan), r"k must be a finite number \(s\)"),
        (dict(g=-9.81), r"g must be a finite number > 0"),
        (dict(base_xy=[0.0, np.nan]), r"base_xy must be a finite vector of length 2 or 3"),
        (dict(yaw=np.inf), r"yaw must be finite"),
        (dict(wz=np.nan), r"wz must be finite"),
        (dict(t_stance=[0.1, 0.2]), r"t_stance must be a scalar or a \(4,\) array"),
        (dict(t_remaining=[0.1, -0.02, 0.0, 0.0]), r"t_remaining must be finite and >= 0 \(s\), got -0.02"),
        (dict(t_remaining=[[0.1, np.nan, 0.0, 0.0]]), r"t_remaining must be finite and >= 0"),
    ],
)
def test_errors(kw, match):
    with pytest.raises(ValueError, match=match):
        call(**kw)


def test_batched_touchdowns_match_single_calls():
    """(M, 4) remaining times give the same footholds as M separate calls."""
    args = dict(base_xy=(0.3, -0.1), yaw=0.4, v_world=(0.35, 0.1), wz=0.3, command=(0.3, 0.1, 0.3),
                shoulders_base=None, t_stance=0.16)
    t_rem = np.array([[0.02, 0.1, 0.0, 0.16], [0.3, 0.3, 0.3, 0.3]])
    batched = heuristic_footholds(t_remaining=t_rem, **args)
    assert batched.shape == (2, 4, 2)
    for m in range(2):
        np.testing.assert_allclose(batched[m], heuristic_footholds(t_remaining=t_rem[m], **args), atol=1e-12)


def test_heuristic_structure_validated_once_and_equal_to_the_function():
    shoulders = np.c_[SH + 0.02, np.zeros(4)]
    heuristic = FootholdHeuristic(shoulders, height=0.2, k=0.05, max_offset=0.1, g=9.8)
    assert heuristic.shoulders_base.shape == (4, 2) and not heuristic.shoulders_base.flags.writeable
    np.testing.assert_array_equal(FootholdHeuristic().shoulders_base, SH)
    state = dict(base_xy=(0.3, -0.1), yaw=0.4, v_world=(0.35, 0.1, 0.0), wz=0.3, command=(0.3, 0.1, 0.3),
                 t_stance=np.full(4, 0.16), t_remaining=np.array([0.02, 0.1, 0.0, 0.16]))
    want = heuristic_footholds(shoulders_base=shoulders, height=0.2, k=0.05, max_offset=0.1, g=9.8, **state)
    np.testing.assert_array_equal(heuristic.footholds(**state), want)
    with pytest.raises(AttributeError):
        heuristic.k = 0.1
