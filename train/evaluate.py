"""Evaluate footstep policies on the seeded evaluation suites and write results.json/csv/png.

Example::

    solostep evaluate --policy mpc heuristic --suite flat --episodes 50 --out out/eval
    solostep evaluate --policy bc --checkpoint out/bc/model.pt --suite all --episodes 20
    solostep evaluate --checkpoint out/residual/best/best_model.zip --video --video-size 640x480
    solostep evaluate --policy mpc --suite all --episodes 200 --backend ray --ray-address 10.0.0.5:6379

Checkpoints load without running code from them (:mod:`train.checkpoints`): a BC ``.pt``
with ``torch.load(weights_only=True)``, an SB3 zip's ``policy.pth`` state dict only (the
policy rebuilt from its layer sizes and the run's ``config.json``), the VecNormalize
statistics from ``<stem>_vecnormalize.npz``. Old pickled files (``*_vecnormalize.pkl``, a
BC ``.pt`` with pickled objects) need ``--trust-checkpoint``. ``--checkpoint`` alone infers
the kind from the run folder (``config.json``'s algorithm, or a ``residual.json``), so
``R/model.zip``, ``R/best/best_model.zip`` and ``R/checkpoints/*.zip`` of a residual run
evaluate as ``residual``; the residual base and scale used are printed and recorded in
``results.json`` (``"residual"``). ``--video`` records ``--video-fps`` (30) frames per
simulated second, between decisions too.

Episode ``j`` of every policy uses seed ``--seed + j``, so all policies meet identical
scenarios (commands, pushes, friction, mass: ``info["scenario"]``). The seeds lie in
``[0, 2**32 − 1]``: the seeds above are the training stream of ``collect``, ``train dagger``
and ``train ppo`` (:mod:`train.seeds`), which an evaluation never meets. Success = the episode
reaches its time limit (``episode_seconds``) without a fall. ``--num-workers N`` runs the
episodes in N worker processes (:func:`train.distributed.map_local`). ``--backend ray`` runs the
episodes as Ray tasks (:mod:`train.distributed`; ``--ray-address``, else ``RAY_ADDRESS``,
else a Ray instance started here), each a function of its seed: ``results.json`` is the
local one, wall times aside. On a cluster of several machines, ``--checkpoint`` must be
readable at the same path on every node.

Every finished episode is appended at once to ``<out>/episodes.partial.jsonl`` (removed
when ``results.json`` is written), so an interrupted evaluation (Ctrl-C, or SIGTERM, which
stops it the same way: exit code 130, never inside the write of a record) loses only the
episodes that were running: ``--resume`` takes over the recorded episodes of the same policy, suite, env
kwargs and checkpoint and runs the other seeds (each episode depends on its seed alone, so
the result is that of an uninterrupted run, wall times aside). ``results.json`` also records
its ``"provenance"``: the code (commit), the installed packages and the host (CPU model, torch's
instruction set; :mod:`train.provenance`), so that results of two machines can be compared.

Metrics per policy and suite (means over episodes unless said otherwise):

- ``success_rate`` and ``success_ci95`` (Wilson score interval, 95%);
- ``mean_episode_s``: simulated seconds until the fall or the time limit;
- ``vel_rmse`` (m/s) / ``yaw_rmse`` (rad/s): RMSE over decisions of the mean horizontal
  velocity over the decision (displacement / duration, in the yaw frame at its start)
  minus the mean ramped command, and the same for the yaw rate;
- ``cost_of_transport``: Σ joint energy ``|τ·q̇|`` / Σ (m·g·horizontal distance), pooled
  over the episodes (m includes the added mass);
- ``foot_slip``: mean over decisions of the foot-slip reward term (m/s summed over feet);
- ``lin_vel_term``: mean over all decisions (pooled) of the raw velocity-tracking reward
  term ``info["reward_raw"]["lin_vel"]`` (1 = perfect tracking), the quantity that
  ``train ppo`` evaluations log in ``eval/tracking.npz``;
- ``action_abs``: mean over decisions of the mean |applied action| (the footholds' offset
  from the heuristic ones in action units: 0 for ``zero``); ``residual_abs`` (``residual``
  only): the same of the residual's correction, |applied action − base action|;
- ``mean_return``; ``mpc_failures``: force-MPC fallbacks of the env's controller plus, for
  ``mpc``, failed expert solves (a sum); ``wall_s``: wall-clock seconds of the evaluation.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import imageio.v2 as imageio
import numpy as np
import pybullet

from envs.kinematics import yaw_from_quat
from mpc.references import rotate_xy

from .checkpoints import (RESIDUAL_BASES, add_trust_argument, build_actor_critic, check_residual_base,
                          find_residual_meta, find_run_config, find_vecnormalize, infer_kind, load_vecnormalize,
                          read_residual_meta, read_sb3_zip, resolve_checkpoint, student_checkpoint)
from .checks import MAX_SEED, check_episodes, check_folder, check_number, check_seeds
from .cli import run_module
from .distributed import add_backend_args, backend_from_args, map_episodes, session, worker_state
from .interrupts import signals_held, stop_signals_interrupt
from .jsonio import json_default
from .provenance import provenance
from .seeds import is_training_seed
from .stats import wilson
from .suites import SUITES, make_env, parse_env_kwargs, resolve_suites, suite_kwargs

logger = logging.getLogger(__name__)

POLICIES = ("heuristic", "heuristic-snap", "scan-snap", "mpc", "bc", "dagger", "ppo", "residual", "random", "zero", "nominal")
METRICS = ("success_rate", "mean_episode_s", "vel_rmse", "yaw_rmse", "cost_of_transport",
           "foot_slip", "lin_vel_term", "mean_return", "mpc_failures", "wall_s")


# ============================================================================ policies
def _find_vecnormalize(zip_path: Path) -> Path | None:
    """The statistics file of a model zip (:func:`train.checkpoints.find_vecnormalize`)."""
    return find_vecnormalize(zip_path)


class SB3Policy:
    """An SB3 PPO model zip behind ``predict``, loaded without running code from the files.

    Only the zip's ``policy.pth`` state dict is read (``torch.load(weights_only=True)``;
    never the cloudpickled ``data`` entries): the SB3 ``ActorCriticPolicy`` is rebuilt from
    its layer sizes, the activation in the run's ``config.json`` (default tanh) and the
    given spaces. The observation normalisation is the ``.npz`` of VecNormalize statistics
    next to it if present (:func:`train.checkpoints.find_vecnormalize`).

    :param path: the model zip.
    :param observation_space: the env's observation space (default: sized from the zip).
    :param action_space: the env's action space (default: ``Box(-1, 1)`` sized from the zip).
    :param trust: allow an old pickled VecNormalize (``.pkl``) and, should the safe rebuild
        fail, SB3's ``PPO.load`` (both unpickle: only for files you trust).
    """

    def __init__(self, path: Path, observation_space=None, action_space=None, trust: bool = False):
        path = Path(path)
        _, run_cfg = find_run_config(path)
        ppo_cfg = (run_cfg or {}).get("ppo")
        activation = str(ppo_cfg.get("activation", "tanh")) if isinstance(ppo_cfg, dict) else "tanh"
        self.model = None  # SB3 PPO, only when loaded with trust after the safe rebuild failed
        try:
            self.policy = build_actor_critic(read_sb3_zip(path).policy, observation_space, action_space,
                                             activation, path)
        except ValueError:
            if not trust:
                raise
            from stable_baselines3 import PPO
            try:
                self.model = PPO.load(str(path), device="cpu")
            except Exception as exc:
                raise ValueError(f"cannot load SB3 checkpoint {path}: {exc}") from None
            self.policy = self.model.policy
        self.vecnorm, self.vecnorm_path = load_vecnormalize(path, trust=trust)
        n_obs = int(np.prod(self.policy.observation_space.shape))
        if self.vecnorm is not None and self.vecnorm.obs_mean.shape != (n_obs,):
            raise ValueError(f"VecNormalize statistics {self.vecnorm_path} are for observations of size "
                             f"{self.vecnorm.obs_mean.size}, the model {path} takes {n_obs}")

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        o = np.asarray(obs, dtype=np.float32)
        if self.vecnorm is not None:
            o = self.vecnorm.normalize_obs(o)
        return self.policy.predict(o, state=state, episode_start=episode_start, deterministic=deterministic)


def infer_policy(checkpoint: str) -> str:
    """Policy kind of a checkpoint path (:func:`train.checkpoints.infer_kind`): a ``.pt`` is
    ``bc`` (``dagger`` per its ``config.json``); a ``.zip`` is ``residual`` when its run's
    ``config.json`` says ``residual-ppo`` or a ``residual.json`` is beside it or in the
    parent folder (``checkpoints/``, ``best/``), else ``ppo``."""
    return infer_kind(checkpoint)


def check_policy(name: str, checkpoint: str | None) -> None:
    """Bad input → ValueError / FileNotFoundError naming it (before any rollout)."""
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; known: {', '.join(POLICIES)}")
    if name in ("bc", "dagger", "ppo", "residual"):
        if not checkpoint:
            raise ValueError(f"--policy {name} needs --checkpoint PATH "
                             f"({'a model.pt from solostep train' if name in ('bc', 'dagger') else 'an SB3 model zip'})")
        if not Path(checkpoint).is_file():
            raise FileNotFoundError(f"checkpoint not found: {checkpoint}")


def resolve_residual(checkpoint: str | None, base: str = "heuristic", scale: float = 0.3) -> dict:
    """Base and scale of ``--policy residual``: the checkpoint's ``residual.json`` (beside it,
    else in the parent folder) wins over ``base`` / ``scale``.

    :returns: ``{"base", "scale", "source"}``, ``source`` the ``residual.json`` path or
        ``"command line"``.
    :raises ValueError: a bad ``residual.json`` (naming it and the allowed bases) or ``base``.
    """
    meta = find_residual_meta(checkpoint) if checkpoint else None
    if meta is not None:
        return {**read_residual_meta(meta), "source": str(meta)}
    check_residual_base("--residual-base", base)
    return {"base": base, "scale": float(scale), "source": "command line"}


#: Policies that need no checkpoint (:func:`policy_on` builds them on an env).
PLANNER_POLICIES = ("heuristic", "heuristic-snap", "scan-snap", "mpc", "random", "zero", "nominal")


def policy_on(name: str, env, seed: int = 0):
    """Policy ``name`` of :data:`PLANNER_POLICIES` acting on ``env`` (planner policies read
    its simulator state; ``random`` is seeded with ``seed``)."""
    from agents import (HeuristicPolicy, HeuristicSnapPolicy, MPCExpert, NominalPolicy, RandomPolicy, ScanSnapPolicy,
                        ZeroPolicy)

    makers = {"heuristic": HeuristicPolicy, "heuristic-snap": HeuristicSnapPolicy, "nominal": NominalPolicy,
              "mpc": MPCExpert, "zero": lambda _env: ZeroPolicy(),
              "scan-snap": lambda e: ScanSnapPolicy(action_scale=e.unwrapped.action_scale),
              "random": lambda e: RandomPolicy(e.action_space, seed=seed)}
    if name not in makers:
        raise ValueError(f"policy must be one of {', '.join(PLANNER_POLICIES)} (no checkpoint), got {name!r}")
    return makers[name](env)


def load_student(checkpoint, env, trust: bool = False):
    """The BC/DAgger student of ``checkpoint`` (its ``model.pt``), checked to fit ``env``'s
    observation and action sizes."""
    from agents import BCPolicy

    policy = BCPolicy.load(checkpoint, trust=trust)
    n_obs, n_act = int(np.prod(env.observation_space.shape)), int(np.prod(env.action_space.shape))
    if (policy.obs_dim, policy.act_dim) != (n_obs, n_act):
        raise ValueError(f"checkpoint {checkpoint} takes observations of size {policy.obs_dim} and gives "
                         f"{policy.act_dim} actions; the env of this suite has {n_obs} and {n_act} "
                         f"(a terrain suite's observation carries the height scan)")
    return policy


def base_policy(base: str, env, trust: bool = False):
    """A residual's base policy on ``env``: one of :data:`RESIDUAL_BASES`, or a BC/DAgger
    student (:func:`train.checkpoints.check_residual_base`)."""
    if base in RESIDUAL_BASES:
        return policy_on(base, env)
    return load_student(student_checkpoint(base), env, trust)


def build(name: str, env_kwargs: dict, checkpoint: str | None = None, seed: int = 0,
          render_mode: str | None = None, residual_base: str = "heuristic", residual_scale: float = 0.3,
          trust: bool = False):
    """``(env, policy)`` for policy ``name`` (the env is wrapped for ``residual``; its base
    and scale: :func:`resolve_residual`). ``trust`` allows checkpoints that need unpickling."""
    # agents loads torch (its BC student): only when a policy is built
    from agents import ResidualWrapper

    env = make_env(env_kwargs, render_mode=render_mode)
    try:
        if name in PLANNER_POLICIES:
            return env, policy_on(name, env, seed)
        if name in ("bc", "dagger"):
            return env, load_student(checkpoint, env, trust)
        if name == "ppo":
            return env, SB3Policy(Path(checkpoint), env.observation_space, env.action_space, trust=trust)
        if name == "residual":
            res = resolve_residual(checkpoint, residual_base, residual_scale)
            wrapped = ResidualWrapper(env, base_policy(res["base"], env, trust), res["scale"])
            return wrapped, SB3Policy(Path(checkpoint), wrapped.observation_space, wrapped.action_space, trust=trust)
    except BaseException:
        env.close()
        raise
    env.close()
    raise ValueError(f"unknown policy {name!r}")


# ============================================================================ episodes
def run_episode(env, policy, seed: int, recorder: "VideoRecorder | None" = None) -> dict:
    """One episode; returns its metrics and its scenario. ``recorder`` (a
    :class:`VideoRecorder` on ``env``) records its frames."""
    u = env.unwrapped
    t0 = time.perf_counter()
    obs, info = env.reset(seed=int(seed))
    scenario = info["scenario"]
    if recorder is not None:
        recorder.start()
    ret, n, fell = 0.0, 0, False
    v_err2, w_err2, slip, lin_vel_term, energy, dist = [], [], [], [], 0.0, 0.0
    applied, correction, base = [], [], info.get("base_action")   # base_action: a ResidualWrapper's
    s = u.sim.state()
    pos, yaw, t, cmd = s.base_pos[:2].copy(), yaw_from_quat(s.base_quat), info["t"], info["command_in_effect"]
    while True:
        action, _ = policy.predict(obs, deterministic=True)
        obs, r, term, trunc, info = env.step(action)
        n += 1
        ret += float(r)
        a_env = np.asarray(info.get("env_action", np.clip(action, -1.0, 1.0)), dtype=float)
        applied.append(float(np.abs(a_env).mean()))
        if base is not None:
            correction.append(float(np.abs(a_env - base).mean()))
        base = info.get("base_action")
        s = u.sim.state()
        pos1, yaw1, t1, cmd1 = s.base_pos[:2].copy(), yaw_from_quat(s.base_quat), info["t"], info["command_in_effect"]
        dt = max(t1 - t, 1e-9)
        d = pos1 - pos
        v = rotate_xy(-yaw, d) / dt                      # horizontal frame of the decision
        cm = 0.5 * (np.asarray(cmd) + np.asarray(cmd1))
        v_err2.append(float(np.sum((v - cm[:2]) ** 2)))
        w_err2.append(float((math.remainder(yaw1 - yaw, 2 * math.pi) / dt - cm[2]) ** 2))
        slip.append(info["reward_raw"]["foot_slip"])
        lin_vel_term.append(info["reward_raw"]["lin_vel"])
        energy += info["reward_raw"]["energy"]
        dist += float(np.hypot(*d))
        pos, yaw, t, cmd = pos1, yaw1, t1, cmd1
        if term or trunc:
            fell = bool(term)
            break
    if recorder is not None:
        recorder.stop()
    ctrl = u.controller
    failures = int(ctrl.stats.mpc_failures) if ctrl is not None else 0
    mass = float(ctrl.kin.total_mass) + float(scenario["added_mass"])
    return {
        "seed": int(seed), "success": not fell, "episode_s": float(info["t"]), "decisions": n,
        "return": ret, "vel_mse": float(np.mean(v_err2)), "yaw_mse": float(np.mean(w_err2)),
        "foot_slip": float(np.mean(slip)), "lin_vel_term_sum": float(np.sum(lin_vel_term)), "energy": energy,
        "mgd": mass * 9.81 * dist, "action_abs": float(np.mean(applied)),
        "residual_abs": float(np.mean(correction)) if correction else None,
        "mpc_failures": failures, "wall_s": time.perf_counter() - t0, "scenario": scenario,
    }


@dataclass
class _Rollout:
    """The env and policy of one spec in a process (its :func:`train.distributed.worker_state`)."""

    env: Any
    policy: Any

    def close(self) -> None:
        self.env.close()


def spec_episode(spec: dict, episode: Callable | None, seed: int) -> dict:
    """Episode ``seed`` of ``spec`` (kwargs of :func:`build`), run by ``episode`` (default
    :func:`run_episode`) in this process: what every backend runs. The env and policy are
    built at the first episode of a spec in a process and kept for its next ones."""
    rollout = worker_state(("evaluate", spec), lambda: _Rollout(*build(**spec)))
    policy = rollout.policy
    if hasattr(policy, "seed_episode"):   # RandomPolicy: its draws depend on the seed, not on the episodes before
        policy.seed_episode(seed)
    before = getattr(policy, "failures", 0)
    res = (episode or run_episode)(rollout.env, policy, seed)
    res["mpc_failures"] += getattr(policy, "failures", 0) - before
    return res


def run_episodes(spec: dict, seeds: list, num_workers: int | None = 1, progress: bool = True, desc: str = "",
                 episode: Callable | None = None, backend: str = "local", on_episode: Callable | None = None,
                 done: dict | None = None) -> list:
    """Episodes of ``spec`` (kwargs of :func:`build`) for ``seeds``, in order.

    :param num_workers: ``backend="local"``: worker processes (``None``: 1, this process);
        ``"ray"``: episodes at once (``None``: as many as the cluster's CPUs run).
    :param episode: ``episode(env, policy, seed) -> dict`` run per seed (a module-level
        function, so that worker processes can import it); default :func:`run_episode`. Its
        dict must have ``mpc_failures`` (expert failures are added to it).
    :param backend: ``"local"`` (this machine's processes) or ``"ray"`` (Ray tasks, inside a
        :func:`train.distributed.session`); both run :func:`spec_episode` per seed
        (:func:`train.distributed.map_episodes`), so the results are the same.
    :param on_episode: called as ``on_episode(index, result)`` when each episode that runs
        finishes (to save progress; ``index`` into the seeds that run, the calls in the
        order of completion).
    :param done: ``{seed: result}`` of episodes already run (an interrupted run's records):
        taken as they are, and only the other seeds run (an episode depends on its seed
        alone, so the list equals that of running them all).
    """
    done = done or {}
    todo = [s for s in seeds if s not in done]
    ran = {}
    for index, res in map_episodes(partial(spec_episode, spec, episode), todo, backend=backend,
                                   num_workers=num_workers, desc=desc, progress=progress):
        ran[todo[index]] = res
        if on_episode is not None:
            on_episode(index, res)
    return [done[s] if s in done else ran[s] for s in seeds]


# ============================================================================ aggregation
def aggregate(eps: list, wall_s: float) -> dict:
    n = len(eps)
    k = sum(e["success"] for e in eps)
    mgd = sum(e["mgd"] for e in eps)
    return {
        "episodes": n,
        "success_rate": k / n,
        "success_ci95": list(wilson(k, n)),
        "mean_episode_s": float(np.mean([e["episode_s"] for e in eps])),
        "vel_rmse": float(math.sqrt(np.mean([e["vel_mse"] for e in eps]))),
        "yaw_rmse": float(math.sqrt(np.mean([e["yaw_mse"] for e in eps]))),
        "cost_of_transport": float(sum(e["energy"] for e in eps) / mgd) if mgd > 0 else float("nan"),
        "foot_slip": float(np.mean([e["foot_slip"] for e in eps])),
        # episodes recorded before this metric existed (pooled old folders) give nan
        "lin_vel_term": float(sum(e["lin_vel_term_sum"] for e in eps) / sum(e["decisions"] for e in eps))
        if all("lin_vel_term_sum" in e for e in eps) else float("nan"),
        "mean_return": float(np.mean([e["return"] for e in eps])),
        "action_abs": float(np.mean([e["action_abs"] for e in eps]))
        if all("action_abs" in e for e in eps) else float("nan"),
        **({"residual_abs": float(np.mean([e["residual_abs"] for e in eps]))}
           if all(e.get("residual_abs") is not None for e in eps) else {}),
        "mpc_failures": int(sum(e["mpc_failures"] for e in eps)),
        "wall_s": float(wall_s),
    }


def markdown_table(results: dict) -> str:
    cols = ["policy", "suite", "episodes", "success", "CI95", "ep s", "vel rmse", "yaw rmse",
            "CoT", "slip", "return", "MPC fail", "wall s"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for pol, suites in results.items():
        for suite, m in suites.items():
            lo, hi = m["success_ci95"]
            lines.append(f"| {pol} | {suite} | {m['episodes']} | {m['success_rate']:.2f} | [{lo:.2f}, {hi:.2f}] | "
                         f"{m['mean_episode_s']:.2f} | {m['vel_rmse']:.3f} | {m['yaw_rmse']:.3f} | "
                         f"{m['cost_of_transport']:.2f} | {m['foot_slip']:.3f} | {m['mean_return']:.2f} | "
                         f"{m['mpc_failures']} | {m['wall_s']:.1f} |")
    return "\n".join(lines)


def plot_metrics(results: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = ["success_rate", "mean_episode_s", "vel_rmse", "yaw_rmse", "cost_of_transport",
             "foot_slip", "mean_return", "mpc_failures"]
    policies = list(results)
    suites = sorted({s for p in results.values() for s in p}, key=lambda s: list(SUITES).index(s))
    fig, axes = plt.subplots(2, 4, figsize=(16, 7))
    width = 0.8 / max(len(suites), 1)
    x = np.arange(len(policies))
    for ax, metric in zip(axes.ravel(), names):
        for j, suite in enumerate(suites):
            vals = [results[p].get(suite, {}).get(metric, np.nan) for p in policies]
            yerr = None
            if metric == "success_rate":
                lo = [v - results[p][suite]["success_ci95"][0] if suite in results[p] else 0 for p, v in zip(policies, vals)]
                hi = [results[p][suite]["success_ci95"][1] - v if suite in results[p] else 0 for p, v in zip(policies, vals)]
                # Wilson bounds can sit a rounding error inside the rate (0 or 1 successes)
                yerr = np.maximum(0.0, np.array([lo, hi], dtype=float))
            ax.bar(x + (j - (len(suites) - 1) / 2) * width, vals, width, yerr=yerr, capsize=3, label=suite)
        ax.set_xticks(x, policies, rotation=30)
        ax.set_title(metric)
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


# ============================================================================ CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", nargs="+", default=None, metavar="NAME",
                        help=f"policies to evaluate: {', '.join(POLICIES)} (default heuristic, or "
                             f"the kind of --checkpoint)")
    parser.add_argument("--checkpoint", default=None, metavar="PATH",
                        help="model for bc/dagger (model.pt) or ppo/residual (SB3 zip, with the VecNormalize "
                             "statistics <stem>_vecnormalize.npz next to it if present); alone, its kind is "
                             "inferred (residual when the run's config.json or a residual.json says so)")
    add_trust_argument(parser, "checkpoints that need unpickling (an old VecNormalize .pkl, a BC .pt with "
                               "pickled objects, and an SB3 zip whose policy.pth is not a plain state dict, which "
                               "is then opened with SB3's PPO.load and its pickled 'data')")
    parser.add_argument("--suite", nargs="+", default=["flat"], metavar="SUITE",
                        help=f"suites: {', '.join(list(SUITES) + ['all'])} (default flat)")
    parser.add_argument("--env-kwargs", default=None, metavar="JSON", help="env kwargs overriding the suite's")
    parser.add_argument("--episodes", type=int, default=10, help="episodes per policy and suite (default 10)")
    parser.add_argument("--seed", type=int, default=0, help="episode j uses seed SEED+j (default 0)")
    add_backend_args(parser, num_workers=True)
    parser.add_argument("--out", default="out/eval", metavar="DIR", help="output folder (default out/eval)")
    parser.add_argument("--video", action="store_true", help="mp4 of the first episode per policy and suite")
    parser.add_argument("--video-size", default="640x480", metavar="WxH", help="video frame size (default 640x480)")
    parser.add_argument("--video-fps", type=int, default=30,
                        help="video frames per simulated second, 1..1000 (default 30; real-time playback)")
    parser.add_argument("--residual-base", default="heuristic", choices=("heuristic", "mpc", "zero"),
                        help="base policy of --policy residual (residual.json next to the checkpoint wins)")
    parser.add_argument("--residual-scale", type=float, default=0.3, help="residual scale (default 0.3)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.add_argument("--resume", action="store_true",
                        help=f"take over the episodes an interrupted run of the same settings recorded in "
                             f"<out>/{PARTIAL_NAME}, run the others")


#: the episodes of an evaluation in progress, one JSON line each (see the module docstring)
PARTIAL_NAME = "episodes.partial.jsonl"


def _partial_key(name: str, suite: str, spec: dict) -> str:
    """What must match for a recorded episode to be taken over (the trust flag aside)."""
    return json.dumps({"policy": name, "suite": suite, **{k: v for k, v in spec.items() if k != "trust"}},
                      sort_keys=True, default=json_default)


def read_partial(path: Path) -> dict:
    """``{key: {seed: episode}}`` of an episodes file; a line cut by an interruption (the
    last one) or not of this format is skipped."""
    out: dict = {}
    if not path.is_file():
        return out
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            rec = json.loads(line)
            key, ep = rec["key"], rec["episode"]
            out.setdefault(key, {})[int(ep["seed"])] = ep
        except (ValueError, KeyError, TypeError):
            continue
    return out


def _ends_mid_line(path: Path) -> bool:
    """Whether a non-empty file's last byte is not a newline (a record cut by a kill)."""
    if not path.is_file() or path.stat().st_size == 0:
        return False
    with open(path, "rb") as fh:
        fh.seek(-1, os.SEEK_END)
        return fh.read(1) != b"\n"


def parse_video_size(text: str) -> tuple[int, int]:
    """``"WxH"`` → ``(W, H)``, each in 16..4096; else ValueError naming ``--video-size``."""
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise ValueError(f"--video-size must be WxH (e.g. 640x480), got {text!r}") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise ValueError(f"--video-size must be within 16x16..4096x4096, got {text!r}")
    return w, h


def run(args: argparse.Namespace) -> int:
    trust = bool(getattr(args, "trust_checkpoint", False))
    if args.checkpoint and Path(args.checkpoint).is_dir():   # a run or baseline folder: its model file
        args.checkpoint = str(resolve_checkpoint(args.checkpoint))
    if args.checkpoint and not args.policy and not Path(args.checkpoint).is_file():
        raise FileNotFoundError(f"checkpoint not found: {args.checkpoint}")
    policies = args.policy or ([infer_policy(args.checkpoint)] if args.checkpoint else ["heuristic"])
    for name in policies:
        check_policy(name, args.checkpoint)
    video_size = parse_video_size(getattr(args, "video_size", "640x480"))
    video_fps = int(check_number("--video-fps", getattr(args, "video_fps", 30), 1, 1000))
    residual = None
    if "residual" in policies:
        residual = resolve_residual(args.checkpoint, args.residual_base, args.residual_scale)
        # part of the result (results.json records it too): which residual policy was evaluated
        print(f"residual: base {residual['base']}, scale {residual['scale']:g} (from {residual['source']})")
    suites = resolve_suites(args.suite)
    overrides = parse_env_kwargs(args.env_kwargs)
    episodes = check_episodes(args.episodes)
    if is_training_seed(args.seed):   # the streams are disjoint: evaluation never meets a training scenario
        raise ValueError(f"--seed must be in [0, {MAX_SEED - episodes + 1}], got {args.seed}: seeds above {MAX_SEED} "
                         f"are the training stream (collect, train dagger, train ppo)")
    check_seeds("--seed", args.seed, episodes)
    check_folder("--out", args.out)
    backend, address = backend_from_args(args)   # also checks --num-workers
    for suite in suites:   # validate the env kwargs before any rollout
        make_env(suite_kwargs(suite, overrides)).close()
    for name in policies:  # load every checkpoint here: a failure inside a worker would hang the pool
        env, _ = build(name, suite_kwargs(suites[0], overrides), args.checkpoint, args.seed,
                       residual_base=args.residual_base, residual_scale=args.residual_scale, trust=trust)
        env.close()
    # SIGTERM stops it as Ctrl-C does (exit code 130), never inside the write of a record
    with stop_signals_interrupt(), session(backend, address):
        return _evaluate(args, policies, suites, overrides, residual, trust, video_size, video_fps, backend)


def _evaluate(args: argparse.Namespace, policies: list, suites: list, overrides: dict, residual: dict | None,
              trust: bool, video_size: tuple[int, int], video_fps: int, backend: str) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    seeds = check_seeds("--seed", args.seed, args.episodes)
    partial_path = out / PARTIAL_NAME
    resume = bool(getattr(args, "resume", False))
    recorded = read_partial(partial_path) if resume else {}
    if partial_path.is_file() and not resume:
        logger.warning(f"{partial_path}: the episodes of an interrupted run are replaced (--resume takes them over)")
    # resuming appends (the records stay for a later resume), after the line an interruption cut
    cut = resume and _ends_mid_line(partial_path)
    with open(partial_path, "a" if resume else "w", encoding="utf-8") as partial:
        if cut:
            partial.write("\n")
        results, episodes = {}, {}
        for name in policies:
            results[name], episodes[name] = {}, {}
            for suite in suites:
                spec = {"name": name, "env_kwargs": suite_kwargs(suite, overrides), "checkpoint": args.checkpoint,
                        "seed": args.seed, "residual_base": args.residual_base, "residual_scale": args.residual_scale,
                        "trust": trust}
                key = _partial_key(name, suite, spec)
                resumed = {s: e for s, e in recorded.get(key, {}).items() if s in seeds}

                def record(_index, ep, key=key):
                    with signals_held():   # a record is written whole
                        partial.write(json.dumps({"key": key, "episode": ep}, default=json_default) + "\n")
                        partial.flush()

                if resumed:
                    logger.info(f"{name}/{suite}: {len(resumed)} of {len(seeds)} episodes taken over from "
                                f"{partial_path}")
                t0 = time.perf_counter()
                eps = run_episodes(spec, seeds, args.num_workers, progress=not args.quiet, desc=f"{name}/{suite}",
                                   backend=backend, on_episode=record, done=resumed)
                results[name][suite] = aggregate(eps, time.perf_counter() - t0)
                episodes[name][suite] = [{k: v for k, v in e.items() if k != "scenario"} for e in eps]
                if args.video:
                    _video(spec, seeds[0], out / "videos" / f"{name}_{suite}.mp4", size=video_size, fps=video_fps)
    doc = {"seeds": list(seeds), "suites": {s: suite_kwargs(s, overrides) for s in suites},
           "results": results, "episodes": episodes, "provenance": provenance()}
    if residual is not None:
        doc["residual"] = residual
    tmp = out / "results.json.tmp"
    tmp.write_text(json.dumps(doc, indent=2, default=json_default))
    os.replace(tmp, out / "results.json")   # an interrupted write leaves the earlier file whole
    partial_path.unlink()
    with open(out / "results.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["policy", "suite", "episodes", "success_rate", "success_ci95_lo", "success_ci95_hi"] + list(METRICS[1:]))
        for pol, ss in results.items():
            for suite, m in ss.items():
                w.writerow([pol, suite, m["episodes"], m["success_rate"], *m["success_ci95"]] + [m[k] for k in METRICS[1:]])
    plot_metrics(results, out / "metrics.png")
    table = markdown_table(results)
    print(table)
    print(f"results written to {out / 'results.json'}, {out / 'results.csv'}, {out / 'metrics.png'}")
    return 0


class VideoRecorder:
    """Video of an episode at ``fps`` frames per simulated second, written as it runs.

    Frames come from the env's public ``frame_callback`` hook (run after every physics
    tick), so the video shows the motion between decisions (a decision is 0.16 s). Each
    frame is ``sim.render`` from a camera following the base (the env's ``render()``
    camera, at ``size``), with the controller's landing targets drawn as squares (FL red,
    FR green, HL blue, HR yellow).

    :param env: the footstep env (or a wrapper of it).
    :param writer: anything with ``append_data(frame)`` (an imageio writer).
    :param size: ``(width, height)`` in pixels (default 640×480).
    :param fps: frames per simulated second (default 30).
    """

    #: camera of the env's ``render()``: distance (m), yaw / pitch / vertical fov (deg)
    CAMERA = {"distance": 1.0, "yaw": 45.0, "pitch": -25.0, "fov": 60.0}
    FOOT_COLOURS = np.array([[230, 30, 30], [30, 200, 30], [30, 90, 240], [240, 200, 20]], dtype=np.uint8)

    def __init__(self, env, writer, size: tuple[int, int] = (640, 480), fps: int = 30):
        self.env = env.unwrapped
        self.writer = writer
        self.width, self.height = int(size[0]), int(size[1])
        self.fps = int(fps)
        self.frames = 0
        self._last = -1

    def start(self) -> None:
        """Record the frame of the state after ``reset`` and hook into the ticks."""
        sim = self.env.sim
        self._last = int(math.floor(sim.t * self.fps + 1e-6))
        self._capture(sim.state())
        self.env.frame_callback = self

    def stop(self) -> None:
        self.env.frame_callback = None

    def __call__(self, tick: int, state) -> None:
        k = int(math.floor(tick * self.env.sim.dt * self.fps + 1e-6))
        if k > self._last:
            self._last = k
            self._capture(state)

    def _capture(self, state) -> None:
        cam, W, H = self.CAMERA, self.width, self.height
        target = np.asarray(state.base_pos, dtype=float)
        img = self.env.sim.render(width=W, height=H, target=target, **cam)
        ctrl = self.env.controller
        if ctrl is not None:
            view = np.array(pybullet.computeViewMatrixFromYawPitchRoll(
                cameraTargetPosition=target.tolist(), distance=cam["distance"], yaw=cam["yaw"],
                pitch=cam["pitch"], roll=0.0, upAxisIndex=2)).reshape(4, 4).T
            proj = np.array(pybullet.computeProjectionMatrixFOV(fov=cam["fov"], aspect=W / H, nearVal=0.01,
                                                         farVal=20.0)).reshape(4, 4).T
            xy = np.asarray(ctrl.targets, dtype=float).reshape(4, 2)
            clip = np.column_stack([xy, np.zeros(4), np.ones(4)]) @ (proj @ view).T
            r = max(3, W // 160)
            for i in range(4):
                if clip[i, 3] <= 1e-6:
                    continue
                u = int(round((clip[i, 0] / clip[i, 3] + 1.0) * 0.5 * W))
                v = int(round((1.0 - clip[i, 1] / clip[i, 3]) * 0.5 * H))
                u0, u1, v0, v1 = max(u - r, 0), min(u + r + 1, W), max(v - r, 0), min(v + r + 1, H)
                if u0 < u1 and v0 < v1:
                    img[v0:v1, u0:u1] = self.FOOT_COLOURS[i]
        self.writer.append_data(img)
        self.frames += 1


def _video(spec: dict, seed: int, path: Path, size: tuple[int, int] = (640, 480), fps: int = 30) -> int:
    """Write the mp4 of episode ``seed`` of ``spec`` (:class:`VideoRecorder`); returns the
    number of frames."""
    env, policy = build(**spec)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with imageio.get_writer(str(path), fps=fps, macro_block_size=1) as writer:
            rec = VideoRecorder(env, writer, size, fps)
            run_episode(env, policy, seed, recorder=rec)
    finally:
        env.close()
    print(f"video written to {path} ({rec.frames} frames, {size[0]}x{size[1]}, {fps} fps)")
    return rec.frames


def main(argv: list[str] | None = None) -> int:
    return run_module("train.evaluate", argv)


if __name__ == "__main__":
    sys.exit(main())
