"""PPO training throughput (env steps per second): SubprocVecEnv and the Ray VecEnv at 1 and 2 env workers, and on a two-node Ray cluster.

``python -m benchmarks.bench_ppo [--algorithm ppo|residual-ppo] [--steps N] [--repeats R]
[--backends local,ray,cluster] [--episode-seconds S] [--json PATH]`` builds the same vectorised env as ``solostep
train`` (:func:`train.ppo.make_vec_env`; VecNormalize obs + reward), runs ``R`` (default 3)
short ``PPO.learn`` calls of ``N`` (default 128) env steps each (n_steps = N / workers: one
rollout + one update of 1 epoch), and prints the median env steps/s of each setting:

- ``local``: DummyVecEnv for 1 worker, SubprocVecEnv for 2 (``--backend local``);
- ``ray``: :class:`train.distributed.RayVecEnv` (``--backend ray``) on a Ray instance started
  in this process with 2 CPUs, 1 and 2 env actors;
- ``cluster``: the Ray VecEnv with 2 actors on a two-node Ray cluster on this machine
  (``ray.cluster_utils.Cluster``, one CPU per node, on the loopback address), one actor per node;

then the ratios 2 workers / 1 worker, Ray / local at the same worker count, cluster / one
Ray instance, and a budget: the env steps/s, and the hours that 10⁶ and 10⁷ env steps take,
with N workers, from the Ray per-worker rate and the 2-worker scaling efficiency (beyond 2
workers an extrapolation: this machine has 2 cores). Env construction and worker start-up are
excluded (timed from the first ``learn`` on an already built model); the rollout+update wall
time is included. Env: the env's defaults, as ``solostep train ppo`` trains (10 s episodes of
62 decisions); ``--episode-seconds 1`` weighs resets and the first decisions of an episode
(≈ 1.5× the cost of later ones, measured here) as short episodes would.
"""

from __future__ import annotations

import logging
import os
import statistics
import time

from benchmarks.common import bench_parser, write_json
from train.checks import check_number
from train.distributed import session
from train.ppo import PPOConfig, make_vec_env, new_model

SETTINGS = ("local", "ray", "cluster")
#: worker counts of the budget table
BUDGET_WORKERS = (1, 2, 8, 32, 64)
MB = 1024 ** 2


def measure(num_envs: int, algorithm: str = "ppo", steps: int = 128, repeats: int = 3,
            env_kwargs: dict | None = None, backend: str = "local") -> list[float]:
    """Env steps/s of ``repeats`` ``learn(steps)`` calls with ``num_envs`` workers
    (``backend="ray"``: Ray env actors, inside a connected Ray session) on the env made with
    ``env_kwargs`` (None: its defaults)."""
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(1)
    residual = algorithm == "residual-ppo"
    n_steps = max(steps // num_envs, 2)
    cfg = PPOConfig(n_steps=n_steps, batch_size=n_steps * num_envs, n_epochs=1)
    venv = VecNormalize(make_vec_env(num_envs, env_kwargs or {}, residual,
                                     cfg.residual_base, cfg.residual_scale, seed=0, backend=backend))
    rates = []
    try:
        model = new_model(cfg, venv, residual)
        model.learn(total_timesteps=n_steps * num_envs)  # warm-up: workers started, first resets done
        for _ in range(repeats):
            before = model.num_timesteps
            t0 = time.perf_counter()
            model.learn(total_timesteps=n_steps * num_envs, reset_num_timesteps=False)
            rates.append((model.num_timesteps - before) / (time.perf_counter() - t0))
    finally:
        venv.close()
    return rates


def _two_node_cluster():
    """A head and a worker node (one CPU, 80 MB of object store each) on this machine."""
    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "object_store_memory": 80 * MB,
                                                            "include_dashboard": False})
    cluster.add_node(num_cpus=1, object_store_memory=80 * MB)
    cluster.wait_for_nodes()
    return cluster


def _entry(rates: list[float]) -> dict:
    return {"median_steps_per_s": statistics.median(rates), "runs": rates}


def budget(per_worker: float, efficiency: float) -> list[dict]:
    """Env steps/s and hours for 10⁶ / 10⁷ steps with each of :data:`BUDGET_WORKERS` workers:
    ``N · per_worker · efficiency`` (efficiency 1 for one worker)."""
    rows = []
    for n in BUDGET_WORKERS:
        rate = n * per_worker * (1.0 if n == 1 else efficiency)
        rows.append({"workers": n, "steps_per_s": rate, "hours_1e6": 1e6 / rate / 3600,
                     "hours_1e7": 1e7 / rate / 3600, "extrapolated": n > 2})
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__)
    parser.add_argument("--algorithm", default="ppo", choices=("ppo", "residual-ppo"))
    parser.add_argument("--steps", type=int, default=128, help="env steps per timed learn call (default 128)")
    parser.add_argument("--repeats", type=int, default=3, help="timed learn calls per worker count (default 3)")
    parser.add_argument("--episode-seconds", type=float, default=None, metavar="S",
                        help="episode length of the env (default: the env's, 10 s, as training uses)")
    parser.add_argument("--backends", default=",".join(SETTINGS), metavar="LIST",
                        help=f"settings to measure, of {', '.join(SETTINGS)} (default all)")
    args = parser.parse_args(argv)
    try:
        env_kwargs = {} if args.episode_seconds is None else {
            "episode_seconds": check_number("--episode-seconds", args.episode_seconds, 0, lo_open=True)}
    except ValueError as exc:
        parser.error(str(exc))
    settings = [s for s in args.backends.split(",") if s]
    unknown = [s for s in settings if s not in SETTINGS]
    if unknown:
        parser.error(f"--backends: unknown {', '.join(unknown)}; known: {', '.join(SETTINGS)}")
    # the one-machine cluster stays on the loopback address (Ray's switch, read at import)
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    doc: dict = {"algorithm": args.algorithm, "steps": args.steps, "repeats": args.repeats, "env_kwargs": env_kwargs,
                 "cpu_count": os.cpu_count()}

    def report(name: str, n: int, rates: list[float]) -> dict:
        print(f"{args.algorithm} {name} workers={n}: median {statistics.median(rates):.1f} env steps/s "
              f"(runs: {', '.join(f'{r:.1f}' for r in rates)})", flush=True)
        return _entry(rates)

    if "local" in settings:  # the keys of the earlier output: workers, ratio_2_over_1
        doc["workers"] = {str(n): report("local", n, measure(n, args.algorithm, args.steps, args.repeats, env_kwargs))
                          for n in (1, 2)}
        doc["ratio_2_over_1"] = doc["workers"]["2"]["median_steps_per_s"] / doc["workers"]["1"]["median_steps_per_s"]
        print(f"local: ratio 2 workers / 1 worker: {doc['ratio_2_over_1']:.2f}x")
    if "ray" in settings:
        with session("ray", None, num_cpus=2):
            ray_workers = {str(n): report("ray", n, measure(n, args.algorithm, args.steps, args.repeats, env_kwargs,
                                                            backend="ray")) for n in (1, 2)}
        ratio = ray_workers["2"]["median_steps_per_s"] / ray_workers["1"]["median_steps_per_s"]
        doc["ray"] = {"workers": ray_workers, "ratio_2_over_1": ratio}
        print(f"ray: ratio 2 workers / 1 worker: {ratio:.2f}x")
    if "cluster" in settings:
        import ray

        cluster = _two_node_cluster()
        try:
            ray.init(address=cluster.address, log_to_driver=False, logging_level=logging.ERROR)
            doc["cluster"] = {"nodes": 2, "workers": {"2": report("cluster (2 nodes)", 2, measure(
                2, args.algorithm, args.steps, args.repeats, env_kwargs, backend="ray"))}}
        finally:
            ray.shutdown()
            cluster.shutdown()
    median = lambda d, n: d["workers"][str(n)]["median_steps_per_s"]  # noqa: E731
    ratios = {}
    if "local" in settings and "ray" in settings:
        for n in (1, 2):
            ratios[f"ray_over_local_{n}"] = median(doc["ray"], n) / median(doc, n)
    if "ray" in settings and "cluster" in settings:
        ratios["cluster_over_ray_2"] = median(doc["cluster"], 2) / median(doc["ray"], 2)
    for key, value in ratios.items():
        print(f"{key}: {value:.2f}x")
    doc["ratios"] = ratios
    if "ray" in settings:
        per_worker = median(doc["ray"], 1)
        efficiency = doc["ray"]["ratio_2_over_1"] / 2
        doc["budget"] = {"per_worker_steps_per_s": per_worker, "efficiency_2_workers": efficiency,
                         "rows": budget(per_worker, efficiency)}
        print(f"\nbudget (Ray, {per_worker:.1f} env steps/s per worker, 2-worker efficiency {efficiency:.2f}; "
              f"beyond 2 workers extrapolated: this machine has {os.cpu_count()} cores)")
        print("| workers | env steps/s | hours for 10^6 steps | hours for 10^7 steps |\n|---|---|---|---|")
        for row in doc["budget"]["rows"]:
            mark = " *" if row["extrapolated"] else ""
            print(f"| {row['workers']}{mark} | {row['steps_per_s']:.1f} | {row['hours_1e6']:.2f} | "
                  f"{row['hours_1e7']:.1f} |")
    write_json(doc, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
