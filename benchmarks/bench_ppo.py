"""PPO training throughput (env steps per second) with 1 and 2 env workers, in one run.

``python -m benchmarks.bench_ppo [--algorithm ppo|residual-ppo] [--steps N] [--repeats R]
[--json PATH]`` builds the same vectorised env as ``solostep train`` (:func:`train.ppo.make_vec_env`:
DummyVecEnv for 1 worker, SubprocVecEnv for 2; VecNormalize obs + reward), runs ``R``
(default 3) short ``PPO.learn`` calls of ``N`` (default 128) env steps each (n_steps = N /
workers: one rollout + one update of 1 epoch), and prints the median env steps/s per
worker count and the ratio 2 workers / 1 worker. Env construction and worker start-up are
excluded (timed from the first ``learn`` on an already built model); the rollout+update
wall time is included. Env: ``episode_seconds=1.0`` (frequent resets, as in training).
"""

from __future__ import annotations

import statistics
import time

from benchmarks.common import bench_parser, write_json


def measure(num_envs: int, algorithm: str = "ppo", steps: int = 128, repeats: int = 3,
            env_kwargs: dict | None = None) -> list[float]:
    """Env steps/s of ``repeats`` ``learn(steps)`` calls with ``num_envs`` workers."""
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    from train.ppo import PPOConfig, make_vec_env, new_model

    torch.set_num_threads(1)
    residual = algorithm == "residual-ppo"
    n_steps = max(steps // num_envs, 2)
    cfg = PPOConfig(n_steps=n_steps, batch_size=n_steps * num_envs, n_epochs=1)
    venv = VecNormalize(make_vec_env(num_envs, env_kwargs or {"episode_seconds": 1.0}, residual,
                                     cfg.residual_base, cfg.residual_scale, seed=0))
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


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__)
    parser.add_argument("--algorithm", default="ppo", choices=("ppo", "residual-ppo"))
    parser.add_argument("--steps", type=int, default=128, help="env steps per timed learn call (default 128)")
    parser.add_argument("--repeats", type=int, default=3, help="timed learn calls per worker count (default 3)")
    args = parser.parse_args(argv)
    doc = {"algorithm": args.algorithm, "steps": args.steps, "repeats": args.repeats, "workers": {}}
    for n in (1, 2):
        rates = measure(n, args.algorithm, args.steps, args.repeats)
        doc["workers"][str(n)] = {"median_steps_per_s": statistics.median(rates), "runs": rates}
        print(f"{args.algorithm} workers={n}: median {statistics.median(rates):.1f} env steps/s "
              f"(runs: {', '.join(f'{r:.1f}' for r in rates)})")
    ratio = doc["workers"]["2"]["median_steps_per_s"] / doc["workers"]["1"]["median_steps_per_s"]
    doc["ratio_2_over_1"] = ratio
    print(f"ratio 2 workers / 1 worker: {ratio:.2f}x")
    write_json(doc, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
