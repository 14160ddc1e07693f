"""Closed-loop behaviour of the locomotion controller (integration tests)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from envs.controller import ControllerConfig, LocomotionController, check_command
from envs.walking import check_push, period_velocity_rmse, run_walk


@pytest.fixture(scope="module")
def trot_heuristic():
    return run_walk(planner="heuristic", command=(0.3, 0.0, 0.0), duration=5.0, seed=0)


@pytest.mark.slow
def test_trot_forward_heuristic(trot_heuristic):
    s = trot_heuristic.summary
    assert not s["fell"]
    assert abs(s["mean_velocity"][0] - 0.3) < 0.05
    assert abs(s["mean_velocity"][1]) < 0.05
    assert s["mpc_failures"] == 0
    assert s["mpc_solves"] == 250          # one MPC cycle per 20 ms


@pytest.mark.slow
def test_trot_forward_mpc():
    s = run_walk(planner="mpc", command=(0.3, 0.0, 0.0), duration=5.0, seed=0).summary
    assert not s["fell"]
    assert abs(s["mean_velocity"][0] - 0.3) < 0.05
    assert s["mpc_failures"] == 0


@pytest.mark.slow
def test_same_seed_same_run():
    a = run_walk(planner="heuristic", command=(0.2, 0.0, 0.2), duration=1.5, seed=3)
    b = run_walk(planner="heuristic", command=(0.2, 0.0, 0.2), duration=1.5, seed=3)
    np.testing.assert_array_equal(a.base_pos, b.base_pos)
    assert a.landed[-1][0] == b.landed[-1][0]


@pytest.mark.slow
def test_footholds_land_where_planned(trot_heuristic):
    """Every touchdown lands within the swing tracking error (2 cm) of the target its foot
    was given in the last MPC cycle before it (at most one 20 ms cycle earlier)."""
    landed, planned = trot_heuristic.landed, trot_heuristic.planned
    assert len(landed) >= 56                      # 5 s of trot at 0.32 s a period: ~15 landings a foot
    for t_land, foot, xy in landed:
        plans = [(t, target) for t, f, target in planned if f == foot and t < t_land]
        assert plans, f"foot {foot} landed at {t_land} s without a plan"
        t_plan, target = plans[-1]
        assert 0 < t_land - t_plan <= 0.0201, (foot, t_land, t_plan)
        err = np.linalg.norm(xy - target)
        assert err < 0.02, (foot, t_land, err)


@pytest.mark.slow
def test_push_is_recovered_and_large_push_falls():
    ok = run_walk(planner="heuristic", command=(0, 0, 0), duration=4.0, pushes=[(2.0, 0.0, 1.0)])
    assert not ok.summary["fell"]
    bad = run_walk(planner="heuristic", command=(0, 0, 0), duration=4.0, pushes=[(2.0, 0.0, 12.0)])
    assert bad.summary["fell"] and bad.summary["fall_time"] > 2.0


@pytest.mark.slow
def test_stand_static_gait_drift():
    s = run_walk(planner="heuristic", command=(0, 0, 0), duration=3.0, gait="static").summary
    assert not s["fell"]
    assert s["base_drift"] < 0.02


@pytest.mark.slow
def test_osqp_failure_uses_fallback_and_is_counted(monkeypatch):
    import mpc.footstep_mpc as fm

    from tests.helpers import osqp_info_copy

    calls = {"n": 0}
    original = fm._Pattern.solve

    def flaky(self):
        calls["n"] += 1
        x, y, info = original(self)
        if calls["n"] % 7 == 0:          # every 7th QP "fails"
            info = osqp_info_copy(info, status_val=fm.osqp.SolverStatus.OSQP_MAX_ITER_REACHED,
                              status="maximum iterations reached")
        return x, y, info

    monkeypatch.setattr(fm._Pattern, "solve", flaky)
    s = run_walk(planner="heuristic", command=(0.2, 0, 0), duration=2.0).summary
    assert s["mpc_failures"] == pytest.approx(s["mpc_solves"] / 7, abs=1)
    assert not s["fell"]


@pytest.mark.parametrize("bad, field", [((np.nan, 0, 0), "command"), ((0, 0, np.inf), "command"),
                                        ((5.0, 0, 0), "command")])
def test_bad_command(bad, field):
    with pytest.raises(ValueError, match=field):
        check_command(bad)


def test_bad_inputs_of_run_walk():
    with pytest.raises(ValueError, match="friction"):
        run_walk(friction=0.0, duration=0.1)
    with pytest.raises(ValueError, match="friction"):
        run_walk(friction=float("nan"), duration=0.1)
    with pytest.raises(ValueError, match="push"):
        check_push((1.0, 30.0, 0.0))
    with pytest.raises(ValueError, match="push"):
        check_push((-1.0, 1.0, 0.0))
    with pytest.raises(ValueError, match="push"):
        check_push((1.0, float("nan"), 0.0))
    with pytest.raises(ValueError, match="duration"):
        run_walk(duration=-1)
    with pytest.raises(ValueError, match="planner"):
        ControllerConfig(planner="magic")
    with pytest.raises(ValueError, match=r"ControllerConfig.kd_stance must be finite and >= 0, got -1.0"):
        ControllerConfig(kd_stance=-1.0)


def test_period_velocity_rmse_of_known_signal():
    t = np.arange(0, 4.0, 0.001)
    vel = np.column_stack([0.3 + 0.1 * np.sin(2 * np.pi * t / 0.32), np.zeros_like(t)])
    cmd = np.tile([0.3, 0.0, 0.0], (t.size, 1))
    vx, vy, wz, mean = period_velocity_rmse(t, vel, np.zeros_like(t), cmd, 0.32, t_from=0.0)
    assert vx < 1e-3 and vy == 0.0 and wz == 0.0          # the oscillation averages out
    vel[:, 0] += 0.05
    vx, *_ = period_velocity_rmse(t, vel, np.zeros_like(t), cmd, 0.32, t_from=0.0)
    assert vx == pytest.approx(0.05, abs=1e-3)


@pytest.mark.slow
def test_walk_cli_writes_json_and_plot(tmp_path):
    out_json, out_png = tmp_path / "w.json", tmp_path / "w.png"
    proc = subprocess.run([sys.executable, "-m", "train.walk", "--planner", "mpc", "--command", "0.2,0,0",
                           "--duration", "1.5", "--push", "1.0,0,0.5", "--json", str(out_json),
                           "--plot", str(out_png), "--quiet"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out_json.read_text())
    for key in ("planner", "command", "duration", "fell", "fall_time", "vx_rmse", "vy_rmse", "wz_rmse",
                "mean_velocity", "mpc_solve_ms_median", "mpc_failures", "realtime_factor"):
        assert key in data
    assert data["planner"] == "mpc" and data["pushes"] == [[1.0, 0.0, 0.5]]
    assert out_png.stat().st_size > 10_000


@pytest.mark.slow
@pytest.mark.parametrize("args, message", [(["--command", "nan,0,0"], "command"),
                                           (["--friction", "-2"], "friction"),
                                           (["--push", "1,50,0"], "push")])
def test_walk_cli_bad_input_exit_2(args, message):
    proc = subprocess.run([sys.executable, "-m", "train.walk", "--duration", "0.2", "--quiet", *args],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert message in proc.stderr and "Traceback" not in proc.stderr


def test_command_at_matches_the_ramp():
    ctrl = LocomotionController(ControllerConfig(command_ramp=1.0))
    ctrl._cmd_from, ctrl._cmd_t0, ctrl.command = np.zeros(3), 0.0, np.array([0.4, -0.2, 0.6])
    t = np.array([0.0, 0.25, 1.0, 3.0])
    cmds = ctrl.command_at(t)
    np.testing.assert_allclose(cmds, np.outer(np.minimum(t, 1.0), [0.4, -0.2, 0.6]), atol=1e-15)
    for ti, ci in zip(t, cmds):
        ctrl.time = ti
        np.testing.assert_array_equal(ctrl.current_command(), ci)


@pytest.mark.slow
def test_foothold_offsets_ride_on_the_heuristic_every_cycle():
    """set_foothold_offsets: at every cycle until the lock, a swinging foot's target is the
    heuristic foothold of that cycle's measured state plus the offset (rotated by the yaw)."""
    from envs.kinematics import Kinematics
    from envs.sim import Solo12Sim
    from mpc.references import rotate_xy

    offsets = np.array([[0.03, -0.02], [0.05, 0.01], [-0.04, 0.02], [0.0, -0.03]])
    with Solo12Sim() as sim:
        state = sim.reset()
        ctrl = LocomotionController(ControllerConfig(), Kinematics())
        ctrl.reset(state)
        ctrl.set_command((0.3, 0.0, 0.2), ramp=False)
        ctrl.set_foothold_offsets(offsets)
        checked = 0
        for tick in range(1200):
            if tick % ctrl.ticks_per_node == 0 and tick > 0:
                pre = ctrl.preview(state, Kinematics())
                free = pre.swinging & ~pre.locked & (pre.ttd > ctrl.config.lock_time + 1e-9)
                t_rem = np.where(pre.swinging, pre.ttd, 0.0)
                expect = ctrl.heuristic_footholds(pre.x0, pre.command, pre.stance_duration, t_rem)
                expect = expect + rotate_xy(pre.x0[5], offsets)
                sim.step(ctrl.step(state))
                state = sim.state()
                np.testing.assert_allclose(ctrl.targets[free], expect[free], atol=1e-12)
                checked += int(free.sum())
                continue
            sim.step(ctrl.step(state))
            state = sim.state()
    assert checked > 50
    with pytest.raises(ValueError, match="offsets"):
        ctrl.set_foothold_offsets(np.zeros((4, 3)))


def _leg_torques_numpy(foot_pos, foot_vel, jac, g, pos_ref, vel_ref, stance_force, stance, kp, kd, lim,
                       kd_stance=0.0):
    """The control law in numpy, as it read before it was compiled: the test's reference."""
    force = kp * (pos_ref - foot_pos) + kd * (vel_ref - foot_vel)
    force[stance] = stance_force[stance] - kd_stance * foot_vel[stance]
    a = np.einsum("li,lij->lj", force, jac)
    tau = (a + g.reshape(4, 3)).reshape(12)
    if np.abs(tau).max() > lim:
        gl = g.reshape(4, 3)
        room = lim - np.sign(a) * gl
        ratio = np.divide(room, np.abs(a), out=np.full((4, 3), np.inf), where=np.abs(a) > 1e-12)
        s = np.clip(ratio.min(axis=1), 0.0, 1.0)
        tau = (s[:, None] * a + gl).reshape(12)
    return np.clip(tau, -lim, lim)


def test_leg_torques_equal_the_numpy_control_law():
    """The compiled 1 kHz control law gives the numpy one's torques (swing PD, stance force
    less its foot-velocity damping, Jᵀf + g, per-leg scaling, clip) to rounding, on random legs
    half of which saturate."""
    from envs._native import leg_torques

    rng = np.random.default_rng(5)
    saturated = 0
    for _ in range(200):
        foot_pos, foot_vel = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
        args = [foot_pos, foot_vel, rng.normal(size=(4, 3, 3)) * 0.2, rng.uniform(-0.5, 0.5, 12),
                foot_pos + rng.normal(size=(4, 3)) * 0.01, foot_vel + rng.normal(size=(4, 3)) * 0.1,
                rng.normal(size=(4, 3)) * 6, rng.random(4) < 0.5]
        gains = (600.0, 12.0, 2.7, float(rng.choice([0.0, rng.uniform(0.0, 10.0)])))
        expected = _leg_torques_numpy(*args, *gains)
        saturated += np.abs(expected).max() >= 2.7 - 1e-12
        np.testing.assert_allclose(leg_torques(*args, *gains), expected, rtol=0, atol=1e-12)
    assert 50 < saturated < 190
    tau = leg_torques(*args[:3], np.full(12, np.nan), *args[4:], *gains)
    assert np.isnan(tau).all()                      # a NaN passes for the simulator to refuse
    with pytest.raises(ValueError, match="gravity must have 12 values, got 3"):
        leg_torques(*args[:3], np.zeros(3), *args[4:], *gains)


def test_saturating_legs_keep_their_force_direction():
    """A leg whose Jᵀf + g(q) exceeds the torque limit is scaled as a whole (gravity kept),
    not clipped joint by joint: its task-space torque keeps its direction, and every joint is
    within the limit with the most saturated one at it."""
    from envs._native import leg_torques

    rng = np.random.default_rng(3)
    lim = 2.7
    eye = np.broadcast_to(np.eye(3), (4, 3, 3))
    zeros = np.zeros((4, 3))
    stance = np.ones(4, dtype=bool)
    for _ in range(50):
        g = rng.uniform(-0.5, 0.5, 12)
        a = rng.uniform(-6.0, 6.0, 12)
        # All legs in stance with identity Jacobians: Jᵀf is the force itself.
        tau = leg_torques(zeros, zeros, eye, g, zeros, zeros, a.reshape(4, 3), stance, 600.0, 12.0, lim, 0.0)
        assert np.all(np.abs(tau) <= lim + 1e-12)
        for leg in range(4):
            sl = slice(3 * leg, 3 * leg + 3)
            scaled = tau[sl] - g[sl]
            s = np.dot(scaled, a[sl]) / np.dot(a[sl], a[sl])
            np.testing.assert_allclose(scaled, s * a[sl], atol=1e-12)    # same direction
            assert 0.0 <= s <= 1.0
            if np.abs(a[sl] + g[sl]).max() > lim:
                assert np.abs(tau[sl]).max() == pytest.approx(lim)
            else:
                assert s == pytest.approx(1.0)


@pytest.mark.parametrize("joint", [0, 7, 11])
@pytest.mark.parametrize("bad", ["nan", "fast"])
def test_a_bad_joint_state_latches_pure_damping(joint, bad):
    """A NaN joint velocity anywhere, or a joint faster than ``fault_joint_speed``, switches
    the controller to ``τ = −Kd_damp·q̇`` (NaN as 0) for good, counted once."""
    from envs.kinematics import Kinematics
    from envs.sim import SimState, Solo12Sim

    cfg = ControllerConfig()
    with Solo12Sim() as sim:
        state = sim.reset()
        ctrl = LocomotionController(cfg, Kinematics())
        ctrl.reset(state)
        for _ in range(30):                            # walking normally first
            tau = ctrl.step(state)
            sim.step(tau)
            state = sim.state()
        assert not ctrl.fault and np.abs(tau).max() > 0.1
        bad_state = SimState(state.vector.copy(), state.t)
        bad_state.dq[joint] = np.nan if bad == "nan" else 1.01 * cfg.fault_joint_speed
        dq = bad_state.dq
        tau = ctrl.step(bad_state)
        assert ctrl.fault and ctrl.stats.faults == 1
        expected = np.clip(-cfg.kd_damp * np.nan_to_num(dq), -cfg.torque_limit, cfg.torque_limit)
        np.testing.assert_array_equal(tau, expected)
        tau = ctrl.step(state)                         # latched: a sane state stays damped
        np.testing.assert_array_equal(tau, np.clip(-cfg.kd_damp * state.dq, -cfg.torque_limit, cfg.torque_limit))
        assert ctrl.stats.faults == 1
