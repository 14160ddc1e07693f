"""Policies of ``agents``: predict shapes, BC persistence, residual wrapper, DAgger, seeds."""

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

import envs  # noqa: F401  (registers the env)
from agents import (BCConfig, BCPolicy, DAggerConfig, HeuristicPolicy, MPCExpert, RandomPolicy,
                    ResidualWrapper, ZeroPolicy, dagger)
from train.seeds import TRAINING_SEED_BASE
from train.suites import suite_kwargs

KW = {"episode_seconds": 0.5}


def make(**kw):
    return gym.make("Solo12Footstep-v0", max_episode_steps=-1, **{**KW, **kw})


def _policies(env):
    return {"zero": ZeroPolicy(), "random": RandomPolicy(env.action_space, seed=0),
            "heuristic": HeuristicPolicy(env), "mpc": MPCExpert(env),
            "bc": BCPolicy(env.observation_space.shape[0], 8, BCConfig(epochs=0))}


@pytest.mark.parametrize("decision", ["step", "cycle"])
def test_predict_single_env(decision):
    env = make(decision=decision)
    obs, info = env.reset(seed=0)
    for name, pol in _policies(env).items():
        a, state = pol.predict(obs)
        assert a.shape == (8,) and a.dtype == np.float32 and state is None, name
        assert np.all(np.abs(a) <= 1.0) and np.all(np.isfinite(a)), name
    mpc = MPCExpert(env)
    for _ in range(3):
        a, _ = mpc.predict(obs)
        rec = mpc.last_record
        assert rec["footholds"].shape == (4, 2) and rec["forces"].shape == (4, 3)
        np.testing.assert_array_equal(rec["settable"], info["settable"])
        assert np.all(a.reshape(4, 2)[~info["settable"]] == 0)
        obs, _, term, trunc, info = env.step(a)
    env.close()


def test_predict_vecenv():
    venv = DummyVecEnv([make, make])
    venv.seed(0)
    obs = venv.reset()
    for name, pol in _policies(venv).items():
        a, _ = pol.predict(obs)
        assert a.shape == (2, 8), name
    obs, *_ = venv.step(MPCExpert(venv).predict(obs)[0])
    assert obs.shape == (2, 67)
    venv.close()


@pytest.mark.slow
def test_bc_save_load_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(64, 67)).astype(np.float32)
    act = np.tanh(obs[:, :8])
    pol = BCPolicy(67, 8, BCConfig(epochs=3, hidden=(32, 32), seed=1))
    losses = pol.fit(obs, act, mask=np.ones((64, 4), bool))
    assert len(losses) == 3 and np.all(np.isfinite(losses))
    pol.save(tmp_path / "m.pt")
    back = BCPolicy.load(tmp_path / "m.pt")
    assert back.config == pol.config
    np.testing.assert_array_equal(back.predict(obs)[0], pol.predict(obs)[0])
    np.testing.assert_array_equal(back.predict(obs[0])[0], pol.predict(obs[0])[0])
    with pytest.raises(FileNotFoundError):
        BCPolicy.load(tmp_path / "missing.pt")


@pytest.mark.slow
def test_residual_zero_reproduces_base():
    plain = make()
    base_plain = HeuristicPolicy(plain)
    obs, _ = plain.reset(seed=3)
    inner = make()
    wrapped = ResidualWrapper(inner, HeuristicPolicy(inner), residual_scale=0.5)
    wobs, winfo = wrapped.reset(seed=3)
    assert wrapped.observation_space.shape == (75,) and wobs.shape == (75,)
    for _ in range(3):
        a_base, _ = base_plain.predict(obs)
        np.testing.assert_allclose(wobs[:67], obs)
        np.testing.assert_allclose(wobs[67:], a_base)
        wobs, _, _, _, winfo = wrapped.step(np.zeros(8, dtype=np.float32))
        np.testing.assert_allclose(winfo["env_action"], a_base)
        obs, *_ = plain.step(a_base)
    np.testing.assert_allclose(wobs[:67], obs)
    plain.close(), wrapped.close()


class _Constant:
    """A policy that always answers ``value`` (clipped by the env to the action box)."""

    def __init__(self, value):
        self.value = np.full(8, value, dtype=np.float32)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return self.value, state


@pytest.mark.parametrize("policy, residual, action_abs, residual_abs", [
    (ZeroPolicy(), None, 0.0, None),
    (_Constant(2.0), None, 1.0, None),                 # clipped to the box
    (_Constant(1.0), ZeroPolicy(), 0.3, 0.3),          # full residual at scale 0.3 on the zero base
    (_Constant(1.0), _Constant(0.9), 1.0, 0.1),        # the base at 0.9: 0.9 + 0.3 clipped to 1
])
def test_evaluate_records_the_applied_action_and_the_residual(policy, residual, action_abs, residual_abs):
    from train.evaluate import run_episode

    env = make()
    if residual is not None:
        env = ResidualWrapper(env, residual, residual_scale=0.3)
    try:
        ep = run_episode(env, policy, seed=5)
    finally:
        env.close()
    assert ep["action_abs"] == pytest.approx(action_abs, abs=1e-6)
    assert ep["residual_abs"] == (None if residual_abs is None else pytest.approx(residual_abs, abs=1e-6))


@pytest.mark.slow
def test_dagger_one_iteration(tmp_path):
    env = make(episode_seconds=0.4)
    cfg = DAggerConfig(iterations=1, episodes_per_iteration=1, bc=BCConfig(epochs=2, hidden=(16,)))
    rng = np.random.default_rng(0)
    initial = (rng.normal(size=(8, 67)).astype(np.float32), np.zeros((8, 8), np.float32), np.ones((8, 4), bool))
    learner, hist = dagger(env, config=cfg, initial=initial, labels_path=tmp_path / "labels.npz")
    assert isinstance(learner, BCPolicy)
    assert hist[0]["labels"] > 8 and hist[0]["beta"] == 1.0
    saved = np.load(tmp_path / "labels.npz")       # the aggregate, initial data first
    assert saved["obs"].shape == (hist[0]["labels"], 67) and saved["masks"].shape == (hist[0]["labels"], 4)
    np.testing.assert_array_equal(saved["obs"][:8], initial[0])
    assert not list(tmp_path.glob("*.tmp*"))
    assert learner.predict(env.reset(seed=0)[0])[0].shape == (8,)
    env.close()


@pytest.mark.slow
def test_seeded_scenarios_identical_across_policies():
    kw = {"push_impulse_range": (1.0, 2.0), "friction_range": (0.5, 0.9), "added_mass_range": (0.0, 0.5)}
    scen = {}
    for name in ("heuristic", "mpc", "random"):
        env = make(**kw)
        pol = {"heuristic": HeuristicPolicy, "mpc": MPCExpert}.get(name)
        pol = pol(env) if pol else RandomPolicy(env.action_space, seed=5)
        out = []
        for seed in (11, 12):
            obs, info = env.reset(seed=seed)
            obs, _, _, _, info = env.step(pol.predict(obs)[0])
            out.append(info["scenario"])
        scen[name] = out
        env.close()
    assert scen["heuristic"] == scen["mpc"] == scen["random"]
    assert scen["mpc"][0] != scen["mpc"][1]


@pytest.mark.slow
def test_mpc_expert_episodes_do_not_depend_on_history():
    def actions(env, pol, seed):
        obs, _ = env.reset(seed=seed)
        out = []
        while True:
            a, _ = pol.predict(obs)
            out.append(a)
            obs, _, term, trunc, _ = env.step(a)
            if term or trunc:
                return np.array(out)

    env_a, env_b = make(), make()
    pol_a, pol_b = MPCExpert(env_a), MPCExpert(env_b)
    first = actions(env_a, pol_a, 7)
    actions(env_b, pol_b, 8)                      # another episode before
    np.testing.assert_array_equal(actions(env_b, pol_b, 7), first)
    env_a.close(), env_b.close()


def test_mpc_expert_does_not_fall_back_in_step_mode():
    """The expert's fixed 3-iteration SQP budget is not a convergence test: no fallbacks."""
    import gymnasium as gym

    from agents.policies import MPCExpert

    env = gym.make("Solo12Footstep-v0", episode_seconds=1.0)
    obs, _ = env.reset(seed=0)
    expert = MPCExpert(env)
    for _ in range(4):
        action, _ = expert.predict(obs)
        obs, *_ = env.step(action)
    assert expert.solves >= 4 and expert.failures == 0
    env.close()


@pytest.mark.parametrize("suite_kw", [{}, {"push_impulse_range": (0.5, 1.5), "push_interval_range": (0.5, 1.0)},
                                      suite_kwargs("stones", {"terrain_difficulty": 0.5}),
                                      suite_kwargs("gaps", {"terrain_difficulty": 0.5})],
                         ids=["flat", "pushes", "stones", "gaps"])
def test_heuristic_policy_is_the_zero_action(suite_kw):
    """The env's nominal *is* the heuristic foothold, so HeuristicPolicy acts exactly 0 and its
    episodes are the zero action's, bit for bit (evaluations may report one for both)."""
    env = make(episode_seconds=3.0, **suite_kw)
    policy = HeuristicPolicy(env)
    obs, _ = env.reset(seed=11)
    for _ in range(12):
        a, _ = policy.predict(obs)
        np.testing.assert_array_equal(a, np.zeros(8, dtype=np.float32))
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            break


def test_dagger_rollouts_reset_from_the_training_stream():
    """Round r, episode e of DAgger resets with training_seed(seed + r·episodes + e)."""
    env = make()
    asked = []

    def rollout(learner, beta, seeds, desc):
        asked.append(list(seeds))
        n = 2 * len(seeds)
        return (np.zeros((n, 67), np.float32), np.zeros((n, 8), np.float32), np.ones((n, 4), bool),
                [(s, 2, False) for s in seeds])

    cfg = DAggerConfig(iterations=2, episodes_per_iteration=3, seed=5, bc=BCConfig(epochs=1, hidden=(8,)))
    _, history = dagger(env, config=cfg, rollout=rollout)
    env.close()
    assert asked == [[TRAINING_SEED_BASE + 5 + r * 3 + e for e in range(3)] for r in range(2)]
    assert [h["labels"] for h in history] == [6, 12]
