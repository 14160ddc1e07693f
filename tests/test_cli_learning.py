"""CLI smoke tests of collect / train / evaluate with tiny budgets, and bad input."""

import json
import math
import signal
import sys

import numpy as np
import pytest

from tests.helpers import ROOT, TINY, interrupt_after_first_episode, load_dataset
from train.cli import main
from train.seeds import training_seed


@pytest.mark.slow
def test_collect_dataset_fields(dataset):
    ds = load_dataset(dataset, "solostep/tiny-v0")
    assert ds.total_episodes == 2
    seeds = [m["seed"] for m in ds.storage.get_episode_metadata(range(2))]
    assert sorted(seeds) == [training_seed(0), training_seed(1)]   # the training stream
    ep = ds[0]
    n = len(ep.actions)
    assert n > 0 and ep.observations.shape == (n + 1, 67) and ep.actions.shape == (n, 8)
    assert len(ep.rewards) == len(ep.terminations) == len(ep.truncations) == n
    assert ep.truncations[-1] and not ep.terminations.any()
    for key, shape in (("mpc_footholds", (4, 2)), ("mpc_forces", (4, 3)), ("mpc_wall_time", ()),
                       ("settable", (4,)), ("mpc_fallback", ())):
        assert ep.infos[key].shape == (n + 1,) + shape, key
    assert (ep.infos["mpc_wall_time"][:n] > 0).all()


@pytest.mark.slow
def test_train_bc_then_evaluate(dataset, tmp_path):
    out = tmp_path / "bc"
    assert main(["train", "bc", "--dataset-id", "solostep/tiny-v0", "--root", str(dataset), "--epochs", "2",
                 "--out", str(out), "--quiet"]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["bc"]["epochs"] == 2 and (out / "model.pt").is_file() and any((out / "tb").iterdir())
    ev = tmp_path / "eval"
    assert main(["evaluate", "--policy", "bc", "zero", "--checkpoint", str(out / "model.pt"), "--suite", "flat",
                 "heavy", "--episodes", "1", "--env-kwargs", TINY, "--out", str(ev), "--quiet"]) == 0
    doc = json.loads((ev / "results.json").read_text())
    for pol in ("bc", "zero"):
        for suite in ("flat", "heavy"):
            m = doc["results"][pol][suite]
            assert m["episodes"] == 1
            lo, hi = m["success_ci95"]
            assert 0 <= lo <= m["success_rate"] <= hi <= 1
            for key in ("mean_episode_s", "vel_rmse", "yaw_rmse", "cost_of_transport", "foot_slip",
                        "mean_return", "mpc_failures", "wall_s"):
                assert math.isfinite(m[key]), (pol, suite, key)
            assert 0 < m["lin_vel_term"] <= 1, (pol, suite)
    assert (ev / "results.csv").read_text().count("\n") == 5 and (ev / "metrics.png").is_file()
    assert doc["provenance"]["host"]["cpu"] and any(r.startswith("torch==") for r in doc["provenance"]["requirements"])


@pytest.mark.slow
def test_evaluate_ppo_checkpoint(tmp_path):
    import gymnasium as gym
    from stable_baselines3 import PPO

    import envs  # noqa: F401

    env = gym.make("Solo12Footstep-v0", max_episode_steps=-1, episode_seconds=0.5)
    PPO("MlpPolicy", env, n_steps=8, batch_size=8, device="cpu").save(tmp_path / "ppo.zip")
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from train.checkpoints import VecNormStats

    VecNormStats.from_vecnormalize(VecNormalize(DummyVecEnv([lambda: env]))).save(tmp_path / "ppo_vecnormalize.npz")
    env.close()
    from train.evaluate import SB3Policy

    pol = SB3Policy(tmp_path / "ppo.zip")
    assert pol.vecnorm is not None and pol.predict(env.observation_space.sample())[0].shape == (8,)
    assert main(["evaluate", "--checkpoint", str(tmp_path / "ppo.zip"), "--episodes", "1", "--env-kwargs", TINY,
                 "--out", str(tmp_path / "ev"), "--quiet"]) == 0
    assert "ppo" in json.loads((tmp_path / "ev" / "results.json").read_text())["results"]


@pytest.mark.slow
def test_evaluate_residual_checkpoint_and_video(tmp_path):
    import gymnasium as gym
    from stable_baselines3 import PPO

    import envs  # noqa: F401
    from agents import ResidualWrapper, ZeroPolicy

    env = ResidualWrapper(gym.make("Solo12Footstep-v0", max_episode_steps=-1, episode_seconds=0.5), ZeroPolicy())
    PPO("MlpPolicy", env, n_steps=8, batch_size=8, device="cpu").save(tmp_path / "res.zip")
    env.close()
    (tmp_path / "residual.json").write_text('{"base": "heuristic", "scale": 0.2}')
    assert main(["evaluate", "--policy", "residual", "--checkpoint", str(tmp_path / "res.zip"), "--episodes", "1",
                 "--env-kwargs", TINY, "--out", str(tmp_path / "ev"), "--video", "--quiet"]) == 0
    assert "residual" in json.loads((tmp_path / "ev" / "results.json").read_text())["results"]
    assert (tmp_path / "ev" / "videos" / "residual_flat.mp4").stat().st_size > 0


@pytest.mark.slow
def test_interrupted_collect_keeps_episodes(tmp_path):
    cmd = [sys.executable, "-m", "train.collect", "--dataset-id", "solostep/int-v0", "--episodes", "30",
           "--env-kwargs", TINY, "--root", str(tmp_path)]
    returncode, out, err = interrupt_after_first_episode(cmd, {"PYTHONPATH": str(ROOT)}, signal.SIGINT, wait_s=120)
    assert returncode == 130, err
    assert "Traceback" not in err
    ds = load_dataset(tmp_path, "solostep/int-v0")
    assert 1 <= ds.total_episodes < 30
    assert len(ds[0].actions) > 0


@pytest.mark.parametrize("argv, needle", [
    (["evaluate", "--policy", "nope"], "nope"),
    (["evaluate", "--suite", "moon"], "moon"),
    (["evaluate", "--policy", "bc", "--checkpoint", "/no/such/model.pt"], "/no/such/model.pt"),
    (["evaluate", "--policy", "ppo"], "--checkpoint"),
    (["evaluate", "--policy", "bc", "--checkpoint", __file__, "--num-workers", "2"], "checkpoint"),
    (["evaluate", "--env-kwargs", "{bad"], "--env-kwargs"),
    (["evaluate", "--env-kwargs", '{"friction_range": [2, 1]}'], "friction_range"),
    (["collect", "--dataset-id", "solostep/x-v0", "--env-kwargs", "[1]"], "--env-kwargs"),
    (["train", "bc", "--dataset-id", "solostep/missing-v0", "--root", "/tmp/solostep-no-datasets"], "missing-v0"),
    (["train", "ppo2"], "ppo2"),
    (["train", "dagger", "--env-kwargs", '{"nonsense": 1}'], "nonsense"),
    (["train", "dagger", "--suite", "moon"], "unknown suite 'moon'"),
    (["train", "ppo", "--suite", "moon"], "unknown suite 'moon'"),
    (["train", "dagger", "--suite", "stones", "--env-kwargs", '{"terrain_difficulty": 1.5}'], "terrain_difficulty"),
    (["train", "dagger", "--initial-labels", "/no/such/labels.npz"], "labels file not found: /no/such/labels.npz"),
    (["train", "dagger", "--beta0", "1.5"], "beta0"),
    (["train", "bc", "--initial-labels", "/no/such/labels.npz", "--ensemble", "0"],
     "--ensemble must be in [1, 32], got 0"),
    (["train", "dagger", "--ensemble", "33"], "--ensemble must be in [1, 32], got 33"),
    (["train", "dagger", "--edge-margin", "0.05"], "--edge-margin must be in [0, 0.04], got 0.05"),
    (["train", "bc", "--dataset-id", "a/b-v0", "--num-workers", "2"], "--num-workers: train bc runs no episode"),
    (["train", "ppo", "--num-workers", "2"], "--num-workers: train ppo runs no episode workers"),
    (["train", "dagger", "--num-workers", "0"], "--num-workers must be >= 1, got 0"),
    (["train", "dagger", "--seed", "-1"], "--seed must be in [0, 4294967295], got -1"),
])
def test_bad_input_one_line_exit_2(argv, needle, capsys, tmp_path):
    rc = main(argv + (["--out", str(tmp_path / "o")] if argv[0] != "collect" else ["--root", str(tmp_path)]))
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and "error:" in err[0] and needle in err[0], err


def test_dagger_initial_labels_of_another_terrain_exit_2(tmp_path, capsys):
    from agents.bc import save_labels

    run = tmp_path / "stones_run"
    save_labels(run / "labels.npz", np.zeros((3, 167), np.float32), np.zeros((3, 8), np.float32),
                np.ones((3, 4), bool))
    (run / "config.json").write_text(json.dumps({"env_kwargs": {"terrain": "stones", "action_scale": 0.2}}))
    rc = main(["train", "dagger", "--initial-labels", str(run / "labels.npz"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert "recorded with terrain='stones', the training env has terrain='flat'" in err[0], err


def test_bc_fits_dagger_labels_with_their_env(tmp_path):
    """``train bc --initial-labels``: a DAgger run's aggregate refit with the action scale of
    the run's env (config.json beside the labels), the heatmap head on the terrain scan."""
    import torch

    from agents import BCPolicy
    from agents.bc import save_labels

    rng = np.random.default_rng(0)
    run = tmp_path / "run"
    obs = rng.normal(size=(16, 167)).astype(np.float32)
    obs[:, 67:] = -(rng.random((16, 100)) < 0.3).astype(np.float32)
    save_labels(run / "labels.npz", obs, rng.uniform(-0.5, 0.5, (16, 8)).astype(np.float32), np.ones((16, 4), bool))
    (run / "config.json").write_text(json.dumps({"env_kwargs": {"terrain": "stones", "action_scale": 0.2}}))
    assert main(["train", "bc", "--initial-labels", str(run / "labels.npz"), "--epochs", "1", "--quiet",
                 "--out", str(tmp_path / "bc")]) == 0
    pol = BCPolicy.load(tmp_path / "bc" / "model.pt")
    assert pol.config.head == "heatmap" and pol.config.action_scale == 0.2 and pol.config.ensemble == 1
    assert main(["train", "bc", "--initial-labels", str(run / "labels.npz"), "--epochs", "1", "--quiet",
                 "--ensemble", "2", "--edge-margin", "0.02", "--walkable-cells", "--out", str(tmp_path / "bc2")]) == 0
    pair = BCPolicy.load(tmp_path / "bc2" / "model.pt")
    assert pair.config.ensemble == 2 and len(pair.members) == 2
    assert pair.config.edge_margin == 0.02 and pair.config.walkable_cells and not pol.config.walkable_cells
    one = pol.model.state_dict()   # member 0 is the single fit of the same seed
    assert all(torch.equal(v, pair.members[0].state_dict()[k]) for k, v in one.items())
    config = json.loads((tmp_path / "bc" / "config.json").read_text())
    assert config["env_kwargs"]["terrain"] == "stones" and config["initial_labels"] == str(run / "labels.npz")


def test_head_choices_are_the_heads_of_agents_bc():
    import argparse

    from agents.bc import HEADS
    from train.train import add_arguments

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    head = next(a for a in parser._actions if a.dest == "head")
    assert tuple(head.choices) == HEADS


@pytest.mark.slow
def test_dagger_in_two_worker_processes_labels_as_in_this_one(tmp_path):
    """Two rounds (the second mixes the learner in, beta 0.5): the same labels and history
    whichever process ran each episode."""
    args = ["train", "dagger", "--iterations", "2", "--episodes-per-iteration", "2", "--epochs", "2",
            "--env-kwargs", TINY, "--seed", "3", "--quiet"]
    assert main(args + ["--out", str(tmp_path / "one")]) == 0
    assert main(args + ["--out", str(tmp_path / "two"), "--num-workers", "2"]) == 0
    a, b = (np.load(tmp_path / d / "labels.npz") for d in ("one", "two"))
    for key in ("obs", "actions", "masks"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    ha, hb = (json.loads((tmp_path / d / "history.json").read_text()) for d in ("one", "two"))
    assert ha == hb and ha["labels"] == len(a["obs"]) > 0
