"""Pool ``solostep evaluate`` outputs of several training runs of the same method.

``python -m train.pool --group bc out/eval_bc_a out/eval_bc_b --group dagger out/eval_dagger_a ...
[--suite flat] [--json PATH]``

A single evaluation of 50 episodes has a 95 % interval about ±0.07 wide near a 0.95
success rate, and a learner's success also varies with its training data and seed. To
compare methods, train each several times (other data and training seeds) and pool: every
group's episodes of one suite are counted together, the Wilson interval is computed on
the pooled count, and the per-run rates are listed beside it. Each ``DIR`` is an
``evaluate --out`` folder (its ``results.json``) or a results file of another name (``results/cells/NAME.json``);
every policy and run in it is counted (``DIR:POLICY``: only that policy).

``--paired A B`` also compares groups ``A`` and ``B`` episode by episode on the seeds they
share (every policy meets the same scenario for the same seed, so a paired comparison is
far tighter than two independent intervals): the discordant counts, the difference of
success rates with its 95 % Agresti–Min interval, and the exact McNemar p-value; then, for
each ``--paired-metric`` (default ``return``), the mean per-seed difference of that episode
number with its 95 % t interval (what separates policies whose success is the same).

``--overlap`` (every group one run of one policy) counts, on the seeds all groups share, how
many seeds fall in exactly k of the groups, beside the counts expected if each group fell on
its own at its own rate (independent falls): many seeds that fall in every group mean scenarios
that no policy walks; counts near the independent ones mean falls that depend on the policy's
exact trajectory rather than on the scenario.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from .stats import paired, paired_metric, wilson

__all__ = ["pool", "outcomes", "fall_overlap"]


def _episodes(d: str, suite: str) -> dict[str, list]:
    """``{policy: episodes of suite}`` of an evaluate folder ``DIR`` or one policy ``DIR:POLICY``."""
    folder, _, only = d.partition(":")
    path = Path(folder) if folder.endswith(".json") else Path(folder) / "results.json"
    if not path.is_file():
        raise FileNotFoundError(f"no {path.name} in {path.parent}" if path.name == "results.json" else f"no file {path}")
    episodes = json.loads(path.read_text())["episodes"]
    if only and only not in episodes:
        raise ValueError(f"{folder} has no policy {only!r}; it has {', '.join(episodes)}")
    return {p: by_suite[suite] for p, by_suite in episodes.items()
            if (not only or p == only) and by_suite.get(suite)}


def pool(dirs: list[str], suite: str) -> dict:
    """Pooled successes of ``suite`` over the ``results.json`` of ``dirs``.

    :returns: ``{"episodes", "successes", "success_rate", "success_ci95", "runs": [...]}``.
    :raises FileNotFoundError: a folder without ``results.json``.
    :raises ValueError: a folder without episodes of ``suite``.
    """
    runs, k, n = [], 0, 0
    for d in dirs:
        found = False
        for policy, eps in _episodes(d, suite).items():
            found = True
            wins = sum(bool(e["success"]) for e in eps)
            runs.append({"dir": str(d), "policy": policy, "episodes": len(eps), "successes": wins,
                         "seeds": [min(e["seed"] for e in eps), max(e["seed"] for e in eps)]})
            k, n = k + wins, n + len(eps)
        if not found:
            raise ValueError(f"{d} has no episodes of suite {suite!r}")
    return {"episodes": n, "successes": k, "success_rate": k / n, "success_ci95": list(wilson(k, n)),
            "runs": runs}


def outcomes(dirs: list[str], suite: str, key: str = "success") -> dict[int, float | bool]:
    """``{seed: episode[key]}`` of the ``suite`` episodes in ``dirs`` (one episode per seed;
    ``key="success"``: booleans, else the episode's number, e.g. ``"return"``).

    :raises ValueError: a seed met twice (several runs or policies: pair one run at a time),
        or an episode without ``key``.
    """
    seen: dict[int, float | bool] = {}
    for d in dirs:
        for eps in _episodes(d, suite).values():
            for e in eps:
                if int(e["seed"]) in seen:
                    raise ValueError(f"seed {e['seed']} appears twice in {', '.join(dirs)}; --paired needs "
                                     "one episode per seed in each group (DIR:POLICY picks one policy)")
                if key not in e:
                    raise ValueError(f"--paired-metric {key!r}: not an episode key in {d}; "
                                     f"keys: {', '.join(k for k in e if k != 'seed')}")
                seen[int(e["seed"])] = bool(e[key]) if key == "success" else float(e[key])
    return seen


def fall_overlap(groups: dict[str, list[str]], suite: str) -> dict:
    """Falls of several groups on their shared seeds: ``{"seeds", "falls": {group: n},
    "observed": [seeds falling in exactly k groups, k = 0..G], "independent": [expected counts
    if every group fell independently at its own rate], "only": {group: falls no other group
    shares}}``.

    :raises ValueError: fewer than two groups, a group with a seed twice, or no shared seeds.
    """
    if len(groups) < 2:
        raise ValueError("--overlap needs at least two groups")
    wins = {name: outcomes(dirs, suite) for name, dirs in groups.items()}
    seeds = sorted(set.intersection(*(set(w) for w in wins.values())))
    if not seeds:
        raise ValueError(f"the groups share no seeds of suite {suite!r}")
    fell = np.array([[not wins[name][s] for s in seeds] for name in groups])   # groups × seeds
    rates = fell.mean(axis=1)
    chance = np.array([1.0])   # Poisson-binomial distribution of the number of groups that fall
    for r in rates:
        chance = np.convolve(chance, [1.0 - r, r])
    falling = fell.sum(axis=0)   # per seed: how many groups fall
    observed = np.bincount(falling, minlength=len(groups) + 1)
    alone = fell & (falling == 1)
    return {"seeds": len(seeds), "falls": dict(zip(groups, fell.sum(axis=1).tolist())),
            "observed": observed.tolist(), "independent": (chance * len(seeds)).tolist(),
            "only": dict(zip(groups, alone.sum(axis=1).tolist()))}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--group", nargs="+", action="append", required=True, metavar=("NAME", "DIR"),
                        help="a method's name, then its evaluate output folders")
    parser.add_argument("--suite", default="flat", help="suite to pool (default flat)")
    parser.add_argument("--paired", nargs=2, default=None, metavar=("A", "B"),
                        help="also compare groups A and B episode by episode on their shared seeds")
    parser.add_argument("--paired-metric", nargs="+", default=["return"], metavar="KEY",
                        help="with --paired: also the paired mean difference of these per-episode numbers "
                             "(results.json episode keys: return, vel_mse, yaw_mse, foot_slip, energy, ...; "
                             "default return)")
    parser.add_argument("--overlap", action="store_true",
                        help="also count the shared seeds by how many groups fall on them, against "
                             "independent falls (every group one run of one policy)")
    parser.add_argument("--json", default=None, metavar="PATH", help="also write the pooled figures")
    args = parser.parse_args(argv)
    groups = {name: dirs for name, *dirs in args.group}
    out = {}
    for name, *dirs in args.group:
        if not dirs:
            parser.error(f"--group {name} needs at least one folder")
        try:
            out[name] = pool(dirs, args.suite)
        except (FileNotFoundError, ValueError) as exc:
            print(f"train.pool: error: {exc}", file=sys.stderr)
            return 2
    print(f"| method | runs | episodes | success [95 % CI] | per run |\n|---|---|---|---|---|")
    for name, r in out.items():
        lo, hi = r["success_ci95"]
        per = ", ".join(f"{x['successes']}/{x['episodes']}" for x in r["runs"])
        print(f"| {name} | {len(r['runs'])} | {r['episodes']} | {r['success_rate']:.3f} [{lo:.2f}, {hi:.2f}] | {per} |")
    if args.paired:
        missing = [g for g in args.paired if g not in groups]
        if missing:
            print(f"train.pool: error: --paired names unknown group(s) {', '.join(missing)}; "
                  f"known: {', '.join(groups)}", file=sys.stderr)
            return 2
        name_a, name_b = args.paired

        def compared(key: str):
            return outcomes(groups[name_a], args.suite, key), outcomes(groups[name_b], args.suite, key)

        try:
            cmp = paired(*compared("success"))
            metrics = {key: paired_metric(*compared(key)) for key in args.paired_metric}
        except ValueError as exc:
            print(f"train.pool: error: {exc}", file=sys.stderr)
            return 2
        lo, hi = cmp["diff_ci95"]
        print(f"\npaired {name_a} − {name_b} on {cmp['episodes']} shared seeds: {name_a} only "
              f"{cmp['a_only']}, {name_b} only {cmp['b_only']}; success difference {cmp['diff']:+.3f} "
              f"[{lo:+.2f}, {hi:+.2f}], exact McNemar p = {cmp['mcnemar_p']:.3f}")
        for key, m in metrics.items():
            lo, hi = m["diff_ci95"]
            print(f"paired {name_a} − {name_b}, {key}: {m['mean_a']:.4g} vs {m['mean_b']:.4g}, difference "
                  f"{m['diff']:+.4g} [{lo:+.4g}, {hi:+.4g}] (95 % t), {name_a} higher on {m['a_higher']} "
                  f"of {m['episodes']} seeds")
        out["paired"] = {"a": name_a, "b": name_b, **cmp, "metrics": metrics}
    if args.overlap:
        try:
            ov = fall_overlap(groups, args.suite)
        except ValueError as exc:
            print(f"train.pool: error: {exc}", file=sys.stderr)
            return 2
        print(f"\nfalls on {ov['seeds']} shared seeds, by the number of groups that fall "
              f"(observed / expected if independent):\n| groups falling | seeds | independent |\n|---|---|---|")
        for k, (n, e) in enumerate(zip(ov["observed"], ov["independent"])):
            print(f"| {k} | {n} | {e:.1f} |")
        print("falls no other group shares: " + ", ".join(f"{g} {n} of {ov['falls'][g]}" for g, n in ov["only"].items()))
        out["overlap"] = ov
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
