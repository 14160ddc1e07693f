"""Solo12Footstep-v0: Gymnasium API, determinism, vector envs, argument checks, foothold
helpers, pushes, decision modes and rendering. Short episodes only (the file runs in about a
minute on 2 cores)."""

from __future__ import annotations

import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pybullet as p
import pytest
import torch

import envs  # noqa: F401  (registers Solo12Footstep-v0)
from envs.controller import ControllerConfig
from envs.footstep_env import DEFAULT_REWARD_WEIGHTS, OBS_LAYOUT, Solo12FootstepEnv
from mpc.heuristic import heuristic_footholds

torch.set_num_threads(1)

ZERO = np.zeros(8, dtype=np.float32)


def _connected_clients() -> int:
    return sum(1 for cid in range(256) if p.getConnectionInfo(physicsClientId=cid)["isConnected"])


def _rollout(env, seed, actions):
    obs, info = env.reset(seed=seed)
    observations, rewards = [obs], []
    for a in actions:
        obs, reward, term, trunc, info = env.step(a)
        observations.append(obs)
        rewards.append(reward)
        assert not term
    return np.array(observations), np.array(rewards)


@pytest.fixture(scope="module")
def env():
    e = Solo12FootstepEnv()
    yield e
    e.close()


# --------------------------------------------------------------------------- registration
def test_registration_and_light_import():
    spec = gym.spec("Solo12Footstep-v0")
    assert spec.entry_point == "envs.footstep_env:Solo12FootstepEnv"
    assert spec.max_episode_steps == 62 == math.floor(10.0 / 0.16)
    for env_id in ("Solo12Footstep-v0", "envs:Solo12Footstep-v0"):
        e = gym.make(env_id)
        assert isinstance(e.unwrapped, Solo12FootstepEnv)
        e.close()
    code = "import sys, envs, gymnasium as g; g.spec('Solo12Footstep-v0'); print('pybullet' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"  # registration does not import the simulator


# --------------------------------------------------------------------------- Gymnasium API
@pytest.mark.slow
def test_check_env_rgb_array():
    from gymnasium.utils.env_checker import check_env

    e = Solo12FootstepEnv(render_mode="rgb_array")
    check_env(e)  # includes the render check of the rgb_array mode
    e.close()


@pytest.mark.slow
def test_check_env_registered():
    from gymnasium.utils.env_checker import check_env

    e = gym.make("Solo12Footstep-v0")
    # With a spec, check_env also makes the env in every declared render mode, and "human"
    # opens the PyBullet GUI (no display here): the rgb_array render is checked above.
    check_env(e.unwrapped, skip_render_check=True)
    e.close()


def test_spaces_and_truncation_through_time_limit():
    e = gym.make("Solo12Footstep-v0", episode_seconds=0.5, max_episode_steps=-1)
    assert e.observation_space.shape == (67,) and e.observation_space.dtype == np.float32
    assert e.action_space == gym.spaces.Box(-1, 1, (8,), np.float32)
    # every part but the height scan (appended off flat ground only, tests/test_env_terrain.py)
    assert sum(s.stop - s.start for k, s in OBS_LAYOUT.items() if k != "height_scan") == 67
    obs, info = e.reset(seed=3)
    assert obs in e.observation_space
    steps = 0
    while True:
        obs, reward, term, trunc, info = e.step(ZERO)
        steps += 1
        assert isinstance(reward, float) and obs in e.observation_space
        assert math.isclose(sum(info["reward_terms"].values()), reward, rel_tol=1e-12, abs_tol=1e-12)
        assert set(info["reward_terms"]) == set(DEFAULT_REWARD_WEIGHTS) == set(info["reward_raw"])
        if term or trunc:
            break
    assert trunc and not term and steps == 3 == e.unwrapped.max_decisions  # 0.5 s / 0.16 s
    assert info["t"] == pytest.approx(0.48)
    e.close()


# --------------------------------------------------------------------------- determinism
@pytest.mark.slow
def test_determinism_same_seed_same_actions():
    actions = np.random.default_rng(0).uniform(-1, 1, (5, 8)).astype(np.float32)
    a = Solo12FootstepEnv()
    b = Solo12FootstepEnv()
    try:
        obs_a, rew_a = _rollout(a, 7, actions)
        _rollout(b, 1, actions[::-1])  # another episode first: resets must not carry history
        obs_b, rew_b = _rollout(b, 7, actions)
    finally:
        a.close()
        b.close()
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(rew_a, rew_b)


def test_scenario_depends_on_seed_only(env):
    kwargs = dict(push_impulse_range=(0.5, 1.5), friction_range=(0.5, 1.0), command_change_prob=0.5)
    e = Solo12FootstepEnv(decision="cycle", **kwargs)
    f = Solo12FootstepEnv(**kwargs)
    try:
        _, info_e = e.reset(seed=11)
        e.step(np.ones(8))
        _, info_f = f.reset(seed=11)
        _, _, _, _, info_f = f.step(-np.ones(8))
        assert info_e["scenario"] == info_f["scenario"]  # other policy, other decision mode
        scen = info_f["scenario"]
        assert set(scen) == {"command", "command_changes", "friction", "added_mass", "pushes", "joint_noise"}
        assert 0.5 <= scen["friction"] <= 1.0 and f.sim.friction == scen["friction"]
        assert len(scen["pushes"]) >= 3 and all(t < 10.0 for t, _, _ in scen["pushes"])
        assert all(0.5 <= math.hypot(ix, iy) <= 1.5 for _, ix, iy in scen["pushes"])
        assert all(t in (1, 2, 3, 4, 5, 6, 7, 8, 9) for t, *_ in scen["command_changes"])
        _, info_g = f.reset(seed=12)
        assert info_g["scenario"] != scen
        _, info_h = f.reset(seed=11, options={"command": (0.1, 0.0, 0.0)})
        assert info_h["scenario"]["command"] == (0.1, 0.0, 0.0)
        assert info_h["scenario"]["pushes"] == scen["pushes"]  # other draws unchanged
    finally:
        e.close()
        f.close()


def test_added_mass_rebuilds_sim_without_leaking_clients():
    before = _connected_clients()
    e = Solo12FootstepEnv(added_mass_range=(0.2, 0.6))
    masses = []
    for seed in range(3):
        _, info = e.reset(seed=seed)
        m = info["scenario"]["added_mass"]
        assert 0.2 <= m <= 0.6
        assert e.sim.total_mass == pytest.approx(2.5 + m, abs=2e-3)
        masses.append(m)
        assert _connected_clients() == before + 1
    e.step(ZERO)
    assert len(set(masses)) == 3
    e.close()
    e.close()  # idempotent
    assert _connected_clients() == before


# --------------------------------------------------------------------------- vector envs
@pytest.mark.slow
def test_async_vector_env_matches_single_env():
    venv = gym.vector.AsyncVectorEnv([lambda: gym.make("Solo12Footstep-v0")] * 2)
    try:
        obs, infos = venv.reset(seed=[0, 1])
        assert obs.shape == (2, 67) and obs.dtype == np.float32
        vec_obs = [obs[0]]
        for _ in range(3):
            obs, rewards, term, trunc, infos = venv.step(np.zeros((2, 8), dtype=np.float32))
            vec_obs.append(obs[0])
            assert rewards.shape == (2,) and not term.any()
    finally:
        venv.close()
    single, _ = _rollout(Solo12FootstepEnv(), 0, [ZERO] * 3)
    np.testing.assert_array_equal(np.array(vec_obs), single)


@pytest.mark.slow
def test_sb3_subproc_vec_env_ppo():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import SubprocVecEnv

    # SB3 starts workers with forkserver: "envs:" makes gym.make import the package there.
    venv = SubprocVecEnv([lambda: gym.make("envs:Solo12Footstep-v0")] * 2)
    try:
        venv.seed(0)
        obs = venv.reset()
        assert obs.shape == (2, 67)
        model = PPO("MlpPolicy", venv, n_steps=8, batch_size=16, n_epochs=1, device="cpu", seed=0)
        model.learn(total_timesteps=16)
        action, _ = model.predict(obs, deterministic=True)
        obs, rewards, dones, infos = venv.step(action)
        assert obs.shape == (2, 67) and np.all(np.isfinite(rewards))
        assert "liftoff" in infos[0] and "reward_terms" in infos[0]
    finally:
        venv.close()


# --------------------------------------------------------------------------- bad input
def test_bad_actions(env):
    with pytest.raises(RuntimeError, match="reset"):
        Solo12FootstepEnv().step(ZERO)
    env.reset(seed=0)
    for bad in (np.zeros(7), np.zeros((4, 2)), np.zeros(9), "abc"):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)
    for value in (np.nan, np.inf, -np.inf):
        a = np.zeros(8)
        a[3] = value
        with pytest.raises(ValueError, match="action"):
            env.step(a)
    _, _, _, _, info = env.step(np.full(8, 3.0))  # clipped, counted for the applied feet
    assert info["action_clipped"] == 4  # two lifting feet × (x, y)
    assert np.array_equal(info["liftoff"], [True, False, False, True])  # next: FL + HR


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(decision="foot"), "decision"),
        (dict(collision="boxes"), "collision"),
        (dict(render_mode="video"), "render_mode"),
        (dict(episode_seconds=0.0), "episode_seconds"),
        (dict(action_scale=-0.1), "action_scale"),
        (dict(command_range=((0.5, 0.1), (0, 0), (0, 0))), "command_range"),
        (dict(command_range=((0, 0), (0, 0), (-3.0, 0))), "command_range"),
        (dict(command_range=((0, 0), (0, 0))), "command_range"),
        (dict(command_change_prob=1.5), "command_change_prob"),
        (dict(push_impulse_range=(2.0, 1.0)), "push_impulse_range"),
        (dict(push_impulse_range=(0.0, 25.0)), "push_impulse_range"),
        (dict(push_interval_range=(3.0, 1.0)), "push_interval_range"),
        (dict(push_interval_range=(0.0, 1.0)), "push_interval_range"),
        (dict(friction_range=(1.0, 0.5)), "friction_range"),
        (dict(friction_range=(0.0, 0.5)), "friction_range"),
        (dict(added_mass_range=(0.5, 0.1)), "added_mass_range"),
        (dict(added_mass_range=(-0.1, 0.1)), "added_mass_range"),
        (dict(init_noise=-0.01), "init_noise"),
        (dict(reward_weights={"speed": 1.0}), "reward_weights"),
        (dict(reward_weights={"alive": float("nan")}), "reward_weights"),
        (dict(tracking_sigma=(0.0, 0.1)), "tracking_sigma"),
        (dict(controller_config="trot"), "controller_config"),
        # numbers only: no strings, bools or complex numbers converted behind the caller's back
        (dict(action_scale="0.1"), "action_scale"),
        (dict(action_scale=True), "action_scale"),
        (dict(command_change_prob=True), "command_change_prob"),
        (dict(init_noise=0.01 + 0j), "init_noise"),
        (dict(friction_range=("0.5", "1.0")), "friction_range"),
        (dict(command_range=(("0", "1"), (0, 0), (0, 0))), "command_range"),
        (dict(tracking_sigma=(0.05, 1j)), "tracking_sigma"),
        (dict(reward_weights={"alive": "1"}), "reward_weights"),
        # at least one decision per episode
        (dict(episode_seconds=0.01), "episode_seconds"),
        (dict(episode_seconds=0.15), "episode_seconds"),
        (dict(decision="cycle", episode_seconds=0.01), "episode_seconds"),
    ],
)
def test_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        Solo12FootstepEnv(**kwargs)


def test_bad_controller_config_and_options(env):
    with pytest.raises(ValueError, match="controller_config"):
        Solo12FootstepEnv(controller_config=ControllerConfig(planner="mpc"))
    with pytest.raises(ValueError, match="controller_config"):
        Solo12FootstepEnv(controller_config=ControllerConfig(gait="static"))
    with pytest.raises(ValueError, match="options"):
        env.reset(seed=0, options={"friction": 0.5})
    with pytest.raises(ValueError, match="command"):
        env.reset(seed=0, options={"command": (5.0, 0.0, 0.0)})


def test_episode_seconds_allows_one_decision_at_least():
    with pytest.raises(ValueError) as exc:
        Solo12FootstepEnv(episode_seconds=0.01)
    assert "episode_seconds" in str(exc.value) and "[0.16, 600]" in str(exc.value)
    with pytest.raises(ValueError, match=r"episode_seconds .*\[0\.02, 600\]"):
        Solo12FootstepEnv(decision="cycle", episode_seconds=0.01)
    e = Solo12FootstepEnv(episode_seconds=0.16)
    try:
        assert e.max_decisions == 1
        e.reset(seed=0)
        _, _, term, trunc, info = e.step(ZERO)
        assert (term, trunc) == (False, True) and info["t"] == pytest.approx(0.16)
    finally:
        e.close()
    c = Solo12FootstepEnv(decision="cycle", episode_seconds=0.02)
    assert c.max_decisions == 1
    c.close()


def test_bad_reset_options_name_the_option(env):
    for options in ({"command": "fast"}, {"command": (1.0, 2.0)}, {"command": (0.1, float("nan"), 0.0)},
                    {"command": (5.0, 0.0, 0.0)}, {"command": (0.1, 0.0, 1j)}, {"command": (True, 0, 0)}):
        with pytest.raises(ValueError) as exc:
            env.reset(seed=0, options=options)
        message = str(exc.value)
        assert 'options["command"]' in message and "three finite numbers" in message, message
        assert "(1.5, 1.0, 2.0)" in message, message
    with pytest.raises(ValueError, match="unknown key.*'vx'"):
        env.reset(seed=0, options={"vx": 1})
    for options in ([("command", (0.1, 0, 0))], "command"):
        with pytest.raises(ValueError, match="options must be a dict or None"):
            env.reset(seed=0, options=options)
    _, info = env.reset(seed=0, options={"command": np.array([0.2, 0, 0], dtype=np.float32)})
    assert info["scenario"]["command"] == (pytest.approx(0.2), 0.0, 0.0)
    env.reset(seed=0, options={"command": None})   # None: the drawn command
    env.reset(seed=0, options={})


def test_non_real_actions_are_refused(env):
    env.reset(seed=0)
    for bad in (np.array([1j] * 8), np.zeros(8, dtype=complex), np.ones(8, dtype=bool), ["0.1"] * 8,
                [None] * 8):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)
        with pytest.raises(ValueError, match="action"):
            env.unwrapped.action_to_footholds(bad)
    with pytest.raises(ValueError, match="world_xy"):
        env.footholds_to_action(np.zeros((4, 2), dtype=complex))
    env.step(np.zeros(8, dtype=int))   # integers are numbers


def test_step_after_the_end_raises_until_reset():
    # truncation: one decision per episode
    e = Solo12FootstepEnv(episode_seconds=0.16)
    try:
        e.reset(seed=0)
        assert e.step(ZERO)[3]
        for _ in range(2):   # and stays refused
            with pytest.raises(RuntimeError, match=r"truncated.*call reset\(\)"):
                e.step(ZERO)
        e.reset(seed=1)
        assert e.step(ZERO)[3]   # a new episode steps again
    finally:
        e.close()
    # termination: an 8-10 N·s push (the robot weighs 2.5 kg) topples the zero-action walk
    f = Solo12FootstepEnv(push_impulse_range=(8.0, 10.0), push_interval_range=(0.1, 0.2))
    try:
        f.reset(seed=11)
        for _ in range(8):
            _, _, term, trunc, info = f.step(ZERO)
            if term:
                break
        assert term and not trunc and info["fallen"]
        with pytest.raises(RuntimeError, match=r"terminated: the robot fell .*call reset\(\)"):
            f.step(ZERO)
        assert f.render() is None and f.settable_feet().shape == (4,)   # reading still works
        f.reset(seed=11)
        assert not f.step(ZERO)[2]
    finally:
        f.close()


def test_parts_of_the_split_env():
    from envs.footstep import OBS_FIELDS, OBS_SIZE, Scenario
    from envs.footstep.observation import TERRAIN_OBS_FIELDS, TERRAIN_OBS_SIZE
    from envs.footstep.gait_tables import GaitTables
    from mpc.gait import gait_contacts, make_gait

    # the layout is the table of sizes, contiguous, in the documented order
    assert [name for name, _ in OBS_FIELDS + TERRAIN_OBS_FIELDS] == list(OBS_LAYOUT)
    assert OBS_SIZE == 67 and OBS_LAYOUT["prev_action"] == slice(59, 67)
    assert TERRAIN_OBS_SIZE == 167 and OBS_LAYOUT["height_scan"] == slice(67, 167)
    start = 0
    for name, size in OBS_FIELDS + TERRAIN_OBS_FIELDS:
        assert OBS_LAYOUT[name] == slice(start, start + size)
        start += size
    # the scenario: a frozen record whose to_dict() is info["scenario"]
    e = Solo12FootstepEnv(push_impulse_range=(0.5, 1.0), command_change_prob=0.5)
    try:
        assert e.scenario is None
        _, info = e.reset(seed=5)
        scen = e.scenario
        assert isinstance(scen, Scenario) and scen.to_dict() == info["scenario"]
        assert list(info["scenario"]) == ["command", "command_changes", "friction", "added_mass", "pushes",
                                          "joint_noise"]
        assert type(info["scenario"]) is dict and info["scenario"] is not scen.to_dict()
        with pytest.raises(AttributeError):
            scen.friction = 0.1
        # the default trot: lift-offs every 8 nodes, FR + HL at node 0
        g = GaitTables.from_contacts(gait_contacts(make_gait("trot", 16)), 0.02)
        assert g.N == 16 and list(np.flatnonzero(g.liftoff_any)) == [0, 8]
        assert np.array_equal(g.liftoff[0], [False, True, True, False])
        assert set(g.next_liftoff_gap[[0, 8]]) == {8}
    finally:
        e.close()


# --------------------------------------------------------------------------- footholds
def test_foothold_helpers_round_trip_and_nominal(env):
    obs, info = env.reset(seed=4)
    for _ in range(3):
        obs, _, _, _, info = env.step(ZERO)
    rng = np.random.default_rng(1)
    a = rng.uniform(-1, 1, 8).astype(np.float32)
    world = env.action_to_footholds(a)
    np.testing.assert_allclose(env.footholds_to_action(world), a, atol=1e-6)
    target = env.nominal_footholds() + rng.uniform(-0.3, 0.3, (4, 2))  # beyond the scale too
    np.testing.assert_allclose(env.action_to_footholds(np.clip(env.footholds_to_action(target), -1, 1)),
                               env.action_to_footholds(env.footholds_to_action(target)))
    inside = env.nominal_footholds() + rng.uniform(-0.07, 0.07, (4, 2))
    np.testing.assert_allclose(env.action_to_footholds(env.footholds_to_action(inside)), inside, atol=1e-7)
    np.testing.assert_allclose(env.action_to_footholds(ZERO), info["nominal_footholds"])
    assert env.footholds_to_action(inside).dtype == np.float32
    with pytest.raises(ValueError, match="world_xy"):
        env.footholds_to_action(np.zeros((4, 3)))
    # The nominal is the controller's heuristic foothold from the measured state (velocity
    # feedback, anchor-corrected command), landing at each foot's next touchdown.
    from envs.kinematics import Kinematics
    from mpc.heuristic import heuristic_footholds
    ctrl = env.controller
    pre = ctrl.preview(env.sim.state(), Kinematics())
    x0 = pre.x0
    cfg = ctrl.config
    heur = heuristic_footholds(x0[:2], x0[5], x0[6:9], x0[11], pre.command, ctrl.shoulders_base,
                               info["stance_duration"], info["time_to_touchdown"], height=cfg.height,
                               k=cfg.k_heuristic, max_offset=cfg.max_offset)
    np.testing.assert_allclose(info["nominal_footholds"], heur, atol=1e-12)
    # The command footholds are each shoulder's ground projection at mid-stance under the
    # constant command (integrate the twist numerically from the measured base pose), plus
    # the capture-point term at the commanded velocity.
    st = env.sim.state()
    cmd = info["command_in_effect"]
    t_mid = info["time_to_touchdown"] + 0.5 * info["stance_duration"]
    expected = np.zeros((4, 2))
    for i in range(4):
        xy, yaw, n = st.base_pos[:2].copy(), info["base_yaw"], 4000
        h = t_mid[i] / n
        for _ in range(n):                       # midpoint rule on the constant twist
            mid = yaw + 0.5 * h * cmd[2]
            xy += h * np.array([math.cos(mid) * cmd[0] - math.sin(mid) * cmd[1],
                                math.sin(mid) * cmd[0] + math.cos(mid) * cmd[1]])
            yaw += h * cmd[2]
        h = env.controller.config.height
        sh = env.controller.shoulders_base[i] + 0.5 * math.sqrt(h / 9.81) * np.array([cmd[1] * cmd[2], -cmd[0] * cmd[2]])
        expected[i] = xy + [math.cos(yaw) * sh[0] - math.sin(yaw) * sh[1], math.sin(yaw) * sh[0] + math.cos(yaw) * sh[1]]
    np.testing.assert_allclose(env.command_footholds(), expected, atol=1e-8)
    assert np.allclose(info["time_to_touchdown"][info["liftoff"]], 0.16)
    assert np.allclose(info["stance_duration"], 0.16)


@pytest.mark.slow
@pytest.mark.parametrize("decision", ["step", "cycle"])
def test_nominal_along_predicts_the_nominal_that_fixes_each_target(decision):
    """Given the base states of the cycles that follow a decision, ``nominal_along`` gives
    the nominal the controller adds each offset to when it last sets the target: with the
    zero action that is the target itself (the motion replayed from a first run)."""
    def to_decision(env):
        env.reset(seed=3, options={"command": (0.35, 0.1, 0.4)})
        for _ in range(6 if decision == "step" else 40):
            env.step(ZERO)

    env = Solo12FootstepEnv(decision=decision)
    to_decision(env)
    seen, states = [], []

    def record_cycle_state(tick, state):          # each MPC cycle builds a new x0 array
        x0 = env.controller.x0
        if not seen or x0 is not seen[-1]:
            seen.append(x0)
            states.append(x0.copy())

    env.frame_callback = record_cycle_state
    settable = env.settable_feet()
    decision_nominal = env.nominal_footholds()
    _, _, term, _, info = env.step(ZERO)
    assert not term and settable.any()
    targets = info["targets"][settable]
    env.frame_callback = None
    to_decision(env)
    nominal, yaw = env.nominal_along(np.array(states))
    err = np.abs(nominal[settable] - targets).max()
    # Not exact: the controller corrects the command by the odometry anchor at every cycle.
    assert err < 2e-3
    if decision == "step":          # the decision's own nominal misses by the velocity change
        assert np.abs(decision_nominal[settable] - targets).max() > 5 * err
    else:
        np.testing.assert_allclose(nominal, decision_nominal, atol=1e-12)
    with pytest.raises(ValueError, match="states"):
        env.nominal_along(np.zeros((3, 11)))
    env.close()


@pytest.mark.slow
@pytest.mark.parametrize("track_nominal", [False, True])
def test_chosen_footholds_are_where_the_feet_land(track_nominal):
    env = Solo12FootstepEnv(track_nominal=track_nominal)
    env.reset(seed=2, options={"command": (0.2, 0.0, 0.0)})
    for _ in range(3):
        _, _, _, _, info = env.step(ZERO)
    rng = np.random.default_rng(5)
    for _ in range(4):
        lifting = info["liftoff"]
        a = rng.uniform(-0.6, 0.6, 8).astype(np.float32)
        chosen = env.action_to_footholds(a)
        _, _, term, _, info = env.step(a)
        assert not term
        # After the step the feet that lifted off have landed on their targets: exactly the
        # decision's when the target is fixed; otherwise the offset rides on the heuristic
        # re-computed every cycle (its velocity feedback moves it; the exact rule is
        # test_controller.py::test_foothold_offsets_ride_on_the_heuristic_every_cycle).
        if not track_nominal:
            np.testing.assert_allclose(info["targets"][lifting], chosen[lifting], atol=1e-12)
        landed = env.sim.foot_positions()[lifting, :2]
        # Within 3 cm: the env's force MPC weighs roll/pitch (the footstep MPC's cost), which
        # makes the trot far more push-robust but lands feet up to 3 cm off (vs < 2 cm).
        np.testing.assert_allclose(landed, info["targets"][lifting], atol=0.03)
    env.close()


# --------------------------------------------------------------------------- episodes
@pytest.mark.slow
def test_zero_action_walks_without_falling():
    e = Solo12FootstepEnv(episode_seconds=3.0)
    obs, info = e.reset(seed=1)
    steps = 0
    while True:
        obs, reward, term, trunc, info = e.step(ZERO)
        steps += 1
        assert not term, f"fell at t={info['t']:.2f}"
        assert info["reward_raw"]["alive"] == 1.0
        if trunc:
            break
    assert steps == 18  # floor(3 / 0.16)
    assert obs[OBS_LAYOUT["base_height"]][0] > 0.18
    assert info["reward_raw"]["lin_vel"] > 0.5
    e.close()


@pytest.mark.slow
def test_pushes_applied_at_scheduled_times():
    e = Solo12FootstepEnv(push_impulse_range=(1.0, 1.0), push_interval_range=(0.3, 0.5), episode_seconds=1.5)
    q = Solo12FootstepEnv(episode_seconds=1.5)  # same seed, no pushes: the reference motion
    try:
        _, info = e.reset(seed=3)
        q.reset(seed=3)
        schedule = info["scenario"]["pushes"]
        assert 2 <= len(schedule) <= 5
        calls = []
        apply = e.sim.apply_push
        e.sim.apply_push = lambda impulse: (calls.append((e.sim.t, *impulse)), apply(impulse))
        applied, t_prev = [], 0.0
        while True:
            _, _, term, trunc, info = e.step(ZERO)
            for t, ix, iy in info["pushes_applied"]:
                assert t_prev - 1e-9 <= t < info["t"]
            applied += info["pushes_applied"]
            t_prev = info["t"]
            if term or trunc:
                break
        assert tuple(applied) == schedule
        assert [(round(t, 9), ix, iy) for t, ix, iy, _ in calls] == [(round(t, 9), ix, iy) for t, ix, iy in schedule]
        # The push really moves the base: right after the first one the velocity differs from
        # the unpushed twin by about impulse / mass.
        e2 = Solo12FootstepEnv(push_impulse_range=(1.0, 1.0), push_interval_range=(0.3, 0.5),
                               decision="cycle", episode_seconds=1.5)
        q2 = Solo12FootstepEnv(decision="cycle", episode_seconds=1.5)
        e2.reset(seed=3)
        q2.reset(seed=3)
        t_push, ix, iy = schedule[0]
        while True:
            _, _, _, _, info = e2.step(ZERO)
            q2.step(ZERO)
            if info["pushes_applied"]:
                break
        dv = e2.sim.state().base_lin_vel[:2] - q2.sim.state().base_lin_vel[:2]
        expected = np.array([ix, iy]) / e2.sim.total_mass
        assert np.dot(dv, expected) / np.dot(expected, expected) > 0.5
        e2.close()
        q2.close()
    finally:
        e.close()
        q.close()


@pytest.mark.slow
@pytest.mark.parametrize("t_lock", [None, 0.07])
def test_cycle_decisions_are_20ms_and_lock_targets(t_lock):
    """One decision per MPC cycle; applied entries reach the controller. A target locks
    ``t_lock`` before touchdown (a locked foot is not settable and keeps its target); by
    default (``HEURISTIC_LOCK_TIME`` = 0) none locks: every foot in the air is settable."""
    cfg = ControllerConfig(force_params=None, t_lock=t_lock)
    e = Solo12FootstepEnv(decision="cycle", episode_seconds=1.0, controller_config=cfg)
    try:
        obs, info = e.reset(seed=0)
        assert e.metadata["render_fps"] == pytest.approx(50.0)
        assert np.array_equal(info["settable"], info["liftoff"])  # FR, HL lift off first
        t = info["t"]
        locked_seen = False
        steps = 0
        rng = np.random.default_rng(0)
        while True:
            settable = info["settable"]
            assert np.array_equal(e.settable_feet(), settable)
            a = rng.uniform(-0.5, 0.5, 8)
            chosen = e.action_to_footholds(a)
            before = info["targets"].copy()
            obs, _, term, trunc, info = e.step(a)
            steps += 1
            assert info["decision_ticks"] == 20 and info["t"] == pytest.approx(t + 0.02)
            t = info["t"]
            swinging = ~e.controller.stance
            # Applied entries reach the controller; a locked foot keeps its target.
            np.testing.assert_allclose(info["targets"][settable & swinging], chosen[settable & swinging])
            locked = swinging & ~settable
            if locked.any():
                locked_seen = True
                np.testing.assert_array_equal(info["targets"][locked], before[locked])
            if term or trunc:
                break
        assert locked_seen == (t_lock is not None) and trunc and not term and steps == 50
    finally:
        e.close()


@pytest.mark.slow
def test_command_changes_once_per_second():
    e = Solo12FootstepEnv(command_change_prob=1.0, episode_seconds=2.5)
    try:
        _, info = e.reset(seed=0)
        changes = info["scenario"]["command_changes"]
        assert [c[0] for c in changes] == [1.0, 2.0]
        seen = []
        while True:
            obs, _, _, trunc, info = e.step(ZERO)
            seen.append((info["t"], tuple(info["command"])))
            np.testing.assert_array_equal(obs[OBS_LAYOUT["command"]], info["command"].astype(np.float32))
            if trunc:
                break
        assert seen[0][1] == info["scenario"]["command"]
        assert seen[-1][1] == changes[-1][1:]
    finally:
        e.close()


# --------------------------------------------------------------------------- rendering
def test_rgb_array_render_draws_footholds():
    e = gym.make("Solo12Footstep-v0", render_mode="rgb_array")
    try:
        e.reset(seed=0)
        e.step(ZERO)
        img = e.render()
        assert img.shape == (240, 320, 3) and img.dtype == np.uint8
        for colour in ([230, 30, 30], [30, 200, 30], [30, 90, 240], [240, 200, 20]):
            assert np.all(img == colour, axis=2).sum() >= 9  # a marker per foot
        assert Solo12FootstepEnv().render() is None  # no render mode
    finally:
        e.close()


def _heuristic_expert(env, info):
    """Raibert + capture-point footholds from the documented state (controller, sim, info)."""
    ctrl, st = env.controller, env.sim.state()
    cfg = ctrl.config
    return heuristic_footholds(st.base_pos[:2], info["base_yaw"], st.base_lin_vel, st.base_ang_vel[2],
                               info["command_in_effect"], ctrl.shoulders_base, info["stance_duration"],
                               info["time_to_touchdown"], height=cfg.height, k=cfg.k_heuristic,
                               max_offset=cfg.max_offset)


@pytest.mark.slow
def test_planner_expert_through_the_documented_state():
    e = gym.make("Solo12Footstep-v0", episode_seconds=5.0, max_episode_steps=-1)
    try:
        _, info = e.reset(seed=10)  # a fast turn (wz 0.56 rad/s): zero actions fall here
        u = e.unwrapped
        while True:
            action = u.footholds_to_action(_heuristic_expert(u, info))
            _, _, term, trunc, info = e.step(action)
            assert not term, f"expert fell at t={info['t']:.2f}"
            if trunc:
                break
        assert info["reward_raw"]["lin_vel"] > 0.5
    finally:
        e.close()


def test_force_mpc_plans_with_the_chosen_footholds():
    e = Solo12FootstepEnv(decision="cycle")
    try:
        _, info = e.reset(seed=0)
        rng = np.random.default_rng(2)
        for _ in range(6):
            settable = info["settable"]
            chosen = e.action_to_footholds(rng.uniform(-0.8, 0.8, 8))
            _, _, _, _, info = e.step(e.footholds_to_action(chosen))
            plan = e.controller.plan
            first = plan.landing[0] & ~e.controller.stance & settable
            assert first.any()
            # The MPC's first landing of the feet in the air is the env's target, not the
            # controller's own heuristic one.
            np.testing.assert_allclose(plan.footholds[0, first], chosen[first], atol=1e-6)
    finally:
        e.close()


def test_old_controllers_are_freed_without_the_cyclic_gc(env):
    import gc
    import weakref

    env.reset(seed=0)
    env.step(ZERO)
    old = weakref.ref(env.controller)
    gc.disable()
    try:
        env.reset(seed=1)
        assert old() is None  # no reference cycle keeps the last episode's solver alive
    finally:
        gc.enable()


@pytest.mark.slow
def test_zero_action_is_walk_heuristic_on_the_replayed_scenario():
    """The action reference is the heuristic planner's own foothold: a zero-action episode and
    ``run_walk(planner="heuristic")`` on its scenario (pushes, friction, joint noise) are the
    same simulation, to the bit (the env never loses to walk through its action semantics)."""
    from envs.walking import run_walk, scenario_walk_kwargs
    from train.suites import make_env, suite_kwargs

    env = make_env(suite_kwargs("pushes", {"episode_seconds": 1.6, "push_interval_range": (0.4, 0.6),
                                           "friction_range": (0.6, 0.9)}))
    try:
        _, info = env.reset(seed=5)
        scenario = info["scenario"]
        assert scenario["pushes"]
        while True:
            _, _, term, trunc, info = env.step(ZERO)
            if term or trunc:
                break
        pos = env.unwrapped.sim.state().base_pos
    finally:
        env.close()
    walk = run_walk("heuristic", duration=info["t"], config=env.unwrapped.controller_config,
                    **scenario_walk_kwargs(scenario))
    np.testing.assert_array_equal(walk.base_pos[-1], pos)


def test_suite_scenario_and_its_errors():
    from train.suites import suite_scenario

    scenario, seconds = suite_scenario("pushes:3")
    assert seconds == 10.0 and scenario["pushes"]
    env = Solo12FootstepEnv(push_impulse_range=(0.5, 1.5), push_interval_range=(2.0, 4.0))
    _, info = env.reset(seed=3)
    env.close()
    assert info["scenario"] == scenario
    for bad, msg in (("pushes", "SUITE:SEED"), ("pushes:x", "SUITE:SEED"), ("nope:1", "unknown suite 'nope'")):
        with pytest.raises(ValueError, match=msg):
            suite_scenario(bad)
