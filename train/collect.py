"""Collect MPC-expert rollouts of the footstep env into a Minari dataset.

Example::

    solostep collect --dataset-id solostep/flat-mpc-v0 --episodes 50 --num-workers 2
    solostep collect --dataset-id solostep/flat-mpc-v0 --episodes 20 --resume   # 20 more
    solostep collect --dataset-id solostep/flat-mpc-v0 --episodes 500 --backend ray   # Ray tasks

Episodes are written one by one as they finish (the first creates the dataset, the
others are appended with ``update_dataset_from_buffer``), so Ctrl-C, SIGTERM (both: a
message, exit code 130) or a crash keeps every finished episode. A Ctrl-C or SIGTERM
during a write waits for its end; a kill inside a write (SIGKILL, power cut) can leave a
half-written episode, which ``--resume`` drops first (its seed is collected again), also
setting the counts from the episodes on disk.

Episode seeds come from the training stream (:mod:`train.seeds`), which no evaluation meets:
``--seed S`` resets episode ``k`` with ``training_seed(S + k) = 2**32 + S + k``, and the
dataset records that reset seed (each episode's ``seed``). ``--resume`` continues a dataset
with new episodes in the same space: the lowest ``training_seed(S + k)``, ``k >= 0``, not yet
in the dataset (without ``--resume`` an existing dataset is an error). Each episode is a
function of its seed alone, whichever worker ran it.

``--num-workers N`` runs the episodes in N worker processes
(:func:`train.distributed.map_local`; a worker that dies ends the collection with exit code
1, the finished episodes kept). ``--backend ray`` runs them as Ray tasks
(:mod:`train.distributed`), the same episode function per seed, written as they finish with
the same interruption and ``--resume`` behaviour; a task whose Ray worker or node dies is run
again.

The dataset explains itself: Minari's ``algorithm_name``, ``description``, ``author``,
``code_permalink`` (git commit of this checkout, or ``solostep==<version>``) and
``requirements`` (``name==version`` of the packages the env and the expert need) in
``dataset.storage.metadata``, and under its ``"solostep"`` key the suite, env kwargs,
expert parameters and one entry per collection run (date, code, requirements, host). Each
episode's metadata (``dataset.storage.get_episode_metadata``) holds its ``seed`` and
``scenario`` (``info["scenario"]`` at reset: command, command changes, friction, added
mass, pushes, joint noise).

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
import contextlib
import getpass
import json
import logging
import os
import re
import sys
import time
import warnings
from dataclasses import asdict
from datetime import datetime, timezone
from functools import partial

import h5py
import numpy as np

from .checks import check_episodes, check_folder, check_seeds
from .cli import run_module
from .distributed import WorkerDied, add_backend_args, backend_from_args, map_episodes, session, worker_state
from .interrupts import last_stop_signal, signals_held, stop_signals_interrupt
from .jsonio import to_jsonable
from .provenance import code_permalink, git, host, package_version, requirements
from .seeds import training_seed
from .suites import SUITES, make_env, make_expert_env, parse_env_kwargs, suite_kwargs

logger = logging.getLogger(__name__)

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
    scenario = dict(info.get("scenario") or {})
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
    return {"seed": int(seed), "scenario": scenario, "observations": np.asarray(O, dtype=np.float32),
            "actions": np.asarray(A, dtype=np.float32), "rewards": np.asarray(R, dtype=np.float64),
            "terminations": np.asarray(TE), "truncations": np.asarray(TR), "infos": out}


def to_buffer(ep: dict):
    from minari.data_collector import EpisodeBuffer

    return EpisodeBuffer(seed=ep["seed"], observations=ep["observations"], actions=ep["actions"],
                         rewards=list(ep["rewards"]), terminations=list(ep["terminations"]),
                         truncations=list(ep["truncations"]), infos=ep["infos"])


def collect_episode(env_kwargs: dict, seed: int) -> dict:
    """Episode of reset seed ``seed`` in this process, what every backend runs: the env and
    the expert are built at the first episode of these kwargs in a process and kept for the
    next ones."""
    rollout = worker_state(("expert", env_kwargs), partial(make_expert_env, env_kwargs))
    return expert_episode(rollout.env, rollout.expert, seed)


def collection_seeds(first: int, episodes: int, used: set) -> list[int]:
    """The reset seeds of a collection: ``training_seed(first + k)`` for ``k = 0, 1, …``, the
    ``episodes`` lowest not in ``used`` (the dataset's reset seeds)."""
    seeds, index = [], int(first)
    while len(seeds) < episodes:
        seed = training_seed(index)
        if seed not in used:
            seeds.append(seed)
        index += 1
    return seeds


def existing_seeds(dataset) -> set:
    """The reset seeds of a dataset's episodes."""
    seeds = set()
    for meta in dataset.storage.get_episode_metadata(range(dataset.storage.total_episodes)):
        if meta.get("seed") is not None:
            seeds.add(int(meta["seed"]))
    return seeds


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dataset-id", required=True, help="Minari dataset id, e.g. solostep/flat-mpc-v0")
    parser.add_argument("--episodes", type=int, default=10, help="episodes to collect (default 10)")
    parser.add_argument("--seed", type=int, default=0,
                        help="first episode index S (default 0): episode k resets with the training seed "
                             "2**32 + S + k (train.seeds)")
    parser.add_argument("--suite", default="flat", metavar="SUITE",
                        help=f"scenario suite of train/suites.py: {', '.join(SUITES)} (default flat)")
    parser.add_argument("--env-kwargs", default=None, metavar="JSON", help="env kwargs overriding the suite's")
    add_backend_args(parser, num_workers=True)
    parser.add_argument("--resume", action="store_true",
                        help="add episodes to an existing dataset (an episode cut by a kill is dropped first)")
    parser.add_argument("--root", default=None, metavar="DIR",
                        help="datasets folder (default: MINARI_DATASETS_PATH or ~/.minari/datasets)")
    parser.add_argument("--author", default=None,
                        help="dataset author (default: git config user.name, else the login name)")
    parser.add_argument("--author-email", default=None, help="author email (default: git config user.email)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


# ------------------------------------------------------------------------------ provenance
ALGORITHM_NAME = "MPCExpert (footstep-optimising MPC)"


def expert_parameters(expert) -> dict:
    iterations = expert.max_iterations
    return to_jsonable({
        "class": f"{type(expert).__module__}.{type(expert).__name__}",
        "max_iterations": iterations,
        "sqp_iterations_per_decision": iterations if iterations is not None
        else "3 (decision='step', cold, then one RTI per refinement) or 1 (decision='cycle', RTI)",
        "mpc_params": asdict(expert.params),
        "refinements": expert.refinements if expert.refinements is not None
        else "the cycles from lift-off to the lock (decision='step')",
        "mpc_params_per_episode": "dt = the controller's mpc_dt, mass = the robot model's total mass",
    }, fallback=str)


def dataset_metadata(args, env, expert) -> tuple[dict, dict]:
    """Minari's standard metadata fields and this package's own ``solostep`` entry."""
    version = package_version()
    kwargs = _norm(env.spec.kwargs)
    author = args.author or git("config", "user.name") or getpass.getuser()
    email = args.author_email or git("config", "user.email")
    standard = {
        "algorithm_name": ALGORITHM_NAME,
        "author": {author},
        "code_permalink": code_permalink(),
        "requirements": requirements(),
        "description": (
            f"Solo-12 footstep env ({ENV_ID}): rollouts of the MPC expert ({type(expert).__name__}: the "
            f"footstep-optimising MPC picks each decision's footholds; its parameters are in metadata "
            f"'solostep'.expert), suite {args.suite!r}, env kwargs {json.dumps(kwargs, sort_keys=True)}. "
            f"Each episode's metadata holds its seed and its scenario (command, command changes, friction, "
            f"added mass, pushes, joint noise). Collected by solostep collect, solostep {version}."),
    }
    if email:
        standard["author_email"] = {email}
    own = {"version": version, "env_id": ENV_ID, "suite": args.suite, "env_kwargs": kwargs,
           "expert": expert_parameters(expert), "collections": []}
    return standard, own


def collection_entry(args, seeds) -> dict:
    return {"started": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "solostep": package_version(), "code_permalink": code_permalink(),
            "requirements": requirements(), "first_seed": int(args.seed),
            "first_reset_seed": training_seed(args.seed), "episodes_asked": len(seeds),
            "backend": getattr(args, "backend", "local") or "local", "host": dict(host())}


def scenario_metadata(scenario: dict) -> dict:
    """An episode's scenario as HDF5 attributes (``scenario/<key>``; Minari's
    ``get_episode_metadata`` gives them back as ``meta["scenario"][key]``): numbers as
    float64 arrays, the terrain kind as a string."""
    width = {"pushes": 3, "command_changes": 4}
    out = {}
    for key, value in scenario.items():
        if isinstance(value, str):
            out[f"scenario/{key}"] = value
            continue
        arr = np.asarray(value, dtype=np.float64)
        if key in width and arr.size == 0:
            arr = arr.reshape(0, width[key])
        out[f"scenario/{key}"] = arr
    return out


# ------------------------------------------------------------------------------ repair
EPISODE_KEYS = ("observations", "actions", "rewards", "terminations", "truncations", "infos")


def _episode_complete(group) -> bool:
    """Every array of :func:`expert_episode` written, with consistent lengths."""
    if not all(k in group for k in EPISODE_KEYS) or "total_steps" not in group.attrs:
        return False
    n = int(group.attrs["total_steps"])
    infos = group["infos"]
    if not isinstance(infos, h5py.Group) or set(infos.keys()) != set(INFO_KEYS):
        return False
    lengths = [len(group[k]) for k in EPISODE_KEYS[1:5]]
    return (lengths == [n] * 4 and len(group["observations"]) == n + 1
            and all(len(infos[k]) == n + 1 for k in INFO_KEYS))


def repair_dataset(dataset_id: str, path: str) -> list[str]:
    """Make a dataset cut inside an episode write whole again, in place.

    A kill (SIGKILL, a crash, a power cut) inside an episode write leaves an
    ``episode_<n>`` group without all its arrays, and the counts of ``metadata.json``
    may lag the HDF5 file. Incomplete groups are dropped (their seeds are then collected
    again), the rest renumbered ``0..n-1`` and the counts set from the groups. Returns
    one note per change; a dataset that cannot be read at all → ``ValueError``.
    """
    data = os.path.join(path, "data")
    meta_path, h5_path = os.path.join(data, "metadata.json"), os.path.join(data, "main_data.hdf5")
    delete = f"delete {path} and collect again"
    for f in (meta_path, h5_path):
        if not os.path.isfile(f):
            raise ValueError(f"--resume: dataset {dataset_id!r} has no {os.path.basename(f)} "
                             f"(its creation was interrupted): {delete}")
    try:
        with open(meta_path) as fh:
            meta = json.load(fh)
        total_episodes, total_steps = int(meta["total_episodes"]), int(meta["total_steps"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"--resume: dataset {dataset_id!r}: metadata.json unreadable ({exc}): {delete}") from None
    notes = []
    try:
        with h5py.File(h5_path, "a", track_order=True) as fh:
            names = sorted((n for n in fh.keys() if re.fullmatch(r"episode_\d+", n)), key=lambda n: int(n[8:]))
            bad = [n for n in names if not _episode_complete(fh[n])]
            for n in bad:
                del fh[n]
            keep = [n for n in names if n not in bad]
            for i, n in enumerate(keep):
                if n != f"episode_{i}":
                    fh.move(n, f"episode_{i}")
                    fh[f"episode_{i}"].attrs["id"] = i
            steps = sum(int(fh[f"episode_{i}"].attrs["total_steps"]) for i in range(len(keep)))
    except OSError as exc:
        raise ValueError(f"--resume: dataset {dataset_id!r}: main_data.hdf5 unreadable ({exc}): {delete}") from None
    if bad:
        notes.append(f"dropped {len(bad)} incomplete episode group(s) ({', '.join(bad)}), cut by an interruption")
    if (len(keep), steps) != (total_episodes, total_steps):
        notes.append(f"counts set to {len(keep)} episodes, {steps} steps "
                     f"(metadata said {total_episodes}, {total_steps})")
        meta.update(total_episodes=len(keep), total_steps=steps)
        tmp = meta_path + ".tmp"
        with open(tmp, "w") as fh:
            json.dump(meta, fh)
        os.replace(tmp, meta_path)
    return notes


# ------------------------------------------------------------------------------ run
def run(args: argparse.Namespace) -> int:
    with stop_signals_interrupt():
        return _collect(args)


def _collect(args: argparse.Namespace) -> int:
    check_seeds("--seed", args.seed, check_episodes(args.episodes))
    if args.root:
        check_folder("--root", args.root)
        os.environ["MINARI_DATASETS_PATH"] = os.path.abspath(args.root)
    import minari
    from minari.storage.datasets_root_dir import get_dataset_path

    from agents import MPCExpert   # agents loads torch (its BC student)

    env_kwargs = suite_kwargs(args.suite, parse_env_kwargs(args.env_kwargs))
    backend, address = backend_from_args(args)   # also checks --num-workers
    try:
        minari.dataset.minari_dataset.parse_dataset_id(args.dataset_id)
    except Exception as exc:
        raise ValueError(f"--dataset-id {args.dataset_id!r}: {exc}") from None
    env = make_env(env_kwargs)   # validates the kwargs (no simulator until reset)
    standard, own = dataset_metadata(args, env, MPCExpert(env))
    path = get_dataset_path(args.dataset_id)
    if os.path.exists(path) and not args.resume:
        raise ValueError(f"dataset {args.dataset_id!r} exists at {path}: pass --resume to add episodes")
    # connected before the dataset is touched: an unreachable cluster leaves it as it was
    with session(backend, address):
        return _collect_into(args, env_kwargs, env, standard, own, path, backend)


def _collect_into(args: argparse.Namespace, env_kwargs: dict, env, standard: dict, own: dict, path: str,
                  backend: str) -> int:
    import minari
    from tqdm import tqdm

    dataset = None
    if os.path.exists(path):   # with --resume (checked by _collect)
        with signals_held():
            for note in repair_dataset(args.dataset_id, path):
                logger.warning(f"dataset {args.dataset_id}: {note}")
        dataset = minari.load_dataset(args.dataset_id)
        stored = dataset.spec.env_spec.kwargs if dataset.spec.env_spec is not None else {}
        want = env.spec.kwargs
        if _norm(stored) != _norm(want):
            raise ValueError(f"--resume: dataset {args.dataset_id!r} was collected with env kwargs "
                             f"{_norm(stored)}, not {_norm(want)}")
    seeds = collection_seeds(args.seed, args.episodes, existing_seeds(dataset) if dataset is not None else set())
    collection = collection_entry(args, seeds)
    if dataset is not None:
        with signals_held():
            _fill_metadata(dataset, standard, own, collection, env)

    def write(ep: dict):
        nonlocal dataset
        buf = [to_buffer(ep)]
        if dataset is None:
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", module="minari")
                dataset = minari.create_dataset_from_buffers(
                    args.dataset_id, buf, env=env, ref_min_score=None, ref_max_score=None,
                    algorithm_name=standard["algorithm_name"], author=standard["author"],
                    author_email=standard.get("author_email"), code_permalink=standard["code_permalink"],
                    description=standard["description"], requirements=standard["requirements"])
            dataset.storage.update_metadata({"solostep": {**own, "collections": [collection]}})
        else:
            dataset.update_dataset_from_buffer(buf)
        n = dataset.storage.total_episodes
        dataset.storage.update_episode_metadata([scenario_metadata(ep["scenario"])], [n - 1])

    written, falls = 0, 0
    bar = tqdm(total=len(seeds), desc=f"collect {args.dataset_id}", unit="ep", disable=args.quiet, file=sys.stderr)
    t0 = time.perf_counter()
    try:
        with contextlib.ExitStack() as stack:
            results = map_episodes(partial(collect_episode, env_kwargs), seeds, backend=backend,
                                   num_workers=args.num_workers, progress=False)
            stack.callback(results.close)   # ends the workers (or cancels the tasks) left
            for _, ep in results:
                with signals_held():   # an episode is written whole, and counted, or not at all
                    write(ep)
                    written += 1
                    falls += int(ep["terminations"][-1])
                    bar.update(1)
                    logger.info(f"episode {written} written (seed {ep['seed']}, {len(ep['actions'])} decisions"
                                f"{', fell' if ep['terminations'][-1] else ''})")
    except (KeyboardInterrupt, WorkerDied) as exc:
        bar.close()
        total = dataset.total_episodes if dataset is not None else 0
        kept = (f"kept {written} new episode(s); dataset {args.dataset_id} has {total}"
                + (" (continue with --resume)" if total else ""))
        if isinstance(exc, WorkerDied):
            print(f"error: {exc}: {kept}", file=sys.stderr, flush=True)
            return 1
        why = " by SIGTERM" if "SIGTERM" in (exc.args[:1] + (last_stop_signal(),)) else ""
        print(f"interrupted{why}: {kept}", flush=True)
        return 130
    bar.close()
    print(f"dataset {args.dataset_id}: {dataset.total_episodes} episodes, {dataset.total_steps} steps "
          f"({written} new, {falls} fell) in {time.perf_counter() - t0:.1f} s at {path}")
    return 0


def _fill_metadata(dataset, standard: dict, own: dict, collection: dict, env) -> None:
    """On ``--resume``: fill the provenance a dataset lacks (one collected before it was
    recorded), log this collection, and give episodes without a scenario theirs (a function
    of the seed and env kwargs only: one ``reset``)."""
    meta = dataset.storage.metadata
    update = {k: v for k, v in standard.items() if meta.get(k) in (None, "", [], set())}
    mine = dict(meta.get("solostep") or {})
    for k, v in own.items():
        mine.setdefault(k, v)
    mine["collections"] = list(mine.get("collections") or []) + [collection]
    update["solostep"] = mine
    dataset.storage.update_metadata(update)
    n = dataset.storage.total_episodes
    missing = [(i, m.get("seed")) for i, m in enumerate(dataset.storage.get_episode_metadata(range(n)))
               if "scenario" not in m and m.get("seed") is not None]
    if missing:
        metas = [scenario_metadata(env.reset(seed=int(seed))[1]["scenario"]) for _, seed in missing]
        dataset.storage.update_episode_metadata(metas, [i for i, _ in missing])
        env.close()


def _norm(kwargs: dict) -> dict:
    """Env kwargs as plain JSON values (``render_mode`` left out), to record and compare."""
    return to_jsonable({k: v for k, v in (kwargs or {}).items() if k != "render_mode"}, fallback=str)


def main(argv: list[str] | None = None) -> int:
    return run_module("train.collect", argv)


if __name__ == "__main__":
    sys.exit(main())
