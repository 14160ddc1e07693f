"""Fidelity guard: does a change (another source tree, or other env kwargs) keep the env's behaviour?

``python -m benchmarks.fidelity [--old TREE] [--new TREE] [--old-env-kwargs JSON] [--new-env-kwargs JSON]
[--suites flat pushes pushes-hard wide stones gaps] [--policies mpc zero] [--episodes 200] [--seed 200000]
[--num-workers 2] [--out out/fidelity] [--json PATH]``

Each side (``old``, ``new``; a tree defaults to this checkout) runs ``solostep evaluate`` of
every policy on every suite on the same seeds, in its own tree (``PYTHONPATH`` and working
folder there, this interpreter), with its own ``--env-kwargs`` on top of each suite's: two
commits, or one commit with an option switched (``--new-env-kwargs '{"controller_config":
{"dt": 0.002}}'``: the 2 ms physics step). The evaluations go to ``OUT/old`` and ``OUT/new``
and resume where an interrupted guard stopped (``--resume``).

Then, per suite and policy, paired on the seeds: the success of each side, the difference
with its discordant counts and exact McNemar p (:func:`train.stats.paired`), and the mean
per-seed return difference with its 95 % t interval (:func:`train.stats.paired_metric`). A
cell **passes** when the success rates differ by at most ``--success-tol`` (0.01) and the
return interval contains 0 (the guard of the throughput issue: a speed-up may not cost
behaviour). Exit status 0 when every cell passes, 1 otherwise (2: bad arguments).

The walking figures (six commands, push grid) are ``benchmarks.walking_suite``'s; run it in
each tree for the walk side of the guard.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from train.stats import paired, paired_metric
from train.suites import SUITES, parse_env_kwargs

__all__ = ["compare_results", "markdown", "run"]

SIDES = ("old", "new")


def _evaluate(tree: Path, env_kwargs: str | None, suites: list, policies: list, episodes: int, seed: int,
              num_workers: int, out: Path) -> None:
    """``solostep evaluate`` of ``tree`` (its own packages: ``PYTHONPATH`` and working folder)."""
    cmd = [sys.executable, "-m", "train.evaluate", "--policy", *policies, "--suite", *suites,
           "--episodes", str(episodes), "--seed", str(seed), "--num-workers", str(num_workers),
           "--out", str(out.resolve()), "--resume", "--quiet"]
    if env_kwargs:
        cmd += ["--env-kwargs", env_kwargs]
    env = dict(os.environ, PYTHONPATH=str(tree.resolve()), OMP_NUM_THREADS="1")
    proc = subprocess.run(cmd, cwd=tree, env=env)
    if proc.returncode != 0:
        raise RuntimeError(f"evaluate in {tree} exited with {proc.returncode}: {' '.join(cmd)}")


def compare_results(old: dict, new: dict, success_tol: float = 0.01) -> list[dict]:
    """The guard's cells from two ``results.json`` contents (same policies, suites and seeds).

    :returns: one dict per (suite, policy) both have: ``suite``, ``policy``, ``episodes``,
        ``success_old``, ``success_new``, ``success`` (:func:`train.stats.paired`, new − old),
        ``return`` (:func:`train.stats.paired_metric`, new − old) and ``passes``.
    :raises ValueError: when the two share no (suite, policy) cell.
    """
    cells = []
    for policy, by_suite in new["episodes"].items():
        for suite, eps_new in by_suite.items():
            eps_old = old["episodes"].get(policy, {}).get(suite)
            if not eps_old:
                continue
            ok_old = {e["seed"]: bool(e["success"]) for e in eps_old}
            ok_new = {e["seed"]: bool(e["success"]) for e in eps_new}
            success = paired(ok_new, ok_old)
            ret = paired_metric({e["seed"]: e["return"] for e in eps_new}, {e["seed"]: e["return"] for e in eps_old})
            seeds = set(ok_old) & set(ok_new)
            rate = lambda ok: sum(ok[s] for s in seeds) / len(seeds)   # noqa: E731
            lo, hi = ret["diff_ci95"]
            cells.append({"suite": suite, "policy": policy, "episodes": success["episodes"],
                          "success_old": rate(ok_old), "success_new": rate(ok_new), "success": success,
                          "return": ret,
                          "passes": abs(success["diff"]) <= success_tol + 1e-12 and lo <= 0.0 <= hi})
    if not cells:
        raise ValueError("the two evaluations share no suite and policy")
    return cells


def markdown(cells: list[dict]) -> str:
    """The guard's table (one row per suite and policy)."""
    lines = ["| suite | policy | episodes | success old | success new | new − old (new only / old only, McNemar p) "
             "| return new − old [95 % CI] | passes |",
             "|---|---|---|---|---|---|---|---|"]
    for c in cells:
        s, r = c["success"], c["return"]
        lines.append(f"| {c['suite']} | {c['policy']} | {c['episodes']} | {c['success_old']:.3f} | "
                     f"{c['success_new']:.3f} | {s['diff']:+.3f} ({s['a_only']} / {s['b_only']}, p = {s['mcnemar_p']:.2g}) | "
                     f"{r['diff']:+.2f} [{r['diff_ci95'][0]:+.2f}, {r['diff_ci95'][1]:+.2f}] | "
                     f"{'yes' if c['passes'] else '**no**'} |")
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.fidelity", description=__doc__.split("\n\n")[0])
    parser.add_argument("--old", default=".", metavar="TREE", help="source tree of the reference side (default .)")
    parser.add_argument("--new", default=".", metavar="TREE", help="source tree of the changed side (default .)")
    parser.add_argument("--old-env-kwargs", default=None, metavar="JSON", help="env kwargs of the old side")
    parser.add_argument("--new-env-kwargs", default=None, metavar="JSON", help="env kwargs of the new side")
    parser.add_argument("--suites", nargs="+", default=["flat", "pushes", "pushes-hard", "wide", "stones", "gaps"],
                        metavar="SUITE", help="suites (default flat pushes pushes-hard wide stones gaps)")
    parser.add_argument("--policies", nargs="+", default=["mpc", "zero"], metavar="NAME",
                        help="policies (default mpc zero)")
    parser.add_argument("--episodes", type=int, default=200, help="episodes per suite and policy (default 200)")
    parser.add_argument("--seed", type=int, default=200000, help="first episode seed (default 200000)")
    parser.add_argument("--num-workers", type=int, default=2, help="evaluate's worker processes (default 2)")
    parser.add_argument("--success-tol", type=float, default=0.01,
                        help="largest |success new − old| that passes, in [0, 1] (default 0.01)")
    parser.add_argument("--out", default="out/fidelity", metavar="DIR", help="evaluations go to DIR/old, DIR/new")
    parser.add_argument("--json", default=None, metavar="PATH", help="also write the cells to this JSON file")
    return parser


def run(args: argparse.Namespace) -> int:
    for side in SIDES:
        tree = Path(getattr(args, side))
        if not (tree / "envs" / "footstep").is_dir():
            raise ValueError(f"--{side}: {tree} is not a solostep source tree (no envs/footstep)")
        parse_env_kwargs(getattr(args, f"{side}_env_kwargs"))      # malformed: the option named
    unknown = [s for s in args.suites if s not in SUITES]
    if unknown:
        raise ValueError(f"--suites: unknown suite {unknown[0]!r}; known: {', '.join(SUITES)}")
    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    if args.num_workers < 1:
        raise ValueError(f"--num-workers must be >= 1, got {args.num_workers}")
    if not 0.0 <= args.success_tol <= 1.0:
        raise ValueError(f"--success-tol must be in [0, 1], got {args.success_tol}")
    out = Path(args.out)
    results = {}
    for side in SIDES:
        _evaluate(Path(getattr(args, side)), getattr(args, f"{side}_env_kwargs"), args.suites, args.policies,
                  args.episodes, args.seed, args.num_workers, out / side)
        results[side] = json.loads((out / side / "results.json").read_text())
    cells = compare_results(results["old"], results["new"], args.success_tol)
    print(markdown(cells))
    if args.json:
        sides = {side: {"tree": str(Path(getattr(args, side)).resolve()), "env_kwargs": getattr(args, f"{side}_env_kwargs"),
                        "provenance": results[side].get("provenance")} for side in SIDES}
        Path(args.json).write_text(json.dumps({"sides": sides, "success_tol": args.success_tol, "cells": cells}, indent=1))
    return 0 if all(c["passes"] for c in cells) else 1


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        return run(args)
    except ValueError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")


if __name__ == "__main__":
    sys.exit(main())
