"""Env throughput of several source trees, paired: one persistent worker per tree, alternating rounds.

``python -m benchmarks.compare_trees TREE [TREE ...] [--rounds 12] [--steps 25] [--seed 1000] [--suite flat] [--json PATH]``

Each ``TREE`` is a checkout of this repository (a ``git worktree`` of an older commit, say,
with its compiled module built: ``python setup.py build_ext --inplace`` there, if it has one).
One worker process per tree imports *that* tree's ``envs`` (``PYTHONPATH``) with this
interpreter and builds ``Solo12Footstep-v0`` (``decision="step"``, the env kwargs of ``--suite``
of this tree's :mod:`train.suites`, default ``flat``: the defaults; ``stones`` times the
terrain, its height scan and the foothold regions) once; each
round, every worker in turn (the order reversed on odd rounds) resets to the round's seed
(``--seed`` + round, the same for every tree) and steps ``--steps`` zero-action decisions.

Printed per tree: the median simulated seconds per wall second and per CPU second of its
process, and the median over rounds of its ratio to the first tree in the same round. The
workers run one at a time, so the machine's drift (±30 % within minutes on these VMs) hits
the trees of a round alike; the per-round ratio is what to compare. ``../shared/tools/
envspeed.py`` (env against bare stepping of the stock URDF, alternating in one process) is the
throughput issue's own measure; this one compares commits directly.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np

__all__ = ["compare", "run"]


def _worker(env_kwargs: dict) -> None:
    """One tree's loop: a line ``steps seed`` in, a line ``sim_s wall_s cpu_s`` out."""
    sys.path.pop(0)           # this file's folder: the tree's own packages come from PYTHONPATH
    import envs  # noqa: F401  (registers the env of the tree on PYTHONPATH: imported after the pop)

    env = gym.make("Solo12Footstep-v0", **{"decision": "step", **env_kwargs})
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    print("ready", flush=True)
    for line in sys.stdin:
        steps, seed = map(int, line.split())
        env.reset(seed=seed)
        tick0 = env.unwrapped._tick
        wall0, cpu0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            _, _, term, trunc, _ = env.step(action)
            if term or trunc:
                break
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        sim = (env.unwrapped._tick - tick0) * getattr(env.unwrapped, "_dt", 1e-3)
        print(f"{sim} {wall} {cpu}", flush=True)


def _start(tree: str, env_kwargs: dict) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=os.path.abspath(tree), OMP_NUM_THREADS="1")
    # this file as a script (older trees do not have it), their envs from PYTHONPATH
    proc = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--worker", json.dumps(env_kwargs)],
                            cwd=tree, env=env,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    while True:
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the worker of {tree} exited before it was ready (does its env build there?)")
        if line.strip() == "ready":
            return proc


def compare(trees: list[str], rounds: int = 12, steps: int = 25, seed: int = 1000,
            env_kwargs: dict | None = None) -> dict:
    """Alternating rounds over ``trees`` (distinct strings; the same folder may appear under
    two spellings); returns per tree the medians and the per-round ratios to ``trees[0]``
    (see the module docstring). ``env_kwargs``: the env's kwargs (default: its defaults)."""
    if len(set(trees)) != len(trees):
        raise ValueError(f"each tree once, got {trees}")
    procs = {tree: _start(tree, env_kwargs or {}) for tree in trees}
    rates = {tree: [] for tree in trees}
    sims = {tree: [] for tree in trees}
    try:
        for r in range(rounds):
            for tree in (trees if r % 2 == 0 else trees[::-1]):
                proc = procs[tree]
                proc.stdin.write(f"{steps} {seed + r}\n")
                proc.stdin.flush()
                sim, wall, cpu = map(float, proc.stdout.readline().split())
                rates[tree].append((sim / wall, sim / cpu))
                sims[tree].append(sim)
    finally:
        for proc in procs.values():
            proc.stdin.close()
            proc.wait()
    base = rates[trees[0]]
    out = {}
    for tree in trees:
        rows = rates[tree]
        out[tree] = {
            "sim_per_wall_s": statistics.median(w for w, _ in rows),
            "sim_per_cpu_s": statistics.median(c for _, c in rows),
            "ratio_wall": statistics.median(w / b for (w, _), (b, _) in zip(rows, base)),
            "ratio_cpu": statistics.median(c / b for (_, c), (_, b) in zip(rows, base)),
            "rounds": rows,
            "sim_s": sims[tree],
        }
    return out


def run(argv=None) -> dict:
    # imported here: the workers run this file as a script with another tree on the path
    from benchmarks.common import bench_parser, write_json
    from train.suites import suite_kwargs

    parser = bench_parser(__doc__)
    parser.add_argument("trees", nargs="+", help="checkouts to compare; the first is the baseline")
    parser.add_argument("--rounds", type=int, default=12, help="alternating rounds (default 12)")
    parser.add_argument("--steps", type=int, default=25, help="zero-action decisions per round (default 25)")
    parser.add_argument("--seed", type=int, default=1000, help="seed of round 0; round r uses seed + r (default 1000)")
    parser.add_argument("--suite", default="flat", help="env kwargs of this suite of train.suites (default flat)")
    args = parser.parse_args(argv)
    for name in ("rounds", "steps"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    if len(set(args.trees)) != len(args.trees):
        parser.error(f"each tree once, got {args.trees}")
    for tree in args.trees:
        if not os.path.isdir(os.path.join(tree, "envs")):
            parser.error(f"{tree} is not a checkout of this repository (no envs/ folder)")
    try:
        env_kwargs = suite_kwargs(args.suite)
    except ValueError as exc:
        parser.error(f"--suite: {exc}")
    res = compare(args.trees, args.rounds, args.steps, args.seed, env_kwargs)
    print(f"suite {args.suite}:")
    print(f"| tree | sim-s per wall-s | per CPU-s | vs {args.trees[0]} (wall, CPU; median of {args.rounds} rounds) |")
    print("|---|---|---|---|")
    for tree, row in res.items():
        print(f"| {tree} | {row['sim_per_wall_s']:.2f} | {row['sim_per_cpu_s']:.2f} | "
              f"{row['ratio_wall']:.3f}, {row['ratio_cpu']:.3f} |")
    return write_json(res, args.json)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--worker"]:
        _worker(json.loads(sys.argv[2]))
    else:
        run()
