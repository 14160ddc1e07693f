"""Stable-Baselines3 PPO: ``solostep train ppo`` (footstep policy learned from scratch) and
``solostep train residual-ppo`` (PPO on :class:`agents.ResidualWrapper` over the MPC expert,
or ``--base heuristic``).

Examples::

    solostep train ppo --timesteps 200000 --num-envs 2 --out out/ppo
    solostep train residual-ppo --base mpc --timesteps 50000 --out out/residual
    solostep train ppo --timesteps 100000 --resume out/ppo/model.zip --out out/ppo

Output folder ``DIR``:

- ``model.zip`` (SB3 PPO, written by SB3's ``save``) + ``model_vecnormalize.npz``
  (VecNormalize obs + reward statistics as plain arrays: :class:`train.checkpoints.VecNormStats`);
- ``checkpoints/rl_model_<N>_steps.zip`` + ``checkpoints/rl_model_<N>_steps_vecnormalize.npz``
  every ``PPOConfig.checkpoint_every`` env steps;
- ``best/best_model.zip`` + ``best/best_model_vecnormalize.npz``: best evaluation so far;
- ``residual.json`` (residual-ppo only, also in ``checkpoints/`` and ``best/``):
  ``{"base": "mpc"|"heuristic", "scale": s}`` which ``solostep evaluate --policy residual``
  reads to rebuild the same wrapper;
- ``config.json`` (resolved :class:`PPOConfig` and arguments), ``eval/evaluations.npz``
  (SB3: returns and lengths of the fixed evaluation episodes), ``eval/tracking.npz`` (the
  same evaluations' mean raw ``lin_vel`` / ``yaw_rate`` tracking terms), TensorBoard logs
  in ``tb/``.

Every zip loads with ``solostep evaluate --checkpoint PATH`` (the kind, ppo or residual, is
read from the run's ``config.json``). ``--resume CHECKPOINT`` trains ``--timesteps`` *more*
steps (``reset_num_timesteps=False``: the step count, TensorBoard x-axis and checkpoint
names continue) with the checkpoint's hyper-parameters (``config.json`` records them;
differing flags are reported as not used). Nothing is unpickled (:mod:`train.checkpoints`):
PPO is rebuilt from the run's ``config.json`` (hyper-parameters, activation; without one,
the zip's plain JSON values and the flags), the layer sizes of the zip's ``policy.pth``
state dict, which is loaded with ``torch.load(weights_only=True)``, and the env's spaces;
the VecNormalize statistics come from the ``.npz`` beside the zip; the step count from the
zip's plain ``num_timesteps`` (else the ``_<N>_steps`` name or ``config.json``). The Adam
state (``policy.optimizer.pth``) is restored when it loads with ``weights_only=True``;
otherwise the optimizer starts afresh and a printed note says so. An old checkpoint with
only a pickled ``*_vecnormalize.pkl`` needs ``--trust-checkpoint`` (unpickling can run code).
An interrupted run (Ctrl-C or SIGTERM) writes ``model.zip`` and its ``.npz`` statistics at
the step it reached, ``config.json`` with ``"finished": false``, and exits with code 130;
``--resume`` continues it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

ALGORITHMS = ("ppo", "residual-ppo")
BASES = ("mpc", "heuristic")


@dataclass
class PPOConfig:
    """Hyper-parameters of ``solostep train ppo|residual-ppo`` (defaults documented inline).

    One env step is one footstep decision (0.16 s simulated with ``decision="step"``, 62
    per 10 s episode); the env runs at ~19 steps/s per CPU core (MPC base: about the same).
    """

    n_steps: int = 256                    #: rollout steps per env per update
    batch_size: int = 64                  #: minibatch size (n_steps * num_envs should be a multiple)
    n_epochs: int = 10                    #: optimisation epochs per update
    learning_rate: float = 3e-4           #: Adam step size (constant)
    gamma: float = 0.99                   #: discount per decision (horizon ~100 decisions = 16 s)
    gae_lambda: float = 0.95              #: GAE lambda
    clip_range: float = 0.2               #: PPO ratio clip
    ent_coef: float = 0.0                 #: entropy bonus
    vf_coef: float = 0.5                  #: value loss weight
    max_grad_norm: float = 0.5            #: gradient clip
    target_kl: float | None = None        #: stop an update's epochs once approx. KL > 1.5 × this (None: off)
    net_arch: list = field(default_factory=lambda: [256, 256])  #: hidden layers, pi and vf (separate nets)
    activation: str = "tanh"              #: "tanh" or "relu"
    log_std_init: float = -0.5            #: ppo: initial log std of the Gaussian (std 0.61)
    residual_log_std_init: float = -2.0   #: residual-ppo: initial log std (std 0.14: stay near the base)
    #: (a resumed run records the checkpoint's mean log std, where its exploration continues)
    residual_scale: float = 0.3           #: residual-ppo: action units per residual unit
    residual_base: str = "mpc"            #: residual-ppo: base policy, "mpc" or "heuristic"
    critic_warmup: int = 0                #: env steps (all envs) in which only the value net trains
    #: (actor and log std frozen): the critic first learns the base policy's values, so the
    #: actor's first updates follow real advantages instead of an untrained critic's noise
    norm_obs: bool = True                 #: VecNormalize observations
    norm_reward: bool = True              #: VecNormalize rewards (by the discounted-return std)
    clip_obs: float = 10.0                #: VecNormalize observation clip
    checkpoint_every: int = 10_000        #: env steps (all envs) between checkpoints
    eval_every: int = 5_000               #: env steps (all envs) between evaluations
    eval_episodes: int = 3                #: evaluation episodes, seeds eval_seed + 0..eval_episodes-1
    eval_seed: int = 10_000               #: first evaluation seed (a fixed set, every evaluation)


# ============================================================================ envs
def make_single_env(env_kwargs: dict, residual: bool, base: str, scale: float, seeds: list | None = None):
    """One ``Monitor``-wrapped env (``ResidualWrapper`` over ``base`` when ``residual``);
    module-level so SubprocVecEnv workers can build it. ``seeds``: every reset cycles
    through this fixed list (the evaluation env)."""
    try:
        import torch
        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass
    from stable_baselines3.common.monitor import Monitor

    from .suites import make_env

    env = make_env(env_kwargs)  # gym.make("envs:Solo12Footstep-v0", ...)
    if residual:
        from agents import HeuristicPolicy, MPCExpert, ResidualWrapper
        env = ResidualWrapper(env, {"mpc": MPCExpert, "heuristic": HeuristicPolicy}[base](env), scale)
    env = Monitor(env)
    return FixedSeeds(env, seeds) if seeds is not None else env


def _fixed_seeds_cls():
    import gymnasium as gym

    class _FixedSeeds(gym.Wrapper):
        """Reset ``k`` uses ``seeds[k % len(seeds)]``; :meth:`restart_seeds` rewinds to 0."""

        def __init__(self, env, seeds):
            super().__init__(env)
            self.seeds, self._k = [int(s) for s in seeds], 0

        def restart_seeds(self):
            self._k = 0

        def reset(self, *, seed=None, options=None):
            s = self.seeds[self._k % len(self.seeds)]
            self._k += 1
            return self.env.reset(seed=s, options=options)

    return _FixedSeeds


def FixedSeeds(env, seeds):  # noqa: N802 - a class factory (gymnasium imported lazily)
    return _fixed_seeds_cls()(env, seeds)


def make_vec_env(n: int, env_kwargs: dict, residual: bool, base: str, scale: float, seed: int):
    """``n`` envs: ``DummyVecEnv`` for 1, ``SubprocVecEnv`` otherwise, seeded seed..seed+n-1."""
    from functools import partial

    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    fns = [partial(make_single_env, env_kwargs, residual, base, scale) for _ in range(n)]
    venv = DummyVecEnv(fns) if n == 1 else SubprocVecEnv(fns)
    venv.seed(seed)
    return venv


# ============================================================================ callbacks
def _callbacks(cfg: PPOConfig, out: Path, num_envs: int, eval_venv, residual_meta: dict | None):
    from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback

    from .checkpoints import VecNormStats, stats_path

    class Checkpoints(CheckpointCallback):
        """SB3's model zip, and the VecNormalize statistics beside it as
        ``<zip stem>_vecnormalize.npz`` (:class:`train.checkpoints.VecNormStats`; what
        evaluate and --resume read)."""

        def _on_step(self) -> bool:
            with _signals_held():  # an interrupt waits until both files are written
                keep_going = super()._on_step()  # save_vecnormalize=False: SB3 writes no pickle
                vn = self.model.get_vec_normalize_env()
                if self.n_calls % self.save_freq == 0 and vn is not None:
                    VecNormStats.from_vecnormalize(vn).save(stats_path(self._checkpoint_path(extension="zip")))
            return keep_going

    class SaveBest(BaseCallback):
        """On a new best evaluation: ``best/best_model.zip`` and its ``.npz`` statistics."""

        def _on_step(self) -> bool:
            with _signals_held():
                self.model.save(str(out / "best" / "best_model.zip"))
                vn = self.model.get_vec_normalize_env()
                if vn is not None:
                    VecNormStats.from_vecnormalize(vn).save(out / "best" / "best_model_vecnormalize.npz")
            return True

    class FixedSetEval(EvalCallback):
        """Every evaluation runs the same seeded episodes (the seed list is rewound). A fresh
        run is also evaluated at its first step, before any update, so its curve starts at
        the initial policy (for residual-ppo: the base policy itself).

        Besides SB3's ``eval/evaluations.npz`` it writes ``eval/tracking.npz``: per
        evaluation, the mean over all evaluation decisions of the raw tracking terms
        ``lin_vel`` and ``yaw_rate`` (``info["reward_raw"]``, in (0, 1]). They move with the
        command tracking alone, where the return also jumps with every fall."""

        def _on_training_start(self) -> None:
            super()._on_training_start()
            self._eval_first = self.model.num_timesteps <= self.model.n_envs
            self._raw_terms: list[tuple[float, float]] = []
            self._tracking = {"timesteps": [], "lin_vel": [], "yaw_rate": []}

        def _log_success_callback(self, locals_, globals_) -> None:
            super()._log_success_callback(locals_, globals_)
            raw = locals_["info"].get("reward_raw")
            if raw is not None:
                self._raw_terms.append((raw["lin_vel"], raw["yaw_rate"]))

        def _evaluate(self) -> bool:
            self._raw_terms = []
            n_before = len(self.evaluations_timesteps)
            keep_going = super()._on_step()
            if len(self.evaluations_timesteps) > n_before and self._raw_terms:
                lin_vel, yaw_rate = np.mean(self._raw_terms, axis=0)
                for key, value in (("timesteps", self.num_timesteps), ("lin_vel", lin_vel), ("yaw_rate", yaw_rate)):
                    self._tracking[key].append(value)
                self.logger.record("eval/lin_vel_tracking", float(lin_vel))
                self.logger.record("eval/yaw_rate_tracking", float(yaw_rate))
                tmp = out / "eval" / "tracking.npz.tmp"
                with open(tmp, "wb") as f:  # written aside, then renamed: an interruption keeps the last one
                    np.savez(f, **{k: np.asarray(v) for k, v in self._tracking.items()})
                tmp.replace(out / "eval" / "tracking.npz")
            return keep_going

        def _on_step(self) -> bool:
            first = self.n_calls == 1 and self._eval_first
            if first or (self.eval_freq > 0 and self.n_calls % self.eval_freq == 0):
                self.eval_env.env_method("restart_seeds")
            if not first:
                return self._evaluate()
            freq, self.eval_freq = self.eval_freq, 1
            try:
                return self._evaluate()
            finally:
                self.eval_freq = freq

    class CriticWarmup(BaseCallback):
        """Freeze the actor (``mlp_extractor.policy_net``, ``action_net``, ``log_std``) until
        ``cfg.critic_warmup`` env steps are collected; the update after that trains both."""

        def _actor_trainable(self, trainable: bool) -> None:
            pol = self.model.policy
            for p in [*pol.mlp_extractor.policy_net.parameters(), *pol.action_net.parameters(), pol.log_std]:
                p.requires_grad_(trainable)

        def _on_training_start(self) -> None:
            self._actor_trainable(self.model.num_timesteps >= cfg.critic_warmup)

        def _on_rollout_end(self) -> None:  # runs before each update
            if self.model.num_timesteps >= cfg.critic_warmup:
                self._actor_trainable(True)

        def _on_step(self) -> bool:
            return True

    for d in ("checkpoints", "best"):
        (out / d).mkdir(parents=True, exist_ok=True)
        if residual_meta is not None:
            (out / d / "residual.json").write_text(json.dumps(residual_meta))
    ckpt = Checkpoints(save_freq=max(cfg.checkpoint_every // num_envs, 1), save_path=str(out / "checkpoints"),
                       name_prefix="rl_model", save_vecnormalize=False)
    ev = FixedSetEval(eval_venv, n_eval_episodes=cfg.eval_episodes, eval_freq=max(cfg.eval_every // num_envs, 1),
                      best_model_save_path=None, log_path=str(out / "eval"), deterministic=True,
                      callback_on_new_best=SaveBest(), verbose=0)
    return [ckpt, ev, CriticWarmup()]


# ============================================================================ CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """PPO options (added to ``solostep train``; --seed, --out, --env-kwargs, --quiet are shared)."""
    g = parser.add_argument_group("ppo / residual-ppo")
    g.add_argument("--timesteps", type=int, default=None,
                   help="env steps to train (> 0; with --resume: steps more). Default 100000")
    g.add_argument("--num-envs", type=int, default=1, help="parallel envs (SubprocVecEnv when > 1; default 1)")
    g.add_argument("--resume", default=None, metavar="CHECKPOINT",
                   help="SB3 zip to continue (its <stem>_vecnormalize.npz statistics are loaded; the step "
                        "count and the checkpoint's hyper-parameters continue; nothing is unpickled)")
    g.add_argument("--trust-checkpoint", action="store_true",
                   help="--resume: allow an old pickled <stem>_vecnormalize.pkl (unpickling can run code: "
                        "only for files you trust)")
    g.add_argument("--base", default=None, choices=BASES,
                   help="residual-ppo base policy (default mpc, or the resumed checkpoint's residual.json)")
    g.add_argument("--residual-scale", type=float, default=None,
                   help="residual-ppo scale (default PPOConfig.residual_scale = 0.3)")
    g.add_argument("--n-steps", type=int, default=None, help="rollout steps per env (default PPOConfig: 256)")
    g.add_argument("--batch-size", type=int, default=None, help="minibatch size (default PPOConfig: 64)")
    g.add_argument("--n-epochs", type=int, default=None, help="epochs per update (default PPOConfig: 10)")
    g.add_argument("--learning-rate", type=float, default=None, help="learning rate (default PPOConfig: 3e-4)")
    g.add_argument("--target-kl", type=float, default=None,
                   help="early-stop an update's epochs at approx. KL > 1.5 × this (> 0; default off)")
    g.add_argument("--log-std-init", type=float, default=None,
                   help="initial log std of the Gaussian, in [-5, 1] (default PPOConfig: -0.5 for ppo, "
                        "-2.0 for residual-ppo)")
    g.add_argument("--critic-warmup", type=int, default=None, metavar="STEPS",
                   help="env steps in which only the value net trains, actor frozen (>= 0; default 0)")
    g.add_argument("--checkpoint-every", type=int, default=None, help="env steps between checkpoints (default 10000)")
    g.add_argument("--eval-every", type=int, default=None, help="env steps between evaluations (default 5000)")
    g.add_argument("--eval-episodes", type=int, default=None, help="episodes per evaluation (default 3)")


def _positive(name: str, value, allow_none: bool = True):
    if value is None and allow_none:
        return
    if value is None or value <= 0:
        raise ValueError(f"{name} must be > 0, got {value}")


def _log_std_field(algorithm: str | None) -> str:
    """The PPOConfig field that ``--log-std-init`` sets for ``algorithm``."""
    return "residual_log_std_init" if algorithm == "residual-ppo" else "log_std_init"


def resolve_config(args: argparse.Namespace, resume_meta: dict | None) -> PPOConfig:
    cfg = PPOConfig()
    # options named as their PPOConfig field, each > 0 when given
    for name in ("n_steps", "batch_size", "n_epochs", "learning_rate", "target_kl", "checkpoint_every",
                 "eval_every", "eval_episodes"):
        v = getattr(args, name, None)
        _positive("--" + name.replace("_", "-"), v)
        if v is not None:
            setattr(cfg, name, v)
    log_std = getattr(args, "log_std_init", None)
    if log_std is not None:
        if not -5.0 <= log_std <= 1.0:
            raise ValueError(f"--log-std-init must be in [-5, 1], got {log_std}")
        setattr(cfg, _log_std_field(getattr(args, "algorithm", None)), float(log_std))
    warmup = getattr(args, "critic_warmup", None)
    if warmup is not None:
        if warmup < 0:
            raise ValueError(f"--critic-warmup must be >= 0, got {warmup}")
        cfg.critic_warmup = int(warmup)
    if resume_meta:
        cfg.residual_base = resume_meta.get("base", cfg.residual_base)
        cfg.residual_scale = float(resume_meta.get("scale", cfg.residual_scale))
    if getattr(args, "base", None) is not None:
        cfg.residual_base = args.base
    if getattr(args, "residual_scale", None) is not None:
        if not args.residual_scale >= 0:
            raise ValueError(f"--residual-scale must be >= 0, got {args.residual_scale}")
        cfg.residual_scale = float(args.residual_scale)
    return cfg


def run(args: argparse.Namespace) -> int:
    if args.algorithm not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {args.algorithm!r}; known: {', '.join(ALGORITHMS)}")
    timesteps = 100_000 if args.timesteps is None else args.timesteps
    if timesteps <= 0:
        raise ValueError(f"--timesteps must be > 0, got {timesteps}")
    if args.num_envs < 1:
        raise ValueError(f"--num-envs must be >= 1, got {args.num_envs}")
    residual = args.algorithm == "residual-ppo"
    resume = Path(args.resume) if args.resume else None
    resume_meta = ckpt = None
    if resume is not None:
        if not resume.is_file():
            raise FileNotFoundError(f"checkpoint not found: {resume}")
        from .checkpoints import find_residual_meta, read_residual_meta
        meta = find_residual_meta(resume)
        if residual and meta is not None:
            resume_meta = read_residual_meta(meta, bases=BASES)
        # every checkpoint file is read (and checked) before any env starts
        ckpt = read_resume_checkpoint(resume, trust=bool(getattr(args, "trust_checkpoint", False)))
    cfg = resolve_config(args, resume_meta)

    from .suites import make_env, parse_env_kwargs

    env_kwargs = parse_env_kwargs(args.env_kwargs)
    probe = make_env(env_kwargs)  # bad kwargs → one-line error before any worker starts
    max_decisions = int(probe.unwrapped.max_decisions)
    probe.close()

    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    from .checkpoints import VecNormStats

    torch.set_num_threads(1)
    out = Path(args.out or f"out/{args.algorithm}")
    out.mkdir(parents=True, exist_ok=True)
    base, scale = cfg.residual_base, cfg.residual_scale
    residual_meta = {"base": base, "scale": scale} if residual else None
    t0 = time.perf_counter()
    venv = make_vec_env(args.num_envs, env_kwargs, residual, base, scale, args.seed)
    eval_seeds = [cfg.eval_seed + j for j in range(cfg.eval_episodes)]
    eval_venv = None
    try:
        from stable_baselines3.common.vec_env import DummyVecEnv
        eval_venv = DummyVecEnv([lambda: make_single_env(env_kwargs, residual, base, scale, seeds=eval_seeds)])
        eval_venv = VecNormalize(eval_venv, training=False, norm_obs=cfg.norm_obs, norm_reward=False,
                                 clip_obs=cfg.clip_obs, gamma=cfg.gamma)
        venv = VecNormalize(venv, norm_obs=cfg.norm_obs, norm_reward=cfg.norm_reward,
                            clip_obs=cfg.clip_obs, gamma=cfg.gamma)
        if resume is not None:  # the checkpoint's statistics are copied into venv
            model = resume_model(ckpt, cfg, venv, residual, args, str(out / "tb"))
            start = int(model.num_timesteps)
        else:
            model = new_model(cfg, venv, residual, str(out / "tb"), args.seed)
            start = 0
        if residual_meta is not None:
            (out / "residual.json").write_text(json.dumps(residual_meta))
        # written now (an interrupted run keeps it) and again with the final step count
        config = {"algorithm": args.algorithm, "ppo": asdict(cfg), "env_kwargs": env_kwargs,
                  "max_decisions": max_decisions, "num_envs": args.num_envs, "seed": args.seed,
                  "timesteps": timesteps, "resume": str(resume) if resume else None, "start_timesteps": start,
                  "num_timesteps": None, "eval_seeds": eval_seeds, "residual": residual_meta,
                  "model": str(out / "model.zip"), "wall_s": None, "finished": False}
        _write_config(out, config)
        callbacks = _callbacks(cfg, out, args.num_envs, eval_venv, residual_meta)
        interrupted = False
        with _sigterm_as_interrupt():
            try:
                model.learn(total_timesteps=timesteps, callback=callbacks, reset_num_timesteps=resume is None,
                            tb_log_name=args.algorithm, progress_bar=not args.quiet)
            except KeyboardInterrupt:  # Ctrl-C or SIGTERM: keep what was trained since the last checkpoint
                interrupted = True
            with _signals_held(deliver=False) as held:  # a second signal does not cut the save
                model.save(str(out / "model.zip"))
                VecNormStats.from_vecnormalize(venv).save(out / "model_vecnormalize.npz")
            interrupted = interrupted or held["pending"]
    finally:
        try:
            venv.close()
        except (EOFError, BrokenPipeError, ConnectionResetError):
            pass  # workers already stopped by the same Ctrl-C
        if eval_venv is not None:
            eval_venv.close()
    config.update(num_timesteps=int(model.num_timesteps), wall_s=time.perf_counter() - t0, finished=not interrupted)
    _write_config(out, config)
    if interrupted:
        print(f"{args.algorithm}: interrupted at {model.num_timesteps} env steps; model written to "
              f"{out / 'model.zip'} (continue with --resume {out / 'model.zip'})", file=sys.stderr)
        return 130
    kind = "residual" if residual else "ppo"
    print(f"{args.algorithm}: {start} -> {model.num_timesteps} env steps, model written to {out / 'model.zip'} "
          f"({config['wall_s']:.1f} s); evaluate with solostep evaluate --policy {kind} "
          f"--checkpoint {out / 'model.zip'}")
    return 0


#: PPOConfig fields that a loaded SB3 model carries (and keeps when resumed)
_MODEL_HYPERPARAMETERS = ("n_steps", "batch_size", "n_epochs", "learning_rate", "gamma", "gae_lambda",
                          "target_kl", "ent_coef", "vf_coef", "max_grad_norm")
_INT_HYPERPARAMETERS = ("n_steps", "batch_size", "n_epochs")


@dataclass
class ResumeCheckpoint:
    """What ``--resume`` reads of a checkpoint, without unpickling anything.

    :param path: the model zip.
    :param archive: its ``policy.pth`` / ``policy.optimizer.pth`` state dicts and plain
        ``data`` values (:func:`train.checkpoints.read_sb3_zip`).
    :param stats: the VecNormalize statistics beside it, or None (fresh statistics).
    :param stats_path: their file, or None.
    :param run_config: the run's ``config.json`` (its folder or the parent), or None.
    :param run_config_path: that file, or None.
    """

    path: Path
    archive: object
    stats: object
    stats_path: Path | None
    run_config: dict | None
    run_config_path: Path | None


def read_resume_checkpoint(path: Path, trust: bool = False) -> ResumeCheckpoint:
    """Read the model zip, its statistics and its run's ``config.json`` safely.

    :param trust: allow an old pickled ``*_vecnormalize.pkl`` (``--trust-checkpoint``).
    :raises ValueError: an unreadable or unsafe file (one line naming it).
    """
    from .checkpoints import find_run_config, load_vecnormalize, read_sb3_zip

    archive = read_sb3_zip(path)
    stats, stats_file = load_vecnormalize(path, trust=trust)
    cfg_path, run_cfg = find_run_config(path)
    if run_cfg is not None and not isinstance(run_cfg.get("ppo", {}), dict):
        raise ValueError(f"{cfg_path}: 'ppo' must be an object of PPOConfig fields")
    return ResumeCheckpoint(path, archive, stats, stats_file, run_cfg, cfg_path)


def _checkpoint_value(name: str, value, where):
    """A hyper-parameter read from a checkpoint, checked (ValueError naming ``where``)."""
    if name == "target_kl" and value is None:
        return None
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value) and value >= 0
    if name in _INT_HYPERPARAMETERS:
        ok = ok and float(value).is_integer() and value >= 1
    if not ok:
        raise ValueError(f"{where}: {name} must be a {'positive integer' if name in _INT_HYPERPARAMETERS else 'number >= 0'}, "
                         f"got {value!r}")
    return int(value) if name in _INT_HYPERPARAMETERS else float(value)


def resume_model(ckpt: ResumeCheckpoint, cfg: PPOConfig, venv, residual: bool, args: argparse.Namespace,
                 tensorboard_log: str | None = None):
    """PPO rebuilt for ``--resume`` on ``venv`` (a fresh ``VecNormalize``, given the
    checkpoint's statistics here), without unpickling anything.

    The model is :func:`new_model` with the checkpoint's hyper-parameters (the run's
    ``config.json``, else the zip's plain ``data`` values, else ``cfg``), activation and
    clip range, and the layer sizes of its ``policy.pth``, whose state dict is then loaded.
    The Adam state is restored from ``policy.optimizer.pth`` when it loads with
    ``weights_only=True``; otherwise the optimizer starts afresh (a printed note says so).
    ``num_timesteps`` comes from the zip's plain ``num_timesteps``, else the
    ``_<N>_steps`` name, else ``config.json`` when it names this zip. ``cfg`` is updated
    to what trains (:func:`_adopt_checkpoint_hyperparameters`).

    :raises ValueError: the checkpoint does not fit the env (one line naming it).
    """
    import copy

    from .checkpoints import net_arch_from_state_dict, steps_from_name

    path = ckpt.path
    where = f"checkpoint {path}"
    archive, data = ckpt.archive, ckpt.archive.data
    arch, obs_dim, act_dim = net_arch_from_state_dict(archive.policy, path)
    env_obs = int(np.prod(venv.observation_space.shape))
    if obs_dim != env_obs:
        kind = "residual-ppo" if obs_dim == env_obs + 8 else "ppo" if obs_dim + 8 == env_obs else "another env"
        raise ValueError(f"cannot load checkpoint {path}: it takes observations of size {obs_dim}, "
                         f"train {args.algorithm} gives {env_obs} (a {kind} checkpoint?)")
    if arch["pi"] != arch["vf"]:
        raise ValueError(f"cannot load checkpoint {path}: separate actor {arch['pi']} and critic {arch['vf']} "
                         f"layer sizes are not supported (PPOConfig.net_arch is one list)")
    model_cfg = copy.deepcopy(cfg)
    src = (ckpt.run_config or {}).get("ppo") or {}
    for name in (*_MODEL_HYPERPARAMETERS, "clip_range"):
        if name in src:
            setattr(model_cfg, name, _checkpoint_value(name, src[name], ckpt.run_config_path))
        elif name in data:
            setattr(model_cfg, name, _checkpoint_value(name, data[name], where))
    if "activation" in src:
        if src["activation"] not in ("tanh", "relu"):
            raise ValueError(f"{ckpt.run_config_path}: ppo.activation must be tanh or relu, got {src['activation']!r}")
        model_cfg.activation = src["activation"]
    elif ckpt.run_config is None:
        print(f"note: no config.json for {path}; assuming activation {model_cfg.activation}")
    model_cfg.net_arch = list(arch["pi"])
    model = new_model(model_cfg, venv, residual, tensorboard_log, getattr(args, "seed", 0))
    try:
        model.policy.load_state_dict(archive.policy)
    except RuntimeError as exc:
        raise ValueError(f"cannot load checkpoint {path}: {str(exc).splitlines()[0]}") from None
    if ckpt.stats is not None:
        try:
            ckpt.stats.apply(venv)
        except ValueError as exc:
            raise ValueError(f"{ckpt.stats_path}: {exc}") from None
        venv.training = True
    else:
        print(f"note: no VecNormalize statistics next to {path}; starting fresh statistics")
    restored = False
    if archive.optimizer is not None:
        try:
            model.policy.optimizer.load_state_dict(archive.optimizer)
            restored = True
        except (ValueError, KeyError, TypeError, RuntimeError):
            pass
    if not restored:
        print(f"note: the optimizer state of {path} could not be read safely; Adam starts afresh")
    steps = data.get("num_timesteps")
    if not (isinstance(steps, int) and not isinstance(steps, bool) and steps >= 0):
        steps = steps_from_name(path)
    if steps is None and ckpt.run_config is not None and isinstance(ckpt.run_config.get("num_timesteps"), int):
        if Path(str(ckpt.run_config.get("model", ""))).resolve() == path.resolve():
            steps = ckpt.run_config["num_timesteps"]
    if steps is None:
        print(f"note: the step count of {path} is unknown; counting from 0")
        steps = 0
    model.num_timesteps = int(steps)
    if isinstance(data.get("_n_updates"), int):
        model._n_updates = data["_n_updates"]
    _adopt_checkpoint_hyperparameters(cfg, model, args)
    cfg.net_arch, cfg.activation, cfg.clip_range = model_cfg.net_arch, model_cfg.activation, model_cfg.clip_range
    return model


def _adopt_checkpoint_hyperparameters(cfg: PPOConfig, model, args: argparse.Namespace) -> None:
    """A resumed run trains with the checkpoint's hyper-parameters: copy them into ``cfg``
    (so config.json records what ran) and say which command-line values were not used."""
    ignored = []
    for name in _MODEL_HYPERPARAMETERS:
        value = getattr(model, name)
        if value is not None and not isinstance(value, (int, float)):
            continue  # a schedule: keep the config's number
        asked = getattr(args, name, None)
        if asked is not None and asked != value:
            ignored.append(f"--{name.replace('_', '-')} {asked} (checkpoint: {value})")
        setattr(cfg, name, value)
    # the exploration std continues from the checkpoint: record the log std this run starts at
    log_std = round(float(model.policy.log_std.detach().mean()), 4)
    asked = getattr(args, "log_std_init", None)
    if asked is not None and asked != log_std:
        ignored.append(f"--log-std-init {asked} (checkpoint: {log_std})")
    setattr(cfg, _log_std_field(args.algorithm), log_std)
    if ignored:
        print("note: --resume trains with the checkpoint's hyper-parameters; not used: " + ", ".join(ignored))


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """Within the block, SIGTERM (``kill``, a batch scheduler) raises ``KeyboardInterrupt``
    like Ctrl-C, so an interrupted run saves its model (main thread only). Inside
    :func:`_signals_held` both wait until the block ends, so no file is cut in half."""
    def handler(signum, frame):
        if _HELD["depth"]:
            _HELD["pending"] = True
            return
        raise KeyboardInterrupt

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


#: interrupts held back by :func:`_signals_held` (nesting depth, and whether one came)
_HELD = {"depth": 0, "pending": False}


@contextlib.contextmanager
def _signals_held(deliver: bool = True):
    """Hold Ctrl-C / SIGTERM (under :func:`_sigterm_as_interrupt`) while the block writes
    files; one that came meanwhile is raised as ``KeyboardInterrupt`` when the block ends
    (``deliver=False``: only recorded in the yielded ``{"pending": bool}``)."""
    _HELD["depth"] += 1
    state = {"pending": False}
    try:
        yield state
    finally:
        _HELD["depth"] -= 1
        if _HELD["depth"] == 0:
            state["pending"], _HELD["pending"] = _HELD["pending"], False
    if state["pending"] and deliver:
        raise KeyboardInterrupt


def _write_config(out: Path, config: dict) -> None:
    tmp = out / "config.json.tmp"
    tmp.write_text(json.dumps(config, indent=2, default=list))
    tmp.replace(out / "config.json")


def new_model(cfg: PPOConfig, venv, residual: bool, tensorboard_log: str | None = None, seed: int = 0):
    """A fresh SB3 ``PPO("MlpPolicy")`` on ``venv`` with ``cfg``; for ``residual`` the action
    mean starts at 0 (:func:`zero_action_mean`) with std ``exp(cfg.residual_log_std_init)``."""
    import torch
    from stable_baselines3 import PPO

    act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}.get(cfg.activation)
    if act is None:
        raise ValueError(f"PPOConfig.activation must be tanh or relu, got {cfg.activation!r}")
    arch = list(cfg.net_arch)
    policy_kwargs = dict(net_arch=dict(pi=arch, vf=arch), activation_fn=act,
                         log_std_init=cfg.residual_log_std_init if residual else cfg.log_std_init)
    model = PPO("MlpPolicy", venv, n_steps=cfg.n_steps, batch_size=cfg.batch_size, n_epochs=cfg.n_epochs,
                learning_rate=cfg.learning_rate, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda,
                clip_range=cfg.clip_range, ent_coef=cfg.ent_coef, vf_coef=cfg.vf_coef,
                max_grad_norm=cfg.max_grad_norm, target_kl=cfg.target_kl, policy_kwargs=policy_kwargs,
                tensorboard_log=tensorboard_log, seed=seed, device="cpu", verbose=0)
    if residual:
        zero_action_mean(model)
    return model


def zero_action_mean(model) -> None:
    """Zero the actor's last layer (``policy.action_net``): the Gaussian mean is 0 for every
    observation, so a residual policy starts from the base policy's behaviour."""
    import torch

    with torch.no_grad():
        model.policy.action_net.weight.zero_()
        model.policy.action_net.bias.zero_()
