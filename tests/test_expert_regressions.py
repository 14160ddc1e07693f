"""Each cause of a fall found by the fall analysis (issue "The MPC must be an expert in the
env"), as the scenario that fell and now walks."""

import math

import numpy as np
import pytest

from agents import MPCExpert, ZeroPolicy
from envs.controller import HEURISTIC_LOCK_TIME, ControllerConfig
from envs.walking import run_walk, scenario_walk_kwargs
from train.suites import make_env, suite_kwargs, suite_scenario

pytestmark = pytest.mark.slow


def _episode(suite: str, seed: int, policy_cls, **env_kwargs):
    env = make_env({**suite_kwargs(suite), **env_kwargs})
    try:
        policy = policy_cls(env)
        obs, info = env.reset(seed=seed)
        while True:
            action, _ = policy.predict(obs)
            obs, _, term, trunc, info = env.step(action)
            if term or trunc:
                return term, info
    finally:
        env.close()


@pytest.mark.parametrize("seed", [778, 780])
def test_expert_walks_the_turning_walks_that_walk_survives(seed):
    """The expert fell at 7.9 s (778) and 7.3 s (780) in the env while the mpc planner walks
    both in ``walk``: its footholds were executed by a force MPC with another cost, and each
    decision solved from the lift-off point (the step cost pulled steps back). Now both MPCs
    share one cost and the expert re-plans as the controller does each cycle."""
    scenario, seconds = suite_scenario(f"flat:{seed}")
    assert abs(scenario["command"][2]) > 0.4          # turning, the case that failed
    assert not run_walk("mpc", duration=seconds, **scenario_walk_kwargs(scenario)).summary["fell"]
    fell, info = _episode("flat", seed, MPCExpert)
    assert not fell, f"fell at {info['t']:.2f} s ({info['fall_cause']})"


def test_expert_offsets_do_not_count_the_velocity_feedback_twice():
    """pushes:5014 fell at 6.16 s (upper leg on the ground). From the first second the
    expert's actions alternated between the box edges (±1 in x) and the forward velocity at
    lift-off between −0.2 and +0.7 m/s, a period-2 oscillation that grew until a push ended
    it: its footholds, planned with the velocity change it predicts, were expressed against
    the decision's nominal, and the controller's heuristic feedback then added that change
    again. Now the offsets are relative to the nominal of the cycle that fixes each target,
    predicted along the plan (``Solo12FootstepEnv.nominal_along``)."""
    env = make_env(suite_kwargs("pushes"))
    try:
        policy = MPCExpert(env)
        obs, info = env.reset(seed=5014)
        vx = []
        while True:
            action, _ = policy.predict(obs)
            obs, _, term, trunc, info = env.step(action)
            if 1.0 <= info["t"] <= 2.9:                        # before the first push
                vx.append(env.unwrapped.sim.state().base_lin_vel[0])
            if term or trunc:
                break
        assert not term, f"fell at {info['t']:.2f} s ({info['fall_cause']})"
        # The lift-off velocities of successive steps differ by < 0.3 m/s (were ≈ 0.7).
        assert np.max(np.abs(np.diff(vx))) < 0.3
    finally:
        env.close()


def test_mpc_recovers_a_forward_push_just_after_touchdown():
    """A 2.0 N·s forward push at gait phase 0 toppled the trot about its support diagonal
    (the stance legs saturated, per-joint clipping bent their forces and the trunk pitched):
    legs now scale as a whole and the footstep MPC weighs roll and pitch."""
    summary = run_walk("mpc", command=(0, 0, 0), duration=4.5, pushes=[(3.0, 2.0, 0.0)]).summary
    assert not summary["fell"]


def test_trot_at_one_metre_per_second():
    """1.0 m/s fell at 5.6 s (mpc): the hind feet lagged their swing (rising to 0.15 m) and
    landed late, and the trunk sank until a knee touched; the swing PD is now twice as stiff
    and the footstep MPC weighs height 40 (was 4)."""
    s = run_walk("mpc", command=(1.0, 0.0, 0.0), duration=20.0).summary   # bounds: last 10 s
    assert not s["fell"]
    assert s["vx_rmse"] <= 0.02 and s["vy_rmse"] <= 0.02 and s["wz_rmse"] <= 0.05


def test_expert_steps_out_of_a_strong_push():
    """pushes-hard seed 96008: a 3.2 N·s push at 2.08 s toppled the expert 0.2 s later (a hind
    upper leg on the ground) with an xy position weight of 20 (after a push the position error
    along the horizon dominated the plan) and a 0.7 friction pyramid (more than the
    torque-limited legs hold); with 2 and 0.5 it walks the episode. Measured with the swing
    target locked 0.07 s before touchdown, as here: with the targets open until touchdown (the
    default since) this mostly lateral push makes the hind-left upper leg touch the ground at
    2.3 s, for the expert and the zero action alike (a case the open targets lose; on the
    held-out pushes-hard seeds they gain 59 and lose 17). Measured without the stance-foot
    damping (``kd_stance`` 0, the default of the time): with it and the lock the expert falls
    at 2.35 s, by height."""
    scenario, _ = suite_scenario("pushes-hard:96008")
    first = scenario["pushes"][0]
    assert first[0] == pytest.approx(2.08, abs=0.01) and math.hypot(first[1], first[2]) > 3.0
    fell, info = _episode("pushes-hard", 96008, MPCExpert,
                          controller_config=ControllerConfig(force_params=None, t_lock=0.07, kd_stance=0.0))
    assert not fell, f"fell at {info['t']:.2f} s ({info['fall_cause']})"


@pytest.mark.parametrize("policy_cls", [lambda env: ZeroPolicy(), MPCExpert], ids=["zero", "mpc"])
def test_a_push_late_in_a_swing_retargets_the_landing(policy_cls):
    """pushes-hard seed 94021: a 2.75 N·s push at 2.33 s, in the last 0.07 s of a swing. With
    the target locked 0.07 s before touchdown (the former default) that foot landed where
    the pre-push state had put it, the next step came a whole step later, and both the
    heuristic (zero action) and the expert fell at 2.52 s; re-planned at every MPC cycle
    until touchdown (``HEURISTIC_LOCK_TIME`` = 0) both walk the episode. The locked case runs
    without the stance-foot damping, as then (``kd_stance`` 0): with it the zero action walks
    this seed even with the lock."""
    assert ControllerConfig().lock_time == HEURISTIC_LOCK_TIME == 0.0
    scenario, _ = suite_scenario("pushes-hard:94021")
    first = scenario["pushes"][0]
    assert first[0] == pytest.approx(2.33, abs=0.01) and math.hypot(first[1], first[2]) == pytest.approx(2.75, abs=0.01)
    locked_early = ControllerConfig(force_params=None, t_lock=0.07, kd_stance=0.0)
    fell, info = _episode("pushes-hard", 94021, policy_cls, controller_config=locked_early)
    assert fell and info["t"] < 2.6, f"t = {info['t']:.2f} s, fell: {fell}"
    fell, info = _episode("pushes-hard", 94021, policy_cls)
    assert not fell, f"fell at {info['t']:.2f} s ({info['fall_cause']})"
