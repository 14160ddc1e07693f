"""``solostep train ppo|residual-ppo`` with tiny budgets: checkpoints that evaluate loads,
--resume continuing the step count, the zero-residual start, and bad input."""

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from train.cli import main

ROOT = Path(__file__).resolve().parents[1]
ENV = '{"episode_seconds": 1.0}'
TINY = ["--num-envs", "1", "--n-steps", "32", "--batch-size", "32", "--n-epochs", "1", "--eval-every", "32",
        "--eval-episodes", "1", "--checkpoint-every", "32", "--env-kwargs", ENV, "--quiet"]


def _train(algorithm, out, *extra):
    rc = main(["train", algorithm, "--timesteps", "64", "--out", str(out), *TINY, *extra])
    assert rc == 0
    return out


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    return _train("ppo", tmp_path_factory.mktemp("ppo"))


@pytest.fixture(scope="module")
def residual_run(tmp_path_factory):
    return _train("residual-ppo", tmp_path_factory.mktemp("residual"))


def _num_timesteps(path):
    from stable_baselines3 import PPO

    return PPO.load(str(path), device="cpu").num_timesteps


def _evaluate(policy, checkpoint, out):
    rc = main(["evaluate", "--policy", policy, "--checkpoint", str(checkpoint), "--episodes", "1",
               "--env-kwargs", ENV, "--out", str(out), "--quiet"])
    assert rc == 0
    res = json.loads((out / "results.json").read_text())["results"][policy]["flat"]
    assert res["episodes"] == 1


@pytest.mark.slow
def test_ppo_outputs_and_evaluate(ppo_run, tmp_path):
    for name in ("model.zip", "model_vecnormalize.npz", "config.json", "checkpoints/rl_model_64_steps.zip",
                 "checkpoints/rl_model_64_steps_vecnormalize.npz", "best/best_model.zip",
                 "best/best_model_vecnormalize.npz", "eval/evaluations.npz"):
        assert (ppo_run / name).is_file(), name
    assert not list(ppo_run.rglob("*.pkl"))  # no pickles written
    assert any((ppo_run / "tb").rglob("events.out.tfevents.*"))
    cfg = json.loads((ppo_run / "config.json").read_text())
    assert cfg["algorithm"] == "ppo" and cfg["num_timesteps"] == 64 and cfg["ppo"]["n_steps"] == 32
    assert cfg["env_kwargs"] == {"episode_seconds": 1.0} and cfg["finished"] is True
    from envs.footstep_env import Solo12FootstepEnv
    env = Solo12FootstepEnv(episode_seconds=1.0)
    assert cfg["max_decisions"] == env.max_decisions
    env.close()
    # evaluated at the first step (initial policy), then every 32 steps
    assert np.load(ppo_run / "eval" / "evaluations.npz")["timesteps"].tolist() == [1, 32, 64]
    assert not list((ppo_run / "eval").glob("*.writing*"))   # SB3's side file is renamed after each write
    # the tracking terms of the same evaluations: means of per-decision averages of exp(-e²/σ)
    tracking = np.load(ppo_run / "eval" / "tracking.npz")
    assert tracking["timesteps"].tolist() == [1, 32, 64]
    for term in ("lin_vel", "yaw_rate"):
        assert tracking[term].shape == (3,) and np.all((tracking[term] > 0) & (tracking[term] <= 1)), term
    _evaluate("ppo", ppo_run / "model.zip", tmp_path / "a")
    _evaluate("ppo", ppo_run / "checkpoints" / "rl_model_32_steps.zip", tmp_path / "b")


@pytest.mark.slow
def test_ppo_prints_one_line_per_evaluation(tmp_path, capsys):
    """Without --quiet a run logged to a file shows its progress: one line per evaluation."""
    loud = [a for a in TINY if a != "--quiet"]
    assert main(["train", "ppo", "--timesteps", "64", "--out", str(tmp_path / "run"), *loud]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if "eval return" in line]
    assert [line.split(" env steps:")[0] for line in lines] == ["ppo: 1", "ppo: 32", "ppo: 64"]
    assert all("length 6 decisions (1 episodes)" in line and line.endswith("env steps/s") for line in lines)
    assert json.loads((tmp_path / "run" / "config.json").read_text())["provenance"]["host"]["cpu"]


@pytest.mark.slow
def test_residual_outputs_and_evaluate(residual_run, tmp_path):
    meta = json.loads((residual_run / "residual.json").read_text())
    assert meta == {"base": "mpc", "scale": 0.3}
    assert json.loads((residual_run / "checkpoints" / "residual.json").read_text()) == meta
    cfg = json.loads((residual_run / "config.json").read_text())
    assert cfg["residual"] == meta and cfg["ppo"]["residual_base"] == "mpc"
    _evaluate("residual", residual_run / "model.zip", tmp_path / "a")
    # alone, --checkpoint is recognised as residual (config.json / residual.json of the run)
    for i, ckpt in enumerate(("model.zip", "best/best_model.zip", "checkpoints/rl_model_32_steps.zip")):
        out = tmp_path / f"inferred{i}"
        assert main(["evaluate", "--checkpoint", str(residual_run / ckpt), "--episodes", "1", "--env-kwargs", ENV,
                     "--out", str(out), "--quiet"]) == 0, ckpt
        doc = json.loads((out / "results.json").read_text())
        assert list(doc["results"]) == ["residual"] and doc["residual"]["base"] == "mpc", ckpt


def _actor_and_critic(path):
    from stable_baselines3 import PPO

    pol = PPO.load(str(path), device="cpu").policy
    return (pol.action_net.weight.detach().numpy().copy(), pol.log_std.detach().numpy().copy(),
            pol.value_net.weight.detach().numpy().copy())


@pytest.mark.slow
def test_critic_warmup_freezes_actor(residual_run, tmp_path):
    from train.ppo import PPOConfig

    # warm-up longer than the run: two updates train the critic only
    warm = _train("residual-ppo", tmp_path / "warm", "--critic-warmup", "1000")
    action_w, log_std, value_w = _actor_and_critic(warm / "model.zip")
    assert np.all(action_w == 0.0) and np.allclose(log_std, PPOConfig().residual_log_std_init)
    assert json.loads((warm / "config.json").read_text())["ppo"]["critic_warmup"] == 1000
    # ... while the critic trained: the 32-step checkpoint is saved before the first update
    assert not np.allclose(value_w, _actor_and_critic(warm / "checkpoints" / "rl_model_32_steps.zip")[2])
    # the same seed without warm-up: the actor moved
    action_w0, log_std0, _ = _actor_and_critic(residual_run / "model.zip")
    assert np.abs(action_w0).max() > 0 and not np.allclose(log_std0, log_std)
    # warm-up ending at the first rollout (32 steps): the second update trains the actor too
    half = _train("residual-ppo", tmp_path / "half", "--critic-warmup", "64")
    assert np.abs(_actor_and_critic(half / "model.zip")[0]).max() > 0


@pytest.mark.slow
def test_resume_keeps_the_runs_scenarios(ppo_run, tmp_path, caplog):
    """Without --suite and --env-kwargs a resumed run trains on its own suite and env kwargs
    (not the default flat suite); given either, the flags win."""
    earlier = json.loads((ppo_run / "config.json").read_text())
    assert earlier["env_kwargs"]["episode_seconds"] == json.loads(ENV)["episode_seconds"]
    small = [a for a in TINY if a not in ("--env-kwargs", ENV, "--quiet")]
    out = tmp_path / "resumed"
    with caplog.at_level("INFO", logger="train.ppo"):
        assert main(["train", "ppo", "--timesteps", "32", "--resume", str(ppo_run), "--out", str(out), *small]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["suite"] == earlier["suite"] and cfg["env_kwargs"] == earlier["env_kwargs"]
    assert "training on the run's suite" in caplog.text
    given = tmp_path / "given"
    assert main(["train", "ppo", "--timesteps", "32", "--resume", str(ppo_run), "--out", str(given), *small,
                 "--env-kwargs", '{"episode_seconds": 0.4}']) == 0
    assert json.loads((given / "config.json").read_text())["env_kwargs"]["episode_seconds"] == 0.4


@pytest.mark.slow
def test_resume_continues_step_count(ppo_run, tmp_path, capsys, caplog):
    out = tmp_path / "resumed"
    with caplog.at_level("WARNING", logger="train.ppo"):
        rc = main(["train", "ppo", "--timesteps", "32", "--resume", str(ppo_run / "model.zip"), "--out", str(out),
                   *TINY, "--learning-rate", "0.001"])
    assert rc == 0
    # the checkpoint's hyper-parameters are what trained, and the warning says which flags were not used
    assert "not used: --learning-rate 0.001 (checkpoint: 0.0003)" in caplog.text
    assert "not used" not in capsys.readouterr().out   # diagnostics go to logging, not stdout
    assert json.loads((out / "config.json").read_text())["ppo"]["learning_rate"] == 3e-4
    # the exploration continues from the checkpoint's log std, and the config records it
    from stable_baselines3 import PPO
    log_std = float(PPO.load(str(ppo_run / "model.zip"), device="cpu").policy.log_std.detach().mean())
    assert json.loads((out / "config.json").read_text())["ppo"]["log_std_init"] == pytest.approx(log_std, abs=1e-4)
    assert _num_timesteps(ppo_run / "model.zip") == 64
    assert _num_timesteps(out / "model.zip") == 96
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["start_timesteps"] == 64 and cfg["num_timesteps"] == 96
    assert (out / "checkpoints" / "rl_model_96_steps_vecnormalize.npz").is_file()
    # the VecNormalize statistics carried over: more observations counted than 32 new steps
    from train.checkpoints import VecNormStats
    assert VecNormStats.load(out / "model_vecnormalize.npz").obs_count > 64

    # a run killed after a checkpoint, its model.zip an older one: --resume RUN takes the newest
    import shutil

    from train.ppo import newest_checkpoint
    for name in ("model.zip", "model_vecnormalize.npz"):
        shutil.copy(ppo_run / name, out / name)
    assert newest_checkpoint(out) == (out / "checkpoints" / "rl_model_96_steps.zip", 96)
    caplog.clear()
    again = tmp_path / "again"
    with caplog.at_level("INFO", logger="train.ppo"):
        assert main(["train", "ppo", "--timesteps", "32", "--resume", str(out), "--out", str(again), *TINY]) == 0
    assert f"continuing from {out / 'checkpoints' / 'rl_model_96_steps.zip'} (96 env steps)" in caplog.text
    assert _num_timesteps(again / "model.zip") == 128
    # the evaluation curve goes on across the resumes (SB3 alone would start it afresh each time)
    first = np.load(ppo_run / "eval" / "evaluations.npz")["timesteps"].tolist()
    assert np.load(out / "eval" / "evaluations.npz")["timesteps"].tolist() == first + [96]
    assert np.load(again / "eval" / "evaluations.npz")["timesteps"].tolist() == first + [96, 128]
    assert np.load(again / "eval" / "tracking.npz")["timesteps"].tolist() == first + [96, 128]
    from train.ppo import eval_history   # resuming an earlier checkpoint drops the later evaluations
    assert eval_history(again, 96)["timesteps"] == first + [96] and eval_history(tmp_path, 96) is None


def test_log_std_and_target_kl_options():
    import argparse

    from train.ppo import resolve_config

    def args(algorithm, **kw):
        return argparse.Namespace(algorithm=algorithm, **kw)

    res = resolve_config(args("residual-ppo", log_std_init=-1.0, target_kl=0.02), None)
    assert res.residual_log_std_init == -1.0 and res.log_std_init == -0.5 and res.target_kl == 0.02
    ppo = resolve_config(args("ppo", log_std_init=-1.0), None)
    assert ppo.log_std_init == -1.0 and ppo.residual_log_std_init == -2.0 and ppo.target_kl is None


def _ppo_parser():
    import argparse

    from train.ppo import add_arguments

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return parser


def _option_argv(flag, value):
    if isinstance(value, bool):
        return [flag if value else "--no-" + flag[2:]]
    if isinstance(value, list):
        return [flag, *map(str, value)]
    return [flag, value if isinstance(value, str) else repr(value)]


def _shown(value) -> str:
    """A default as tyro's help writes it."""
    return " ".join(map(str, value)) if isinstance(value, list) else str(value)


#: the PPOConfig options of ``solostep train`` (what scripts and the docs use: they must not change)
PPO_FLAGS = {"--n-steps", "--batch-size", "--n-epochs", "--learning-rate", "--gamma", "--gae-lambda", "--clip-range",
             "--ent-coef", "--vf-coef", "--max-grad-norm", "--target-kl", "--net-arch", "--activation",
             "--log-std-init", "--residual-scale", "--base", "--critic-warmup", "--norm-obs", "--no-norm-obs",
             "--norm-reward", "--no-norm-reward", "--clip-obs", "--checkpoint-every", "--eval-every",
             "--eval-episodes", "--eval-seed"}


def test_every_ppo_config_field_has_an_option_with_its_default():
    """Each PPOConfig field is set by an option (tyro's, derived from the field: defaults and
    help cannot drift); left out, the option gives the field default, and the help says it."""
    from dataclasses import asdict, fields

    from train.ppo import PPOConfig, config_options, resolve_config

    parser = _ppo_parser()
    by_flag = {s: a for a in parser._actions for s in a.option_strings}
    assert PPO_FLAGS <= set(by_flag)
    assert {s for opts in config_options() for s in by_flag[opts].option_strings} == PPO_FLAGS
    covered = {f.name for group in config_options().values() for f in group}
    assert covered == {f.name for f in fields(PPOConfig)}
    default = PPOConfig()
    for algorithm in ("ppo", "residual-ppo"):
        args = parser.parse_args([])
        args.algorithm = algorithm
        assert resolve_config(args, None) == default
    for flag, group in config_options().items():
        action = by_flag[flag]
        for f in group:
            value = getattr(default, f.name)
            algorithm = "residual-ppo" if f.name.startswith("residual_") else "ppo"
            if value is not None:  # the default given explicitly is the default
                args = parser.parse_args(_option_argv(flag, value))
                args.algorithm = algorithm
                assert resolve_config(args, None) == default, flag
            assert f"(default: {_shown(value)})" in action.help, (flag, action.help)
    # the help is the field's docstring
    assert "only the value net trains" in by_flag["--critic-warmup"].help
    assert "residual_log_std_init (default: -2.0)" in by_flag["--log-std-init"].help
    # a value other than the default sets exactly its field
    other = {"n_steps": 128, "learning_rate": 1e-3, "gamma": 0.9, "target_kl": 0.05, "net_arch": [64, 32],
             "activation": "relu", "norm_reward": False, "clip_obs": 5.0, "eval_seed": 7, "residual_base": "heuristic",
             "critic_warmup": 500, "residual_log_std_init": -1.0}
    for name, value in other.items():
        flag = next(fl for fl, group in config_options().items() if name in [f.name for f in group])
        args = parser.parse_args(_option_argv(flag, value))
        args.algorithm = "residual-ppo"
        changed = {k: v for k, v in asdict(resolve_config(args, None)).items() if v != asdict(default)[k]}
        assert changed == {name: value}, flag


def test_options_parse_as_tyro_cli():
    """The shared parser's PPOConfig options give what tyro.cli(PPOConfig) gives for the same
    command line: the same flags, the same conversion (negative numbers and lists included)."""
    import tyro

    from train.ppo import PPOConfig, resolve_config

    argv = ["--n-steps", "32", "--learning-rate", "1e-3", "--net-arch", "64", "64", "--no-norm-obs",
            "--log-std-init", "-1.5", "--base", "heuristic", "--target-kl", "0.02", "--critic-warmup", "64"]
    args = _ppo_parser().parse_args(argv)
    args.algorithm = "ppo"
    ours = resolve_config(args, None)
    assert ours == tyro.cli(PPOConfig, args=argv)
    assert (ours.n_steps, ours.net_arch, ours.norm_obs, ours.log_std_init) == (32, [64, 64], False, -1.5)
    assert isinstance(ours.n_steps, int) and isinstance(ours.learning_rate, float)


def test_every_number_option_takes_a_negative_value():
    """``solostep train`` and ``python -m train.train`` hand a negative number to every
    one-value PPOConfig number option (range checks come later, in resolve_config)."""
    from train.cli import build_parser, module_parser
    from train.ppo import PPOConfig, cli_options

    numbers = [opt for opt in cli_options()
               if opt.nargs is None and not opt.flag_only and type(getattr(PPOConfig(), opt.field_name)) in (int, float)]
    assert len(numbers) >= 18
    for opt in numbers:
        want = type(getattr(PPOConfig(), opt.field_name))(-2)
        for args in (build_parser().parse_args(["train", "ppo", opt.flags[0], "-2"]),
                     module_parser("train.train").parse_args(["ppo", opt.flags[0], "-2"])):
            value = getattr(args, opt.dest)
            assert value == want and type(value) is type(want), opt.flags[0]


def test_parsing_loads_no_torch():
    """Building and running ``solostep train``'s parser imports neither torch, SB3 nor Ray: they
    load when a run starts (the command line stays quick, --help included)."""
    code = ("import sys; from train.cli import build_parser; "
            "build_parser().parse_args(['train', 'ppo', '--n-steps', '8', '--net-arch', '64', '64']); "
            "print(sorted(m for m in ('torch', 'stable_baselines3', 'ray') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300,
                       env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "[]"


@pytest.mark.parametrize("argv, needle", [
    (["--gamma", "0"], "--gamma must be in (0, 1], got 0.0"),
    (["--gae-lambda", "1.5"], "--gae-lambda must be in [0, 1]"),
    (["--net-arch", "64", "0"], "--net-arch must be >= 1, got 0"),
    (["--learning-rate", "nan"], "--learning-rate must be > 0"),
    (["--ent-coef", "-0.1"], "--ent-coef must be >= 0"),
    (["--eval-seed", "-1"], "--eval-seed must be >= 0"),
])
def test_config_options_are_checked(argv, needle):
    from train.ppo import resolve_config

    args = _ppo_parser().parse_args(argv)
    args.algorithm = "ppo"
    with pytest.raises(ValueError) as exc:
        resolve_config(args, None)
    assert needle in str(exc.value)


def test_residual_options_override_resume_meta():
    from train.ppo import resolve_config

    parser = _ppo_parser()
    args = parser.parse_args([])
    args.algorithm = "residual-ppo"
    cfg = resolve_config(args, {"base": "heuristic", "scale": 0.5})
    assert (cfg.residual_base, cfg.residual_scale) == ("heuristic", 0.5)
    args = parser.parse_args(["--base", "mpc", "--residual-scale", "0.2"])
    args.algorithm = "residual-ppo"
    cfg = resolve_config(args, {"base": "heuristic", "scale": 0.5})
    assert (cfg.residual_base, cfg.residual_scale) == ("mpc", 0.2)


def test_residual_starts_at_zero():
    import torch

    from train.ppo import PPOConfig, make_vec_env, new_model
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(1)
    cfg = PPOConfig(n_steps=32, batch_size=32)
    venv = VecNormalize(make_vec_env(1, {"episode_seconds": 1.0}, True, "heuristic", 0.3, seed=0))
    try:
        model = new_model(cfg, venv, residual=True)
        obs = venv.reset()
        for _ in range(3):
            act, _ = model.predict(obs, deterministic=True)
            assert np.abs(act).max() < 1e-6
            obs, *_ = venv.step(act)
        rand = np.random.default_rng(0).normal(size=(16, venv.observation_space.shape[0])).astype(np.float32) * 5
        assert np.abs(model.predict(rand, deterministic=True)[0]).max() < 1e-6
        std = model.policy.log_std.exp().detach().numpy()
        assert np.allclose(std, np.exp(cfg.residual_log_std_init))
    finally:
        venv.close()


@pytest.mark.parametrize("argv, needle", [
    (["train", "sac", "--timesteps", "64"], "unknown algorithm"),
    (["train", "ppo", "--timesteps", "0"], "--timesteps must be > 0"),
    (["train", "residual-ppo", "--timesteps", "-5"], "--timesteps must be > 0"),
    (["train", "ppo", "--timesteps", "64", "--resume", "/nonexistent/model.zip"], "checkpoint not found"),
    (["train", "ppo", "--timesteps", "64", "--resume", str(Path(__file__).parent)], "no model.zip or checkpoints"),
    (["train", "ppo", "--timesteps", "64", "--num-envs", "0"], "--num-envs"),
    (["train", "residual-ppo", "--timesteps", "64", "--critic-warmup", "-1"], "--critic-warmup must be >= 0"),
    (["train", "ppo", "--timesteps", "64", "--target-kl", "0"], "--target-kl must be > 0"),
    (["train", "residual-ppo", "--timesteps", "64", "--log-std-init", "3"], "--log-std-init must be in [-5, 1]"),
    (["train", "residual-ppo", "--timesteps", "64", "--base", "zero"],
     "--base must be one of mpc, heuristic or a BC/DAgger checkpoint"),
])
def test_bad_input_one_line(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err and "Traceback" not in err


@pytest.mark.parametrize("argv, needle", [
    (["--n-steps", "abc"], "argument --n-steps: invalid INT value: 'abc'"),
    (["--n-steps", "1.5"], "argument --n-steps: invalid INT value: '1.5'"),
    (["--net-arch", "64", "x"], "argument --net-arch: invalid SIZE value: '64 x'"),
    (["--net-arch"], "argument --net-arch: expected at least one argument"),
    (["--activation", "gelu"], "argument --activation: invalid choice: 'gelu'"),
    (["--learning-rate", "fast"], "argument --learning-rate: invalid FLOAT value: 'fast'"),
    (["--norm-obs", "yes"], "unrecognized arguments: yes"),
])
def test_unparsable_option_one_line(argv, needle, capsys):
    """A value tyro cannot convert, or argparse refuses, ends parsing: one line, exit 2 (tyro's
    own multi-line error box never shows)."""
    with pytest.raises(SystemExit) as exc:
        main(["train", "ppo", *argv])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1 and needle in err, err


@pytest.mark.slow
def test_unreadable_checkpoint_subprocess(tmp_path):
    bad = tmp_path / "model.zip"
    bad.write_bytes(b"not a zip file")
    r = subprocess.run([sys.executable, "-m", "train.cli", "train", "ppo", "--timesteps", "32", "--resume", str(bad),
                        "--out", str(tmp_path / "o"), *TINY], cwd=ROOT, capture_output=True, text=True,
                       env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"})
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if not ln.startswith("pybullet build time")]
    assert len(lines) == 1 and "cannot load checkpoint" in lines[0] and "Traceback" not in r.stderr


@pytest.mark.slow
@pytest.mark.parametrize("num_envs", ["1", "2"])
def test_sigterm_saves_the_model(tmp_path, num_envs):
    """A run stopped by SIGTERM keeps what it trained: model.zip at the step reached, exit 130;
    with 2 envs (SubprocVecEnv workers) the signal reaches the learner alone."""
    import signal
    import time

    out = tmp_path / "stopped"
    argv = [sys.executable, "-m", "train.cli", "train", "ppo", "--timesteps", "100000", "--out", str(out), *TINY,
            "--num-envs", num_envs]
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not (out / "checkpoints" / "rl_model_64_steps.zip").is_file():
        assert proc.poll() is None and time.time() < deadline, proc.stderr.read() if proc.poll() else "timeout"
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted at" in err and "--resume" in err
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["finished"] is False and cfg["num_timesteps"] >= 64
    assert _num_timesteps(out / "model.zip") == cfg["num_timesteps"]
    assert (out / "model_vecnormalize.npz").is_file()


def test_closing_after_a_step_cut_short_does_not_wait_for_it():
    """A signal inside SubprocVecEnv.step_wait after the first worker's result was read left
    ``waiting`` set: close() then waited on that worker for ever (a SIGTERM to the learner of a
    2-env run hung it). ``_forget_pending_step`` drops the step; the workers still exit."""
    import threading

    from stable_baselines3.common.vec_env import SubprocVecEnv, VecNormalize

    from train.ppo import _forget_pending_step

    venv = VecNormalize(SubprocVecEnv([lambda: gym.make("CartPole-v1")] * 2))
    venv.reset()
    base = venv.unwrapped
    base.step_async(np.zeros(2, dtype=int))
    base.remotes[0].recv()   # step_wait interrupted between its two reads
    _forget_pending_step(venv)
    closer = threading.Thread(target=venv.close, daemon=True)
    closer.start()
    closer.join(timeout=30)
    assert not closer.is_alive(), "close() still waits for the step the interrupt cut short"
    assert all(not proc.is_alive() for proc in base.processes)


def test_signal_waits_for_a_save():
    """SIGTERM while files are written (under signals_held) is raised when the write ends."""
    import os
    import signal

    from train.interrupts import signals_held, stop_signals_interrupt

    steps = []
    with stop_signals_interrupt():
        with pytest.raises(KeyboardInterrupt):
            with signals_held():
                os.kill(os.getpid(), signal.SIGTERM)
                steps.append("written")
        assert steps == ["written"]
        with signals_held(deliver=False) as held:
            os.kill(os.getpid(), signal.SIGTERM)
        assert held["pending"]
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)
            import time
            time.sleep(1)


def test_eval_history_of_a_cut_file_is_none(tmp_path, caplog):
    from train.ppo import eval_history

    (tmp_path / "eval").mkdir()
    (tmp_path / "eval" / "evaluations.npz").write_bytes(b"PK\x03\x04" + b"\0" * 20)   # a write cut short
    with caplog.at_level("WARNING", logger="train.ppo"):
        assert eval_history(tmp_path, 100) is None
    assert [r.levelname for r in caplog.records] == ["WARNING"] and "could not be read" in caplog.text


@pytest.mark.slow
def test_an_evaluation_write_cut_short_keeps_the_last_whole_curve(tmp_path, monkeypatch):
    """SB3 writes its evaluations in place; here that write goes to a side file renamed over
    eval/evaluations.npz, so an interruption in the third write keeps the first two."""
    import stable_baselines3.common.callbacks as sb3_callbacks

    calls = []

    class NumpyCutOnThirdSave:
        def __getattr__(self, name):
            return getattr(np, name)

        @staticmethod
        def savez(path, **arrays):
            calls.append(path)
            if len(calls) == 3:
                Path(f"{path}.npz").write_bytes(b"PK\x03\x04" + b"\0" * 20)
                raise KeyboardInterrupt
            np.savez(path, **arrays)

    monkeypatch.setattr(sb3_callbacks, "np", NumpyCutOnThirdSave())
    out = tmp_path / "cut"
    assert main(["train", "ppo", "--timesteps", "64", "--out", str(out), *TINY]) == 130
    assert len(calls) == 3 and all(path.endswith("evaluations.writing") for path in calls)
    assert np.load(out / "eval" / "evaluations.npz")["timesteps"].tolist() == [1, 32]


@pytest.mark.slow
def test_a_residual_over_a_student_fine_tunes_it(tmp_path):
    """--base with a BC/DAgger checkpoint: the residual's base is the student, recorded in
    residual.json, and evaluate rebuilds it from there."""
    student = ROOT / "baselines" / "bc_flat"
    out = _train("residual-ppo", tmp_path / "res", "--base", str(student))
    assert json.loads((out / "residual.json").read_text())["base"] == str(student)
    _evaluate("residual", out / "model.zip", tmp_path / "ev")
    from agents import ResidualWrapper
    from train.evaluate import build

    env, _ = build("residual", {"episode_seconds": 1.0}, checkpoint=str(out / "model.zip"))
    try:
        assert isinstance(env, ResidualWrapper) and type(env.base_policy).__name__ == "BCPolicy"
        obs, info = env.reset(seed=3)
        a, _ = env.base_policy.predict(obs[:env.BASE_ACTION.start])
        assert np.allclose(info["base_action"], np.clip(a, -1, 1), atol=1e-6)
    finally:
        env.close()
