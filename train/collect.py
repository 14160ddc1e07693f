"""Collect MPC-expert rollouts of the footstep env into a Minari dataset.

Example::

    solostep collect --dataset-id solostep/flat-mpc-v0 --episodes 50 --num-workers 2
    solostep collect --dataset-id solostep/flat-mpc-v0 --episodes 20 --resume   # 20 more

Episodes are written one by one as they finish (the first creates the dataset, the
others are appended with ``update_dataset_from_buffer``), so Ctrl-C or a crash keeps
every finished episode. Episode seeds: the lowest seeds ``>= --seed`` not yet in the
dataset (``--resume`` continues a dataset with new seeds; without it an existing dataset
is an error). Each episode's seed is stored in its Minari metadata.

Recorded: observations, actions (the expert's, clipped; entries of feet the decision
ignores are 0), rewards, terminations, truncations, and ``infos`` indexed like the
observations (entry t describes the decision taken at observation t; the final entry,
after the last step, is NaN / 0 / False):

| key | shape | meaning |
|-----|-------|---------|
| ``mpc_footholds`` | (4, 2) | world xy first landings planned by the MPC (NaN: no landing in the horizon) |
| ``mpc_forces`` | (4, 3) | first-node world forces of the plan (N) |
| ``mpc_wall_time`` | () | seconds of the solve |
| ``mpc_osqp_iterations``, ``mpc_iterations`` | () | ADMM / SQP iterations |
| ``mpc_fallback``, ``mpc_converged`` | () | solve failed (heuristic used) / SQP converged |
| ``mpc_cost`` | () | cost of the returned plan |
| ``settable`` | (4,) | feet whose footholds the decision applies |
| ``nominal_footholds`` | (4, 2) | world xy nominal footholds (action 0) |
| ``t`` | () | simulated time of the decision (s) |
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from .suites import make_env, parse_env_kwargs

ENV_ID = "envs:Solo12Footstep-v0"
INFO_KEYS = {  # key -> (shape, dtype, fill of the final entry)
    "mpc_footholds": ((4, 2), np.float64, np.nan),
    "mpc_forces": ((4, 3), np.float64, np.nan),
    "mpc_wall_time": ((), np.float64, np.nan),
    "mpc_osqp_iterations": ((), np.int64, 0),
    "mpc_iterations": ((), np.int64, 0),
    "mpc_fallback": ((), np.bool_, False),
    "mpc_converged": ((), np.bool_, False),
    "mpc_cost": ((), np.float64, np.nan),
    "settable": ((4,), np.bool_, False),
    "nominal_footholds": ((4, 2), np.float64, np.nan),
    "t": ((), np.float64, np.nan),
}


def expert_episode(env, expert, seed: int) -> dict:
    """One MPC-expert episode as arrays (see the module docstring)."""
    obs, info = env.reset(seed=int(seed))
    O, A, R, TE, TR = [obs], [], [], [], []
    infos = {k: [] for k in INFO_KEYS}
    while True:
        action, _ = expert.predict(obs)
        rec = expert.last_record
        infos["mpc_footholds"].append(rec["footholds"])
        infos["mpc_forces"].append(rec["forces"])
        infos["mpc_wall_time"].append(rec["wall_time"])
        infos["mpc_osqp_iterations"].append(rec["osqp_iterations"])
        infos["mpc_iterations"].append(rec["iterations"])
        infos["mpc_fallback"].append(rec["fallback"])
        infos["mpc_converged"].append(rec["converged"])
        infos["mpc_cost"].append(rec["cost"])
        infos["settable"].append(rec["settable"])
        infos["nominal_footholds"].append(info["nominal_footholds"])
        infos["t"].append(info["t"])
        obs, r, term, trunc, info = env.step(action)
        O.append(obs), A.append(action), R.append(float(r)), TE.append(bool(term)), TR.append(bool(trunc))
        if term or trunc:
            break
    out = {k: np.concatenate([np.asarray(v, dtype=dt).reshape((-1,) + shape),
                              np.full((1,) + shape, fill, dtype=dt)])
           for k, v in infos.items() for shape, dt, fill in [INFO_KEYS[k]]}
    return {"seed": int(seed), "observations": np.asarray(O, dtype=np.float32),
            "actions": np.asarray(A, dtype=np.float32), "rewards": np.asarray(R, dtype=np.float64),
            "terminations": np.asarray(TE), "truncations": np.asarray(TR), "infos": out}


def to_buffer(ep: dict):
    from minari.data_collector import EpisodeBuffer

    return EpisodeBuffer(seed=ep["seed"], observations=ep["observations"], actions=ep["actions"],
                         rewards=list(ep["rewards"]), terminations=list(ep["terminations"]),
                         truncations=list(ep["truncations"]), infos=ep["infos"])


_WORKER: dict = {}


def _init(env_kwargs: dict) -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the parent handles Ctrl-C
    from agents import MPCExpert

    _WORKER["env"] = env = make_env(env_kwargs)
    _WORKER["expert"] = MPCExpert(env)


def _episode(seed: int) -> dict:
    return expert_episode(_WORKER["env"], _WORKER["expert"], seed)


def existing_seeds(dataset) -> set:
    seeds = set()
    for meta in dataset.storage.get_episode_metadata(range(dataset.storage.total_episodes)):
        if meta.get("seed") is not None:
            seeds.add(int(meta["seed"]))
    return seeds


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dataset-id", required=True, help="Minari dataset id, e.g. solostep/flat-mpc-v0")
    parser.add_argument("--episodes", type=int, default=10, help="episodes to collect (default 10)")
    parser.add_argument("--seed", type=int, default=0, help="lowest episode seed (default 0)")
    parser.add_argument("--env-kwargs", default=None, metavar="JSON", help="env kwargs (default: the env defaults)")
    parser.add_argument("--num-workers", type=int, default=1, help="worker processes (default 1)")
    parser.add_argument("--resume", action="store_true", help="add episodes to an existing dataset")
    parser.add_argument("--root", default=None, metavar="DIR",
                        help="datasets folder (default: MINARI_DATASETS_PATH or ~/.minari/datasets)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    if args.root:
        os.environ["MINARI_DATASETS_PATH"] = os.path.abspath(args.root)
    import minari
    from minari.storage.datasets_root_dir import get_dataset_path
    from tqdm import tqdm

    env_kwargs = parse_env_kwargs(args.env_kwargs)
    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    if args.num_workers < 1:
        raise ValueError(f"--num-workers must be >= 1, got {args.num_workers}")
    try:
        minari.dataset.minari_dataset.parse_dataset_id(args.dataset_id)
    except Exception as exc:
        raise ValueError(f"--dataset-id {args.dataset_id!r}: {exc}") from None
    env = make_env(env_kwargs)   # validates the kwargs (no simulator until reset)
    path = get_dataset_path(args.dataset_id)
    dataset = None
    if os.path.exists(path):
        if not args.resume:
            raise ValueError(f"dataset {args.dataset_id!r} exists at {path}: pass --resume to add episodes")
        dataset = minari.load_dataset(args.dataset_id)
        stored = dataset.spec.env_spec.kwargs if dataset.spec.env_spec is not None else {}
        want = env.spec.kwargs
        if _norm(stored) != _norm(want):
            raise ValueError(f"--resume: dataset {args.dataset_id!r} was collected with env kwargs "
                             f"{_norm(stored)}, not {_norm(want)}")
    used = existing_seeds(dataset) if dataset is not None else set()
    seeds, s = [], args.seed
    while len(seeds) < args.episodes:
        if s not in used:
            seeds.append(s)
        s += 1

    def write(ep: dict):
        nonlocal dataset
        import warnings

        buf = [to_buffer(ep)]
        if dataset is None:
            warnings.filterwarnings("ignore", module="minari")
            dataset = minari.create_dataset_from_buffers(
                args.dataset_id, buf, env=env, algorithm_name="MPCExpert (footstep-optimising MPC)",
                description="Solo-12 footstep env, MPC-expert rollouts (solostep collect)",
                ref_min_score=None, ref_max_score=None)
        else:
            dataset.update_dataset_from_buffer(buf)

    written, falls = 0, 0
    bar = tqdm(total=len(seeds), desc=f"collect {args.dataset_id}", unit="ep", disable=args.quiet, file=sys.stderr)
    t0 = time.perf_counter()
    try:
        if args.num_workers <= 1:
            _init(env_kwargs)
            import signal
            signal.signal(signal.SIGINT, signal.default_int_handler)
            results = (_episode(s) for s in seeds)
            pool = None
        else:
            import multiprocessing as mp
            ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
            pool = ctx.Pool(min(args.num_workers, len(seeds)), initializer=_init, initargs=(env_kwargs,))
            results = pool.imap_unordered(_episode, seeds)
        try:
            for ep in results:
                write(ep)
                written += 1
                falls += int(ep["terminations"][-1])
                bar.update(1)
                print(f"episode {written} written (seed {ep['seed']}, {len(ep['actions'])} decisions"
                      f"{', fell' if ep['terminations'][-1] else ''})", flush=True)
        finally:
            if pool is not None:
                pool.terminate()
                pool.join()
    except KeyboardInterrupt:
        bar.close()
        total = dataset.total_episodes if dataset is not None else 0
        print(f"interrupted: kept {written} new episode(s); dataset {args.dataset_id} has {total}", flush=True)
        return 130
    bar.close()
    print(f"dataset {args.dataset_id}: {dataset.total_episodes} episodes, {dataset.total_steps} steps "
          f"({written} new, {falls} fell) in {time.perf_counter() - t0:.1f} s at {path}")
    return 0


def _norm(kwargs: dict) -> dict:
    import json
    return json.loads(json.dumps({k: v for k, v in (kwargs or {}).items() if k != "render_mode"},
                                 default=lambda o: list(o) if isinstance(o, tuple) else str(o)))


def main(argv: list[str] | None = None) -> int:
    from .cli import run_module
    return run_module("train.collect", argv)


if __name__ == "__main__":
    sys.exit(main())
