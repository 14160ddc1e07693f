"""Pool ``solostep evaluate`` outputs of several training runs of the same method.

``python -m train.pool --group bc out/eval_bc_a out/eval_bc_b --group dagger out/eval_dagger_a ...
[--suite flat] [--json PATH]``

A single evaluation of 50 episodes has a 95 % interval about ±0.07 wide near a 0.95
success rate, and a learner's success also varies with its training data and seed. To
compare methods, train each several times (other data and training seeds) and pool: every
group's episodes of one suite are counted together, the Wilson interval is computed on
the pooled count, and the per-run rates are listed beside it. Each ``DIR`` is an
``evaluate --out`` folder (its ``results.json``); every policy and run in it is counted.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .evaluate import wilson

__all__ = ["pool"]


def pool(dirs: list[str], suite: str) -> dict:
    """Pooled successes of ``suite`` over the ``results.json`` of ``dirs``.

    :returns: ``{"episodes", "successes", "success_rate", "success_ci95", "runs": [...]}``.
    :raises FileNotFoundError: a folder without ``results.json``.
    :raises ValueError: a folder without episodes of ``suite``.
    """
    runs, k, n = [], 0, 0
    for d in dirs:
        path = Path(d) / "results.json"
        if not path.is_file():
            raise FileNotFoundError(f"no results.json in {d}")
        res = json.loads(path.read_text())
        found = False
        for policy, by_suite in res["episodes"].items():
            eps = by_suite.get(suite)
            if not eps:
                continue
            found = True
            wins = sum(bool(e["success"]) for e in eps)
            runs.append({"dir": str(d), "policy": policy, "episodes": len(eps), "successes": wins,
                         "seeds": [min(e["seed"] for e in eps), max(e["seed"] for e in eps)]})
            k, n = k + wins, n + len(eps)
        if not found:
            raise ValueError(f"{d} has no episodes of suite {suite!r}")
    return {"episodes": n, "successes": k, "success_rate": k / n, "success_ci95": list(wilson(k, n)),
            "runs": runs}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--group", nargs="+", action="append", required=True, metavar=("NAME", "DIR"),
                        help="a method's name, then its evaluate output folders")
    parser.add_argument("--suite", default="flat", help="suite to pool (default flat)")
    parser.add_argument("--json", default=None, metavar="PATH", help="also write the pooled figures")
    args = parser.parse_args(argv)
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
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
