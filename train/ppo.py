"""Stable-Baselines3 PPO: ``solostep train ppo`` (footstep policy learned from scratch) and
``solostep train residual-ppo`` (PPO on :class:`agents.ResidualWrapper` over the MPC expert,
or ``--base heuristic``).

Examples::

    solostep train ppo --timesteps 200000 --num-envs 2 --out out/ppo
    solostep train residual-ppo --base mpc --timesteps 50000 --out out/residual
    solostep train ppo --timesteps 100000 --resume out/ppo/model.zip --out out/ppo
    solostep train ppo --timesteps 1000000 --num-envs 64 --backend ray --ray-address 10.0.0.5:6379

With ``--backend ray`` the ``--num-envs`` envs are Ray actors spread over the cluster
(:class:`train.distributed.RayVecEnv`, one CPU each), seeded and auto-reset as
SubprocVecEnv's: the same seeds give the same rollouts and model. The learner, the
evaluation env and the output files stay in this process.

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

Without ``--quiet`` a progress bar runs on a terminal, and every evaluation prints one line
(env steps, the evaluation return, episode length, env steps/s so far), which is what a run
logged to a file shows. Notes (which checkpoint ``--resume RUN`` continues) and warnings
(what a resumed run could not take over: flags it did not use, an unreadable evaluation
curve, a fresh optimizer or statistics) are records of the ``train.ppo`` logger, which
``solostep`` writes to stderr.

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
otherwise the optimizer starts afresh and a warning says so. An old checkpoint with
only a pickled ``*_vecnormalize.pkl`` needs ``--trust-checkpoint`` (unpickling can run code).
An interrupted run (Ctrl-C or SIGTERM) writes ``model.zip`` and its ``.npz`` statistics at
the step it reached, ``config.json`` with ``"finished": false``, and exits with code 130;
``--resume`` continues it. ``--resume RUN`` (the run folder) takes the zip with the most
steps, ``model.zip`` or one of ``checkpoints/``: a run killed outright (no time to write
``model.zip``) goes on from its last checkpoint. A resumed run's ``eval/`` files start with
the evaluations its checkpoint's run recorded up to that step (``train.curves`` then draws
one curve across the resumed runs), and in the same folder ``best/`` is replaced only by a
better evaluation.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import io
import json
import logging
import os
import sys
import time
import warnings
import zipfile
from dataclasses import asdict, dataclass, field, fields
from functools import cache, partial
from pathlib import Path
from typing import Annotated, Literal, get_args, get_origin, get_type_hints

import gymnasium as gym
import numpy as np
import tyro

from .checks import check_choice, check_number
from .checkpoints import (
    VecNormStats,
    add_trust_argument,
    check_residual_base,
    find_residual_meta,
    find_run_config,
    load_vecnormalize,
    net_arch_from_state_dict,
    read_residual_meta,
    read_sb3_zip,
    stats_path,
    steps_from_name,
)
from .distributed import WorkerDied, backend_from_args, session
from .interrupts import signals_held, stop_signals_interrupt
from .jsonio import json_default
from .provenance import provenance
from .seeds import training_seed, training_seeds
from .suites import make_env, parse_env_kwargs, suite_kwargs

logger = logging.getLogger(__name__)

ALGORITHMS = ("ppo", "residual-ppo")
#: Planner bases of ``--base`` (a BC/DAgger checkpoint is the other kind).
BASES = ("mpc", "heuristic")
Activation = Literal["tanh", "relu"]
ACTIVATIONS: tuple[str, ...] = get_args(Activation)


@dataclass(frozen=True)
class Bounds:
    """The allowed range of a numeric :class:`PPOConfig` field (of each entry, for a list),
    written in its type: ``Annotated[int, Bounds(lo=0, lo_open=True)]``. An option out of it
    is one error line naming the flag and the range (:func:`train.checks.check_number`).

    :param lo: lower bound (None: none); excluded when ``lo_open``.
    :param hi: upper bound, included (None: none).
    """

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False


POSITIVE = Bounds(lo=0, lo_open=True)
NON_NEGATIVE = Bounds(lo=0)
LOG_STD = Bounds(lo=-5, hi=1)
FRACTION = Bounds(lo=0, hi=1)


@dataclass
class PPOConfig:
    """Hyper-parameters of ``solostep train ppo|residual-ppo``. Every field is a command-line
    option (``--n-steps`` for ``n_steps``, ``--base`` for ``residual_base``; ``--log-std-init``
    sets ``log_std_init`` for ppo and ``residual_log_std_init`` for residual-ppo), built by
    tyro from the field: its docstring is the help, its default the option's default, its
    ``Literal`` type the choices and its :class:`Bounds` the range checked
    (:func:`add_arguments`, :func:`resolve_config`).

    One env step is one footstep decision (0.16 s simulated with ``decision="step"``, 62
    per 10 s episode); PPO ran at 34–41 env steps/s per worker on the VM of
    2026-12-20 (``python -m benchmarks.bench_ppo``; an earlier VM was 3.6× slower).
    """

    n_steps: Annotated[int, POSITIVE] = 256
    """rollout steps per env per update"""
    batch_size: Annotated[int, POSITIVE] = 64
    """minibatch size (n_steps * num_envs should be a multiple)"""
    n_epochs: Annotated[int, POSITIVE] = 10
    """optimisation epochs per update"""
    learning_rate: Annotated[float, POSITIVE] = 3e-4
    """Adam step size (constant)"""
    gamma: Annotated[float, Bounds(lo=0, hi=1, lo_open=True)] = 0.99
    """discount per decision (0.99: horizon ~100 decisions = 16 s)"""
    gae_lambda: Annotated[float, FRACTION] = 0.95
    """GAE lambda"""
    clip_range: Annotated[float, POSITIVE] = 0.2
    """PPO ratio clip"""
    ent_coef: Annotated[float, NON_NEGATIVE] = 0.0
    """entropy bonus"""
    vf_coef: Annotated[float, NON_NEGATIVE] = 0.5
    """value loss weight"""
    max_grad_norm: Annotated[float, POSITIVE] = 0.5
    """gradient clip"""
    target_kl: Annotated[float | None, POSITIVE, tyro.conf.arg(metavar="KL")] = None
    """early-stop an update's epochs at approx. KL > 1.5 × this (> 0; None: off)"""
    net_arch: Annotated[list[int], Bounds(lo=1), tyro.conf.arg(metavar="SIZE")] = field(
        default_factory=lambda: [256, 256])
    """hidden layer sizes, the same for the actor and the (separate) critic"""
    activation: Activation = "tanh"
    """hidden-layer activation"""
    log_std_init: Annotated[float, LOG_STD] = -0.5
    """initial log std of the Gaussian, in [-5, 1] (ppo: std 0.61)"""
    residual_log_std_init: Annotated[tyro.conf.Suppress[float], LOG_STD] = -2.0
    """residual-ppo: initial log std (std 0.14: stay near the base), set by --log-std-init; a resumed
    run records the checkpoint's mean log std, where its exploration continues"""
    residual_scale: Annotated[float, NON_NEGATIVE] = 0.3
    """residual-ppo: action units per residual unit"""
    residual_base: Annotated[str, tyro.conf.arg(name="base", metavar="BASE")] = "mpc"
    """residual-ppo base policy: mpc, heuristic, or a BC/DAgger student's checkpoint (its model.pt or
    folder, e.g. baselines/dagger_stones: PPO fine-tunes the student, starting from its behaviour);
    a resumed run: its checkpoint's residual.json"""
    critic_warmup: Annotated[int, NON_NEGATIVE, tyro.conf.arg(metavar="STEPS")] = 0
    """env steps (all envs) in which only the value net trains, actor and log std frozen: the critic
    first learns the base policy's values, so the actor's first updates follow real advantages
    instead of an untrained critic's noise"""
    norm_obs: bool = True
    """VecNormalize observations"""
    norm_reward: bool = True
    """VecNormalize rewards (by the discounted-return std)"""
    clip_obs: Annotated[float, POSITIVE] = 10.0
    """VecNormalize observation clip"""
    checkpoint_every: Annotated[int, POSITIVE] = 10_000
    """env steps (all envs) between checkpoints"""
    eval_every: Annotated[int, POSITIVE] = 5_000
    """env steps (all envs) between evaluations"""
    eval_episodes: Annotated[int, POSITIVE] = 3
    """evaluation episodes, seeds training_seed(eval_seed + 0..eval_episodes-1)"""
    eval_seed: Annotated[int, NON_NEGATIVE] = 10_000
    """first seed of the periodic evaluation, in the training stream (a fixed set, every evaluation)"""


# ============================================================================ envs
def make_single_env(env_kwargs: dict, residual: bool, base: str, scale: float, seeds: list | None = None):
    """One ``Monitor``-wrapped env (``ResidualWrapper`` over ``base`` when ``residual``);
    module-level so SubprocVecEnv workers can build it. ``seeds``: every reset cycles
    through this fixed list (the evaluation env)."""
    # torch, SB3 and agents (which loads torch) on first use: parsing the command line stays light
    import torch
    from stable_baselines3.common.monitor import Monitor

    torch.set_num_threads(1)
    env = make_env(env_kwargs)  # gym.make("envs:Solo12Footstep-v0", ...)
    if residual:
        from agents import ResidualWrapper

        from .evaluate import base_policy
        env = ResidualWrapper(env, base_policy(base, env), scale)
    env = Monitor(env)
    return FixedSeeds(env, seeds) if seeds is not None else env


class FixedSeeds(gym.Wrapper):
    """Reset ``k`` uses ``seeds[k % len(seeds)]``; :meth:`restart_seeds` rewinds to 0.
    It also keeps the raw tracking terms ``(lin_vel, yaw_rate)`` of every step's
    ``info["reward_raw"]`` until :meth:`take_raw_terms` (read through the VecEnv's
    public ``env_method``).

    :param env: the env to reset.
    :param seeds: the reset seeds, cycled through.
    """

    def __init__(self, env: gym.Env, seeds):
        super().__init__(env)
        self.seeds, self.next_seed_index, self.raw_terms = [int(s) for s in seeds], 0, []

    def restart_seeds(self) -> None:
        self.next_seed_index, self.raw_terms = 0, []

    def take_raw_terms(self) -> list:
        terms, self.raw_terms = self.raw_terms, []
        return terms

    def reset(self, *, seed=None, options=None):
        s = self.seeds[self.next_seed_index % len(self.seeds)]
        self.next_seed_index += 1
        return self.env.reset(seed=s, options=options)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        raw = info.get("reward_raw")
        if raw is not None:
            self.raw_terms.append((raw["lin_vel"], raw["yaw_rate"]))
        return obs, reward, terminated, truncated, info


def make_vec_env(n: int, env_kwargs: dict, residual: bool, base: str, scale: float, seed: int,
                 backend: str = "local"):
    """``n`` envs, env ``i`` reset first with ``training_seed(seed + i)`` (the training stream of
    :mod:`train.seeds`, which no evaluation uses): ``DummyVecEnv`` for 1, ``SubprocVecEnv`` otherwise;
    with ``backend="ray"`` a :class:`train.distributed.RayVecEnv` (one Ray actor per env,
    inside a :func:`train.distributed.session`). Every env is :func:`make_single_env`, so the
    backends give the same rollouts."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    fns = [partial(make_single_env, env_kwargs, residual, base, scale) for _ in range(n)]
    if backend == "ray":
        from .distributed import RayVecEnv  # built on SB3 and Ray at first use
        venv = RayVecEnv(fns)
    else:
        venv = DummyVecEnv(fns) if n == 1 else SubprocVecEnv(fns)
    venv.seed(training_seed(seed))  # SB3 seeds env i with seed + i
    return venv


# ============================================================================ callbacks
def eval_history(run: Path, upto: int) -> dict | None:
    """The evaluations a run folder recorded up to env step ``upto`` (``eval/evaluations.npz``
    and ``eval/tracking.npz``), for a resumed run to continue its curve: later entries belong
    to steps the resumed checkpoint never reached and are dropped. None when there are none
    or the files cannot be read (a warning says so)."""
    npz = run / "eval" / "evaluations.npz"
    if not npz.is_file():
        return None
    try:
        with np.load(npz, allow_pickle=False) as data:
            keep = np.asarray(data["timesteps"]) <= upto
            hist = {"timesteps": data["timesteps"][keep].tolist(), "results": data["results"][keep].tolist(),
                    "ep_lengths": data["ep_lengths"][keep].tolist(), "tracking": None}
        tracking = run / "eval" / "tracking.npz"
        if tracking.is_file():
            with np.load(tracking, allow_pickle=False) as data:
                keep = np.asarray(data["timesteps"]) <= upto
                hist["tracking"] = {k: data[k][keep].tolist() for k in ("timesteps", "lin_vel", "yaw_rate")}
    except (OSError, EOFError, ValueError, KeyError, IndexError, zipfile.BadZipFile) as exc:  # e.g. a write cut short
        logger.warning("the evaluations in %s could not be read (%s); the curve starts afresh", run / "eval", exc)
        return None
    return hist


def _callbacks(cfg: PPOConfig, out: Path, num_envs: int, eval_venv, residual_meta: dict | None,
               history: dict | None = None, history_is_here: bool = False, log=None):
    from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

    # Only SB3's documented callback hooks are overridden (_on_step, _on_training_start,
    # _on_rollout_end: the methods its custom-callback guide asks a subclass to write).

    class Checkpoints(BaseCallback):
        """Every ``save_freq`` calls: ``<save_path>/rl_model_<N>_steps.zip`` (SB3's ``save``) and
        the VecNormalize statistics beside it as ``rl_model_<N>_steps_vecnormalize.npz``
        (:class:`train.checkpoints.VecNormStats`; what evaluate and --resume read)."""

        def __init__(self, save_freq: int, save_path: Path):
            super().__init__()
            self.save_freq, self.save_path = save_freq, save_path

        def _on_step(self) -> bool:
            if self.n_calls % self.save_freq == 0:
                path = self.save_path / f"rl_model_{self.num_timesteps}_steps.zip"
                with signals_held():  # an interrupt waits until both files are written
                    self.model.save(str(path))
                    vn = self.model.get_vec_normalize_env()
                    if vn is not None:
                        VecNormStats.from_vecnormalize(vn).save(stats_path(path))
            return True

    class SaveBest(BaseCallback):
        """On a new best evaluation: ``best/best_model.zip`` and its ``.npz`` statistics."""

        def _on_step(self) -> bool:
            with signals_held():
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
        ``lin_vel`` and ``yaw_rate`` (``info["reward_raw"]``, in (0, 1], kept by the
        evaluation env's :class:`FixedSeeds` wrapper). They move with the command tracking
        alone, where the return also jumps with every fall."""

        def _on_training_start(self) -> None:
            super()._on_training_start()
            self.eval_first = self.model.num_timesteps <= self.model.n_envs
            self.t_start, self.start_steps = time.perf_counter(), self.model.num_timesteps
            self.tracking = {"timesteps": [], "lin_vel": [], "yaw_rate": []}
            if history is not None:   # a resumed run: its curve goes on (SB3 would start the files afresh)
                self.evaluations_timesteps = list(history["timesteps"])
                self.evaluations_results = [list(r) for r in history["results"]]
                self.evaluations_length = [list(n) for n in history["ep_lengths"]]
                if history["tracking"] is not None:
                    self.tracking = {k: list(v) for k, v in history["tracking"].items()}
                if history_is_here and self.evaluations_results:   # best/ holds that run's best so far
                    self.best_mean_reward = float(max(np.mean(r) for r in self.evaluations_results))

        def evaluate_and_track(self) -> bool:
            n_before = len(self.evaluations_timesteps)
            keep_going = super()._on_step()   # SB3 writes log_path (evaluations.writing.npz) in place
            evaluated = len(self.evaluations_timesteps) > n_before
            if evaluated:
                # renamed over evaluations.npz: an interruption in SB3's write keeps the last whole file
                os.replace(f"{self.log_path}.npz", out / "eval" / "evaluations.npz")
            if log is not None and evaluated:
                # one line per evaluation: a run logged to a file shows its progress (the
                # progress bar draws on a terminal only)
                returns, lengths = self.evaluations_results[-1], self.evaluations_length[-1]
                rate = (self.num_timesteps - self.start_steps) / max(time.perf_counter() - self.t_start, 1e-9)
                log(f"{self.num_timesteps} env steps: eval return {np.mean(returns):.1f} ± {np.std(returns):.1f}, "
                    f"length {np.mean(lengths):.0f} decisions ({len(returns)} episodes); {rate:.1f} env steps/s")
            raw_terms = self.eval_env.env_method("take_raw_terms")[0] if evaluated else []
            if raw_terms:
                lin_vel, yaw_rate = np.mean(raw_terms, axis=0)
                for key, value in (("timesteps", self.num_timesteps), ("lin_vel", lin_vel), ("yaw_rate", yaw_rate)):
                    self.tracking[key].append(value)
                self.logger.record("eval/lin_vel_tracking", float(lin_vel))
                self.logger.record("eval/yaw_rate_tracking", float(yaw_rate))
                tmp = out / "eval" / "tracking.npz.tmp"
                with open(tmp, "wb") as f:  # written aside, then renamed: an interruption keeps the last one
                    np.savez(f, **{k: np.asarray(v) for k, v in self.tracking.items()})
                tmp.replace(out / "eval" / "tracking.npz")
            return keep_going

        def _on_step(self) -> bool:
            first = self.n_calls == 1 and self.eval_first
            if first or (self.eval_freq > 0 and self.n_calls % self.eval_freq == 0):
                self.eval_env.env_method("restart_seeds")
            if not first:
                return self.evaluate_and_track()
            freq, self.eval_freq = self.eval_freq, 1
            try:
                return self.evaluate_and_track()
            finally:
                self.eval_freq = freq

    class CriticWarmup(BaseCallback):
        """Freeze the actor (``mlp_extractor.policy_net``, ``action_net``, ``log_std``) until
        ``cfg.critic_warmup`` env steps are collected; the update after that trains both."""

        def set_actor_trainable(self, trainable: bool) -> None:
            pol = self.model.policy
            for p in [*pol.mlp_extractor.policy_net.parameters(), *pol.action_net.parameters(), pol.log_std]:
                p.requires_grad_(trainable)

        def _on_training_start(self) -> None:
            self.set_actor_trainable(self.model.num_timesteps >= cfg.critic_warmup)

        def _on_rollout_end(self) -> None:  # runs before each update
            if self.model.num_timesteps >= cfg.critic_warmup:
                self.set_actor_trainable(True)

        def _on_step(self) -> bool:
            return True

    for d in ("checkpoints", "best"):
        (out / d).mkdir(parents=True, exist_ok=True)
        if residual_meta is not None:
            (out / d / "residual.json").write_text(json.dumps(residual_meta))
    ckpt = Checkpoints(save_freq=max(cfg.checkpoint_every // num_envs, 1), save_path=out / "checkpoints")
    ev = FixedSetEval(eval_venv, n_eval_episodes=cfg.eval_episodes, eval_freq=max(cfg.eval_every // num_envs, 1),
                      best_model_save_path=None, log_path=str(out / "eval"), deterministic=True,
                      callback_on_new_best=SaveBest(), verbose=0)
    ev.log_path = str(out / "eval" / "evaluations.writing")   # np.savez adds .npz; renamed after each write
    return [ckpt, ev, CriticWarmup()]


# ============================================================================ CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """PPO options (added to ``solostep train``; --seed, --out, --env-kwargs, --quiet are shared).

    The :class:`PPOConfig` options are tyro's (:func:`cli_options`): flags, help and defaults
    come from the dataclass, and tyro converts the values given (:class:`_TyroValue`; a bool's
    ``--x`` / ``--no-x`` carries none).
    """
    g = parser.add_argument_group("ppo / residual-ppo")
    g.add_argument("--timesteps", type=int, default=None,
                   help="env steps to train (> 0; with --resume: steps more). Default 100000")
    g.add_argument("--num-envs", type=int, default=1, help="parallel envs (SubprocVecEnv when > 1; --backend ray: one Ray actor "
                        "each, one CPU each; default 1)")
    g.add_argument("--resume", default=None, metavar="CHECKPOINT",
                   help="SB3 zip to continue (its <stem>_vecnormalize.npz statistics are loaded; the step "
                        "count and the checkpoint's hyper-parameters continue; nothing is unpickled), or a "
                        "run folder: its model.zip or checkpoints/ zip with the most steps")
    add_trust_argument(g, "--resume from an old pickled <stem>_vecnormalize.pkl")
    for opt in cli_options():
        # default None: "not given", so that resolve_config keeps a resumed run's residual.json
        # and --resume can name the flags it did not use
        if opt.flag_only:
            g.add_argument(opt.flags[0], action=argparse.BooleanOptionalAction, dest=opt.dest, default=None,
                           help=opt.help)
        else:
            g.add_argument(*opt.flags, action=_TyroValue, field_name=opt.field_name, dest=opt.dest, default=None,
                           nargs=opt.nargs, metavar=opt.metavar, choices=opt.choices, help=opt.help)


@dataclass(frozen=True)
class CliOption:
    """One :class:`PPOConfig` option as tyro builds it.

    :param flags: its flags (``("--norm-obs", "--no-norm-obs")`` for a bool).
    :param field_name: the :class:`PPOConfig` field tyro parses it into.
    :param dest: the ``argparse.Namespace`` attribute (the first flag, ``--base`` → ``base``).
    :param nargs: ``None`` (one value) or ``"+"`` (a list).
    :param metavar: how the help names its value (tyro's: ``INT``, ``FLOAT``, a field's own).
    :param choices: the values of a ``Literal`` field, else None.
    :param help: the field's docstring and its default, as tyro writes them.
    :param flag_only: a bool field's ``--x`` / ``--no-x`` pair (no value).
    """

    flags: tuple[str, ...]
    field_name: str
    dest: str
    nargs: str | None
    metavar: str | None
    choices: tuple | None
    help: str
    flag_only: bool


#: PPOConfig fields without an option of their own (``tyro.conf.Suppress``): the field whose
#: option sets them for residual-ppo (:func:`log_std_field`)
_SHARED_OPTION = {"residual_log_std_init": "log_std_init"}


@cache
def cli_options() -> tuple[CliOption, ...]:
    """The options tyro makes of :class:`PPOConfig`, in field order, read off its argparse
    parser; ``--log-std-init``'s help also names the residual-ppo field it sets."""
    with warnings.catch_warnings():
        # tyro 1.0 marks get_parser deprecated, yet it is tyro's one argparse view of a dataclass,
        # which the parser solostep train shares with bc/dagger needs (tyro is pinned in
        # constraints.txt; tests/test_ppo.py checks every flag)
        warnings.simplefilter("ignore", DeprecationWarning)
        parser = tyro.extras.get_parser(PPOConfig, add_help=False)
    shared_help = {owner: f"; residual-ppo: sets {name} (default: {_field_default(name)})"
                   for name, owner in _SHARED_OPTION.items()}
    options = []
    for action in parser._actions:  # read only: argparse has no public list of its options
        name = action.dest.replace("-", "_")
        flag_only = action.nargs == 0  # tyro's --x / --no-x pair (its own copy of argparse's action)
        # an empty list sets no PPOConfig list field (net_arch: no layers), so at least one value
        nargs = None if flag_only or action.nargs == 1 else "+"
        text = action.help + shared_help.get(name, "")
        options.append(CliOption(
            flags=tuple(action.option_strings), field_name=name,
            dest=action.option_strings[0][2:].replace("-", "_"), nargs=nargs, metavar=action.metavar,
            choices=tuple(action.choices) if action.choices else None, help=text, flag_only=flag_only))
    return tuple(options)


class _TyroValue(argparse.Action):
    """A :class:`PPOConfig` option in the shared ``solostep train`` parser: the values given
    are converted by tyro, as ``tyro.cli(PPOConfig)`` converts them; a value tyro refuses is
    the parser's one-line error (exit 2)."""

    def __init__(self, option_strings, dest, *, field_name: str, **kwargs):
        super().__init__(option_strings, dest, **kwargs)
        self.field_name = field_name

    def __call__(self, parser, namespace, values, option_string=None):
        flag = option_string or self.option_strings[0]
        tokens = list(values) if isinstance(values, list) else [values]
        try:
            value = parse_option(self.field_name, [flag, *tokens])
        except ValueError:
            parser.error(f"argument {flag}: invalid {self.metavar} value: {' '.join(tokens)!r}")
        setattr(namespace, self.dest, value)


def parse_option(name: str, argv: list[str]):
    """The value of :class:`PPOConfig` field ``name`` that tyro parses from ``argv`` (one
    option and its values, ``["--net-arch", "64", "64"]``).

    :raises ValueError: tyro refuses the value.
    """
    refused = io.StringIO()
    try:
        # tyro draws a multi-line box for some refusals even with console_outputs=False
        with contextlib.redirect_stderr(refused), contextlib.redirect_stdout(refused):
            cfg = tyro.cli(PPOConfig, args=argv, console_outputs=False)
    except SystemExit:
        raise ValueError(f"tyro refused {' '.join(argv)}") from None
    return getattr(cfg, name)


def config_options() -> dict[str, list]:
    """``{option flag: [PPOConfig fields it sets]}`` in field order (one field each, except
    ``--log-std-init``: ``log_std_init`` for ppo, ``residual_log_std_init`` for residual-ppo)."""
    by_field = {f.name: f for f in fields(PPOConfig)}
    out = {opt.flags[0]: [by_field[opt.field_name]] for opt in cli_options()}
    for name, owner in _SHARED_OPTION.items():
        flag = next(opt.flags[0] for opt in cli_options() if opt.field_name == owner)
        out[flag].append(by_field[name])
    return out


def _field_default(name: str):
    return getattr(PPOConfig(), name)


@cache
def _field_types() -> dict:
    return get_type_hints(PPOConfig, include_extras=True)


def field_bounds(name: str) -> Bounds | None:
    """The :class:`Bounds` in the type of :class:`PPOConfig` field ``name``, or None."""
    return next((m for m in getattr(_field_types()[name], "__metadata__", ()) if isinstance(m, Bounds)), None)


def field_choices(name: str) -> tuple | None:
    """The values of a ``Literal`` :class:`PPOConfig` field, or None."""
    hint = _field_types()[name]
    base = get_args(hint)[0] if get_origin(hint) is Annotated else hint
    return get_args(base) if get_origin(base) is Literal else None


def _checked(flag: str, name: str, value):
    """An option's value checked against its field's choices or :class:`Bounds` (ValueError
    naming ``flag`` and the allowed range)."""
    if name == "residual_base":
        return check_residual_base(flag, value, BASES)
    choices = field_choices(name)
    if choices is not None:
        return check_choice(flag, value, choices)
    bounds = field_bounds(name)
    if bounds is None or isinstance(value, bool) or value is None:
        return value
    limits = dict(lo=bounds.lo, hi=bounds.hi, lo_open=bounds.lo_open)
    if isinstance(value, (list, tuple)):
        return [check_number(flag, v, **limits) for v in value]
    check_number(flag, value, **limits)
    return int(value) if isinstance(_field_default(name), int) else float(value)


def log_std_field(algorithm: str | None) -> str:
    """The PPOConfig field that ``--log-std-init`` sets for ``algorithm``."""
    return "residual_log_std_init" if algorithm == "residual-ppo" else "log_std_init"


def resolve_config(args: argparse.Namespace, resume_meta: dict | None) -> PPOConfig:
    """:class:`PPOConfig` with the options given in ``args`` (an option left at ``None`` keeps
    the field default, or for ``--base`` / ``--residual-scale`` the resumed run's
    ``residual.json`` values in ``resume_meta``).

    :raises ValueError: an option out of its range (one line naming it).
    """
    cfg = PPOConfig()
    if resume_meta:
        cfg.residual_base = resume_meta.get("base", cfg.residual_base)
        cfg.residual_scale = float(resume_meta.get("scale", cfg.residual_scale))
    algorithm = getattr(args, "algorithm", None)
    for opt in cli_options():
        value = getattr(args, opt.dest, None)
        if value is None:
            continue
        name = opt.field_name
        if name == "log_std_init":
            name = log_std_field(algorithm)
        setattr(cfg, name, _checked(opt.flags[0], name, value))
    return cfg


def _forget_pending_step(venv) -> None:
    """Drop the step an interrupt cut short in a ``SubprocVecEnv``. A signal inside its
    ``step_wait`` can leave it ``waiting`` for results it has already read from the pipes
    (SIGTERM to the learner alone: the workers answered and wait for the next command), and
    ``close()`` would then block on them for ever; the workers still read the close command
    and exit. (The Ray vec env keeps its pending results as references: its close gathers
    them safely.)"""
    from stable_baselines3.common.vec_env import SubprocVecEnv

    base = venv.unwrapped
    if isinstance(base, SubprocVecEnv) and base.waiting:
        base.waiting = False


def run(args: argparse.Namespace) -> int:
    if args.algorithm not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {args.algorithm!r}; known: {', '.join(ALGORITHMS)}")
    timesteps = check_number("--timesteps", 100_000 if args.timesteps is None else args.timesteps, 0, lo_open=True)
    check_number("--num-envs", args.num_envs, 1)
    backend, address = backend_from_args(args)
    residual = args.algorithm == "residual-ppo"
    resume = Path(args.resume) if args.resume else None
    resume_meta = ckpt = None
    if resume is not None and resume.is_dir():
        resume, steps = newest_checkpoint(resume)
        logger.info("--resume %s: continuing from %s (%d env steps)", args.resume, resume, steps)
    if resume is not None:
        if not resume.is_file():
            raise FileNotFoundError(f"checkpoint not found: {resume}")
        meta = find_residual_meta(resume)
        if residual and meta is not None:
            resume_meta = read_residual_meta(meta, bases=BASES)
        # every checkpoint file is read (and checked) before any env starts
        ckpt = read_resume_checkpoint(resume, trust=bool(getattr(args, "trust_checkpoint", False)))
    cfg = resolve_config(args, resume_meta)

    suite = args.suite or "flat"
    env_kwargs = suite_kwargs(suite, parse_env_kwargs(args.env_kwargs))
    earlier = (ckpt.run_config or {}) if ckpt is not None else {}
    if args.suite is None and args.env_kwargs is None and isinstance(earlier.get("env_kwargs"), dict):
        # a resumed run goes on with the scenarios it trained on, not the default suite
        suite = str(earlier.get("suite") or "flat")
        env_kwargs = suite_kwargs(suite, earlier["env_kwargs"])
        logger.info("--resume: training on the run's suite %s (its env kwargs)", suite)
    probe = make_env(env_kwargs)  # bad kwargs → one-line error before any worker starts
    max_decisions = int(probe.unwrapped.max_decisions)
    probe.close()

    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    torch.set_num_threads(1)
    out = Path(args.out or f"out/{args.algorithm}")
    out.mkdir(parents=True, exist_ok=True)
    base, scale = cfg.residual_base, cfg.residual_scale
    residual_meta = {"base": base, "scale": scale} if residual else None
    # a local Ray instance gets a CPU for every env (oversubscribed as SubprocVecEnv would be)
    with session(backend, address, num_cpus=max(os.cpu_count() or 1, args.num_envs)):
        t0 = time.perf_counter()
        venv = make_vec_env(args.num_envs, env_kwargs, residual, base, scale, args.seed, backend)
        eval_seeds = list(training_seeds(cfg.eval_seed, cfg.eval_episodes))
        eval_venv = None
        try:
            eval_venv = DummyVecEnv([lambda: make_single_env(env_kwargs, residual, base, scale, seeds=eval_seeds)])
            eval_venv = VecNormalize(eval_venv, training=False, norm_obs=cfg.norm_obs, norm_reward=False,
                                     clip_obs=cfg.clip_obs, gamma=cfg.gamma)
            venv = VecNormalize(venv, norm_obs=cfg.norm_obs, norm_reward=cfg.norm_reward,
                                clip_obs=cfg.clip_obs, gamma=cfg.gamma)
            if resume is not None:  # the checkpoint's statistics are copied into venv
                model = resume_model(ckpt, cfg, venv, residual, args, str(out / "tb"))
                start = int(model.num_timesteps)
                # a resumed run meets new scenarios, not the ones its first steps met again
                venv.seed(training_seed(args.seed + start))
            else:
                model = new_model(cfg, venv, residual, str(out / "tb"), args.seed)
                start = 0
            if residual_meta is not None:
                (out / "residual.json").write_text(json.dumps(residual_meta))
            # written now (an interrupted run keeps it) and again with the final step count
            config = {"algorithm": args.algorithm, "ppo": asdict(cfg), "suite": suite, "env_kwargs": env_kwargs,
                      "max_decisions": max_decisions, "num_envs": args.num_envs, "seed": args.seed,
                      "timesteps": timesteps, "resume": str(resume) if resume else None, "start_timesteps": start,
                      "num_timesteps": None, "eval_seeds": eval_seeds, "residual": residual_meta,
                      "model": str(out / "model.zip"), "wall_s": None, "finished": False,
                      "backend": backend, "provenance": provenance()}
            if resume is not None:   # read now: --out may be the resumed folder, its config.json replaced below
                from .baselines import resumed_baseline
                config["resumed_from"] = resumed_baseline(config)
            _write_config(out, config)
            history, history_here = None, False
            if resume is not None:
                run_dir = ckpt.run_config_path.parent if ckpt.run_config_path is not None else resume.parent
                history = eval_history(run_dir, start)
                earlier_seeds = (ckpt.run_config or {}).get("eval_seeds")
                if history is not None and earlier_seeds is not None and list(earlier_seeds) != eval_seeds:
                    logger.warning("%s evaluated other episodes (eval_seeds); its curve is not continued", run_dir)
                    history = None
                history_here = run_dir.resolve() == out.resolve()
            callbacks = _callbacks(cfg, out, args.num_envs, eval_venv, residual_meta, history, history_here,
                                   log=None if args.quiet else lambda line: print(f"{args.algorithm}: {line}", flush=True))
            interrupted, lost = False, None
            with stop_signals_interrupt():
                try:
                    with warnings.catch_warnings():
                        # SB3's progress bar is tqdm.rich, which warns that it is experimental
                        warnings.filterwarnings("ignore", message="rich is experimental")
                        model.learn(total_timesteps=timesteps, callback=callbacks, reset_num_timesteps=resume is None,
                                    tb_log_name=args.algorithm, progress_bar=not args.quiet)
                except KeyboardInterrupt:  # Ctrl-C or SIGTERM: keep what was trained since the last checkpoint
                    interrupted = True
                except WorkerDied as exc:  # a Ray env actor or its node gone: the same, and say so
                    interrupted, lost = True, exc
                with signals_held(deliver=False) as held:  # a second signal does not cut the save
                    model.save(str(out / "model.zip"))
                    VecNormStats.from_vecnormalize(venv).save(out / "model_vecnormalize.npz")
                interrupted = interrupted or held["pending"]
        finally:
            _forget_pending_step(venv)   # after a normal end there is none
            try:
                venv.close()
            except (EOFError, BrokenPipeError, ConnectionResetError):
                pass  # workers already stopped by the same Ctrl-C
            if eval_venv is not None:
                eval_venv.close()
        config.update(num_timesteps=int(model.num_timesteps), wall_s=time.perf_counter() - t0, finished=not interrupted)
        _write_config(out, config)
        if interrupted:
            why = f"error: {lost}: stopped" if lost is not None else "interrupted"
            print(f"{args.algorithm}: {why} at {model.num_timesteps} env steps; model written to "
                  f"{out / 'model.zip'} (continue with --resume {out / 'model.zip'})", file=sys.stderr)
            return 1 if lost is not None else 130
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


def checkpoint_steps(path: Path, data: dict, run_config: dict | None) -> int | None:
    """Env steps a model zip was saved at: its plain ``num_timesteps`` (``data``), else the
    ``_<N>_steps`` name, else the run's ``config.json`` when it names this zip; else None."""
    steps = data.get("num_timesteps")
    if isinstance(steps, int) and not isinstance(steps, bool) and steps >= 0:
        return steps
    steps = steps_from_name(path)
    if steps is None and run_config is not None and isinstance(run_config.get("num_timesteps"), int):
        if Path(str(run_config.get("model", ""))).resolve() == Path(path).resolve():
            steps = run_config["num_timesteps"]
    return steps


def newest_checkpoint(run: Path) -> tuple[Path, int]:
    """The model zip of run folder ``run`` saved at the most env steps (``model.zip`` or
    ``checkpoints/rl_model_<N>_steps.zip``) and that step count: what ``--resume RUN``
    continues, so that a run killed between checkpoints goes on from the last one.

    :raises FileNotFoundError: the folder holds no model zip of known step count.
    """
    run_cfg = find_run_config(run / "model.zip")[1]
    found = []
    for zip_path in [run / "model.zip", *sorted((run / "checkpoints").glob("*_steps.zip"))]:
        if zip_path.is_file():
            steps = checkpoint_steps(zip_path, read_sb3_zip(zip_path).data, run_cfg)
            if steps is not None:
                found.append((steps, zip_path.name == "model.zip", zip_path))
    if not found:
        raise FileNotFoundError(f"--resume {run}: no model.zip or checkpoints/*_steps.zip of known step count")
    steps, _, newest = max(found)
    return newest, steps


def read_resume_checkpoint(path: Path, trust: bool = False) -> ResumeCheckpoint:
    """Read the model zip, its statistics and its run's ``config.json`` safely.

    :param trust: allow an old pickled ``*_vecnormalize.pkl`` (``--trust-checkpoint``).
    :raises ValueError: an unreadable or unsafe file (one line naming it).
    """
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
    ``weights_only=True``; otherwise the optimizer starts afresh (a warning says so).
    ``num_timesteps`` comes from the zip's plain ``num_timesteps``, else the
    ``_<N>_steps`` name, else ``config.json`` when it names this zip. ``cfg`` is updated
    to what trains (:func:`_adopt_checkpoint_hyperparameters`).

    :raises ValueError: the checkpoint does not fit the env (one line naming it).
    """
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
        if src["activation"] not in ACTIVATIONS:
            raise ValueError(f"{ckpt.run_config_path}: ppo.activation must be tanh or relu, got {src['activation']!r}")
        model_cfg.activation = src["activation"]
    elif ckpt.run_config is None:
        logger.warning("no config.json for %s; assuming activation %s", path, model_cfg.activation)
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
        logger.warning("no VecNormalize statistics next to %s; starting fresh statistics", path)
    restored = False
    if archive.optimizer is not None:
        try:
            model.policy.optimizer.load_state_dict(archive.optimizer)
            restored = True
        except (ValueError, KeyError, TypeError, RuntimeError):
            pass
    if not restored:
        logger.warning("the optimizer state of %s could not be read safely; Adam starts afresh", path)
    steps = checkpoint_steps(path, data, ckpt.run_config)
    if steps is None:
        logger.warning("the step count of %s is unknown; counting from 0", path)
        steps = 0
    model.num_timesteps = int(steps)
    if isinstance(data.get("_n_updates"), int):
        model._n_updates = data["_n_updates"]
    _adopt_checkpoint_hyperparameters(cfg, model, args, model_cfg)
    return model


def _adopt_checkpoint_hyperparameters(cfg: PPOConfig, model, args: argparse.Namespace,
                                      model_cfg: PPOConfig | None = None) -> None:
    """A resumed run trains with the checkpoint's hyper-parameters: copy them into ``cfg``
    (so config.json records what ran; ``model_cfg``: the network's layer sizes, activation
    and clip range it was rebuilt with) and say which command-line values were not used."""
    ignored = []
    for name in ("net_arch", "activation", "clip_range") if model_cfg is not None else ():
        value, asked = getattr(model_cfg, name), getattr(args, name, None)
        if asked is not None and asked != value:
            ignored.append(f"--{name.replace('_', '-')} {asked} (checkpoint: {value})")
        setattr(cfg, name, value)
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
    setattr(cfg, log_std_field(args.algorithm), log_std)
    if ignored:
        logger.warning("--resume trains with the checkpoint's hyper-parameters; not used: %s", ", ".join(ignored))


def _write_config(out: Path, config: dict) -> None:
    tmp = out / "config.json.tmp"
    tmp.write_text(json.dumps(config, indent=2, default=json_default))
    tmp.replace(out / "config.json")


def new_model(cfg: PPOConfig, venv, residual: bool, tensorboard_log: str | None = None, seed: int = 0):
    """A fresh SB3 ``PPO("MlpPolicy")`` on ``venv`` with ``cfg``; for ``residual`` the action
    mean starts at 0 (:func:`zero_action_mean`) with std ``exp(cfg.residual_log_std_init)``."""
    import torch
    from stable_baselines3 import PPO

    act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}.get(cfg.activation)
    if act is None:
        raise ValueError(f"PPOConfig.activation must be one of {', '.join(ACTIVATIONS)}, got {cfg.activation!r}")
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
