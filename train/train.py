"""Train policies: ``solostep train bc`` (behaviour cloning on a Minari dataset),
``solostep train dagger`` (DAgger with the MPC expert as oracle; ``--initial-labels``
continues a run, and ``train bc --initial-labels`` refits its aggregated labels),
``solostep train ppo`` and
``solostep train residual-ppo`` (Stable-Baselines3 PPO: see :mod:`train.ppo`).

Examples::

    solostep train bc --dataset-id solostep/flat-mpc-v0 --epochs 100 --out out/bc
    solostep train dagger --iterations 5 --episodes-per-iteration 10 --out out/dagger
    solostep train dagger --iterations 5 --episodes-per-iteration 10 --num-workers 2   # 2 worker processes
    solostep train dagger --iterations 5 --episodes-per-iteration 64 --backend ray   # labelling as Ray tasks

Writes ``DIR/model.pt`` (:meth:`agents.BCPolicy.save`: data only, it loads with
``torch.load(weights_only=True)``; evaluate it with ``solostep evaluate --checkpoint DIR/model.pt``), ``DIR/config.json`` (the
resolved hyper-parameters and arguments), ``DIR/history.json`` and TensorBoard logs in
``DIR/tb``. Hyper-parameters: :class:`agents.bc.BCConfig` (BC, and every DAgger
retraining) and :class:`agents.bc.DAggerConfig`, with their documented defaults.

DAgger's rollouts reset from the training stream (:mod:`train.seeds`): round ``r``, episode
``e`` has the reset seed ``training_seed(seed + r·episodes + e)``, never an evaluation seed.
They run through :func:`train.distributed.map_episodes`: in this process, in
``--num-workers`` worker processes, or as Ray tasks (``--backend ray``), with the same
labels (an episode is a function of its seed and the round's learner).
"""

from __future__ import annotations

import argparse
import inspect
import json
import logging
import os
import sys
import time
from dataclasses import asdict
from functools import partial
from pathlib import Path

import numpy as np

from envs.footstep.env import Solo12FootstepEnv
from envs.footstep.observation import SCAN_SPACING

from .checks import check_number, check_seeds
from .cli import run_module
from .distributed import add_backend_args, backend_from_args, map_episodes, session, worker_state
from .jsonio import json_default
from .ppo import add_arguments as add_ppo_arguments
from .ppo import run as run_ppo
from .provenance import provenance
from .suites import make_env, make_expert_env, parse_env_kwargs, suite_kwargs

logger = logging.getLogger(__name__)

ALGORITHMS = ("bc", "dagger", "ppo", "residual-ppo")


def load_expert_data(dataset_id: str, root: str | None = None):
    """``(obs (M, 67), actions (M, 8), settable (M, 4), episodes, env_kwargs)`` of every step of a
    Minari dataset (``env_kwargs``: those it was recorded with, ``{}`` if it has no env spec)."""
    if root:
        os.environ["MINARI_DATASETS_PATH"] = os.path.abspath(root)
    import minari
    from minari.storage.datasets_root_dir import get_dataset_path

    path = get_dataset_path(dataset_id)
    if not os.path.exists(path):
        raise FileNotFoundError(f"dataset {dataset_id!r} not found at {path} (collect it with solostep collect)")
    try:
        ds = minari.load_dataset(dataset_id)
    except Exception as exc:
        raise ValueError(f"cannot load dataset {dataset_id!r}: {exc}") from None
    O, A, K = [], [], []
    for ep in ds.iterate_episodes():
        n = len(ep.actions)
        O.append(np.asarray(ep.observations[:n], dtype=np.float32))
        A.append(np.asarray(ep.actions, dtype=np.float32))
        infos = ep.infos or {}
        K.append(np.asarray(infos["settable"][:n], dtype=bool) if "settable" in infos else np.ones((n, 4), bool))
    if not O:
        raise ValueError(f"dataset {dataset_id!r} has no episodes")
    env_kwargs = dict(ds.spec.env_spec.kwargs or {}) if ds.spec.env_spec is not None else {}
    return np.concatenate(O), np.concatenate(A), np.concatenate(K), ds.total_episodes, env_kwargs


def check_same_task(source: str, data_kwargs: dict, env_kwargs: dict) -> None:
    """Raise ``ValueError`` when the env kwargs that data (``source``: a dataset id or a
    labels file) was recorded with give actions or observations of another meaning than
    the training env's (terrain or action scale differ)."""
    params = inspect.signature(Solo12FootstepEnv.__init__).parameters
    for key in ("terrain", "action_scale"):
        default = params[key].default
        ours, theirs = env_kwargs.get(key, default), data_kwargs.get(key, default)
        if ours != theirs:
            raise ValueError(f"{source} was recorded with {key}={theirs!r}, the training env has "
                             f"{key}={ours!r} (pick the --suite / --env-kwargs it was collected with)")


def labels_env_kwargs(path) -> dict:
    """The env kwargs of the run that wrote a labels file (its ``config.json`` beside it,
    as ``train dagger`` writes them), ``{}`` (the env defaults) without one."""
    run_config = Path(path).with_name("config.json")
    if not run_config.is_file():
        return {}
    try:
        return dict(json.loads(run_config.read_text()).get("env_kwargs") or {})
    except (ValueError, AttributeError, TypeError) as exc:
        raise ValueError(f"cannot read {run_config} (the run of {path}): {exc}") from None


def load_training_labels(args, env_kwargs: dict | None = None):
    """The expert labels of ``--dataset-id`` and ``--initial-labels``, concatenated in that
    order: ``((obs, actions, masks) or None, dataset episodes, env_kwargs)``. Each source is
    checked (:func:`check_same_task`) against ``env_kwargs`` (dagger: the training env) or,
    without it, against the first source; the kwargs returned are the last source's."""
    from agents.bc import load_labels   # agents loads torch

    sources, n_eps = [], 0          # (name, (obs, actions, masks), env kwargs recorded with it)
    if args.dataset_id:
        obs, act, mask, n_eps, kwargs = load_expert_data(args.dataset_id, args.root)
        sources.append((args.dataset_id, (obs, act, mask), kwargs))
    if args.initial_labels:
        sources.append((args.initial_labels, load_labels(args.initial_labels), labels_env_kwargs(args.initial_labels)))
    if not sources:
        return None, 0, {}
    reference = env_kwargs if env_kwargs is not None else sources[0][2]
    for name, _, kwargs in sources:
        check_same_task(name, kwargs, reference)
    labels = tuple(np.concatenate(parts) for parts in zip(*(data for _, data, _ in sources)))
    return labels, n_eps, sources[-1][2]


def dagger_label_episode(env_kwargs: dict, learner, beta: float, mix_seed: int, seed: int):
    """:func:`agents.bc.label_episode` of reset seed ``seed`` in this process, what every
    backend runs: the env and the MPC expert are built at the first episode of these kwargs
    in a process and kept for the next ones."""
    from agents.bc import label_episode   # agents loads torch (in a worker: the learner needs it anyway)

    rollout = worker_state(("expert", env_kwargs), partial(make_expert_env, env_kwargs))
    return label_episode(rollout.env, rollout.expert, learner, beta, seed, mix_seed)


def labelling_rollout(env_kwargs: dict, mix_seed: int, backend: str = "local", num_workers: int | None = None,
                      progress: bool = True):
    """The ``rollout`` of :func:`agents.bc.dagger`: a round's episodes through
    :func:`train.distributed.map_episodes` (:func:`dagger_label_episode`), stacked in seed
    order whichever worker finished first.

    :param backend: ``"local"`` (``num_workers`` processes, ``None``: this one) or ``"ray"``.
    """
    from agents.bc import stack_labels   # agents loads torch

    def rollout(learner, beta: float, seeds: list, desc: str):
        episodes: list = [None] * len(seeds)
        fn = partial(dagger_label_episode, env_kwargs, learner, beta, mix_seed)
        for i, ep in map_episodes(fn, seeds, backend=backend, num_workers=num_workers, desc=desc, progress=progress):
            episodes[i] = ep
        return stack_labels(episodes)

    return rollout


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("algorithm", metavar="{" + ",".join(ALGORITHMS) + "}",
                        help="bc, dagger, ppo (SB3 PPO from scratch) or residual-ppo (PPO on a residual "
                             "over the MPC expert / heuristic; see train/ppo.py)")
    parser.add_argument("--dataset-id", default=None,
                        help="Minari dataset of expert rollouts (bc: required; dagger: optional initial data)")
    parser.add_argument("--root", default=None, metavar="DIR", help="datasets folder (default: Minari's)")
    parser.add_argument("--epochs", type=int, default=None, help="BC epochs (default: BCConfig.epochs = 100)")
    # agents.bc.HEADS, written out: importing it loads torch while the arguments are parsed
    # (tests/test_cli_learning.py checks that the two agree)
    parser.add_argument("--head", default=None, choices=("auto", "mlp", "heatmap"),
                        help="bc/dagger network: mlp, heatmap (foothold heatmap over the height scan) or auto "
                             "(default BCConfig: heatmap on a terrain, mlp on flat ground)")
    parser.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    parser.add_argument("--out", default=None, metavar="DIR", help="output folder (default out/<algorithm>)")
    parser.add_argument("--iterations", type=int, default=None, help="dagger rounds (default DAggerConfig: 4)")
    parser.add_argument("--episodes-per-iteration", type=int, default=None,
                        help="dagger episodes per round (default DAggerConfig: 5)")
    parser.add_argument("--skip-off-grid", action="store_true",
                        help="bc/dagger heatmap head: leave labels beyond the scan grid out of the loss "
                             "(BCConfig.skip_off_grid)")
    parser.add_argument("--ensemble", type=int, default=None, metavar="K",
                        help="bc/dagger: fit K networks on the same labels (seeds seed..seed+K-1) and act on "
                             "their mean (the heatmap's mean cell logits and corrections; "
                             "BCConfig.ensemble, default 1)")
    parser.add_argument("--edge-margin", type=float, default=None, metavar="M",
                        help="bc/dagger heatmap head, decode only: keep each landing M metres inside the "
                             "outermost walkable scan points of its stone (BCConfig.edge_margin, default 0: off)")
    parser.add_argument("--walkable-cells", action="store_true",
                        help="bc/dagger heatmap head, decode only: choose among the walkable scan cells when a "
                             "foot's scan shows one (BCConfig.walkable_cells)")
    parser.add_argument("--beta0", type=float, default=None,
                        help="dagger: expert-execution probability of round 0 (default DAggerConfig: 1.0)")
    parser.add_argument("--beta-decay", type=float, default=None,
                        help="dagger: expert-execution probability decay per round (default DAggerConfig: 0.5)")
    parser.add_argument("--initial-labels", default=None, metavar="NPZ",
                        help="labels of an earlier dagger run (its DIR/labels.npz; its config.json beside it gives "
                             "the env): dagger aggregates them before round 0, after the --dataset-id data, to "
                             "continue a run with more rounds (give it another --seed, so that its episodes are "
                             "new ones); bc fits them (with or instead of --dataset-id)")
    parser.add_argument("--suite", default=None, metavar="SUITE",
                        help="dagger/ppo/residual-ppo: scenario suite of train/suites.py to train on, e.g. "
                             "stones (default flat: the env defaults; ppo/residual-ppo with --resume and "
                             "neither --suite nor --env-kwargs: the resumed run's suite and env kwargs)")
    parser.add_argument("--env-kwargs", default=None, metavar="JSON",
                        help="dagger/ppo/residual-ppo: env kwargs overriding the suite's")
    parser.add_argument("--quiet", action="store_true", help="no progress bars, no notes (warnings only)")
    # dagger: the labelling episodes in worker processes or as Ray tasks; ppo: the envs as Ray actors
    add_backend_args(parser, num_workers=True)
    add_ppo_arguments(parser)


def run(args: argparse.Namespace) -> int:
    if args.algorithm not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {args.algorithm!r}; known: {', '.join(ALGORITHMS)}")
    if getattr(args, "num_workers", None) is not None and args.algorithm != "dagger":
        raise ValueError(f"--num-workers: train {args.algorithm} runs no episode workers (train dagger does; "
                         f"ppo's envs are --num-envs)")
    if args.algorithm in ("ppo", "residual-ppo"):
        return run_ppo(args)
    # bc: the fits' torch seed; dagger: also the first index of its training-stream episodes
    check_seeds("--seed", args.seed)
    backend, address = backend_from_args(args)
    if args.algorithm == "bc" and backend != "local":
        raise ValueError("--backend ray: train bc runs no episodes (it serves dagger, ppo and residual-ppo)")
    import torch
    from torch.utils.tensorboard import SummaryWriter

    from agents.bc import MAX_ENSEMBLE, BCConfig, BCPolicy, DAggerConfig, dagger

    torch.set_num_threads(1)
    if args.epochs is not None:
        check_number("--epochs", args.epochs, 0)
    if args.ensemble is not None:
        check_number("--ensemble", args.ensemble, 1, MAX_ENSEMBLE)
    if args.edge_margin is not None:
        check_number("--edge-margin", args.edge_margin, 0.0, SCAN_SPACING)
    bc_kw = {k: v for k, v in (("epochs", args.epochs), ("head", args.head), ("ensemble", args.ensemble),
                               ("edge_margin", args.edge_margin)) if v is not None}
    bc_kw["skip_off_grid"] = args.skip_off_grid
    bc_kw["walkable_cells"] = args.walkable_cells
    out = Path(args.out or f"out/{args.algorithm}")
    t0 = time.perf_counter()
    if args.algorithm == "bc":
        if not args.dataset_id and not args.initial_labels:
            raise ValueError("train bc needs --dataset-id or --initial-labels")
        (obs, act, mask), n_eps, data_kwargs = load_training_labels(args)
        bc_cfg = BCConfig(seed=args.seed, action_scale=data_kwargs.get("action_scale", BCConfig.action_scale), **bc_kw)
        out.mkdir(parents=True, exist_ok=True)
        writer = SummaryWriter(str(out / "tb"))
        policy = BCPolicy(obs.shape[1], act.shape[1], bc_cfg)
        losses = policy.fit(obs, act, mask, writer=writer, progress=not args.quiet, tag="bc")
        history = {"losses": losses, "labels": int(len(obs)), "episodes": int(n_eps)}
        config = {"algorithm": "bc", "dataset_id": args.dataset_id, "initial_labels": args.initial_labels,
                  "env_kwargs": data_kwargs, "bc": asdict(bc_cfg)}
    else:
        env_kwargs = suite_kwargs(args.suite or "flat", parse_env_kwargs(args.env_kwargs))
        kw = {k: v for k, v in (("iterations", args.iterations),
                                ("episodes_per_iteration", args.episodes_per_iteration),
                                ("beta0", args.beta0), ("beta_decay", args.beta_decay)) if v is not None}
        initial, _, _ = load_training_labels(args, env_kwargs)
        env = make_env(env_kwargs)
        bc_cfg = BCConfig(seed=args.seed, action_scale=env.unwrapped.action_scale, **bc_kw)
        dcfg = DAggerConfig(seed=args.seed, bc=bc_cfg, **kw)
        out.mkdir(parents=True, exist_ok=True)
        writer = SummaryWriter(str(out / "tb"))
        rollout = labelling_rollout(env_kwargs, dcfg.seed, backend, args.num_workers, progress=not args.quiet)
        try:
            with session(backend, address):
                policy, rounds = dagger(env, config=dcfg, initial=initial, writer=writer, progress=not args.quiet,
                                        log=logger.info, labels_path=out / "labels.npz", rollout=rollout)
        finally:
            env.close()
        history = {"rounds": rounds, "labels": rounds[-1]["labels"]}
        config = {"algorithm": "dagger", "dataset_id": args.dataset_id, "initial_labels": args.initial_labels,
                  "suite": args.suite or "flat", "env_kwargs": env_kwargs,
                  "dagger": asdict(dcfg), "backend": backend}
    writer.close()
    policy.save(out / "model.pt")
    config["wall_s"] = time.perf_counter() - t0
    config["provenance"] = provenance()
    (out / "config.json").write_text(json.dumps(config, indent=2, default=json_default))
    (out / "history.json").write_text(json.dumps(history, indent=2))
    print(f"{args.algorithm}: {history['labels']} expert labels, model written to {out / 'model.pt'} "
          f"({config['wall_s']:.1f} s)")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_module("train.train", argv)


if __name__ == "__main__":
    sys.exit(main())
