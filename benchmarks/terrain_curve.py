"""Success against terrain difficulty: policies on ``stones`` and ``gaps`` at fixed d.

``python -m benchmarks.terrain_curve --difficulties 0.1 0.3 0.5 0.7 0.9 --episodes 20 --plot docs/terrain_curve.png``

Every cell (suite, d, policy) runs the same seeds (``--seed`` … ``--seed + episodes − 1``)
through :func:`train.evaluate.run_episodes`, with the suite's env kwargs and
``terrain_difficulty`` fixed at d. So the policies of one column meet the same terrains
and commands, and a cell equals ``solostep evaluate --policy P --suite S --env-kwargs
'{"terrain_difficulty": d}'`` on those seeds. Learned policies come as ``--learned
LABEL=PATH`` (a model.pt of ``solostep train bc|dagger``, or an SB3 zip; the kind is read
from the checkpoint), or as ``LABEL=SUITE:PATH`` for a model trained on one suite (give
one per suite under the same label: ``--learned dagger=stones:A.pt dagger=gaps:B.pt``).
``--json`` is rewritten after every episode (the finished cells, and the episodes of the
cell in progress); ``--resume`` takes them over and runs the rest (a long curve survives an
interruption and loses at most the episodes that were running); ``--report --merge A B …``
gathers a curve run in parts into ``--json``. It prints a Markdown table per suite (success
and Wilson 95 % interval), then every policy minus ``--paired-against`` (mpc) per d, paired
on the seeds, and ``--plot`` draws success against d with the intervals.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from train import evaluate       # the module, so that its run_episodes can be replaced in tests
from train.checks import check_number
from train.provenance import provenance
from train.stats import paired
from train.suites import TERRAIN_SUITES, suite_kwargs

from .common import bench_parser, write_json

__all__ = ["curve", "main", "merge"]

DEFAULT_POLICIES = ("zero", "heuristic", "heuristic-snap", "mpc")


def curve(suites, difficulties, policies, episodes: int, seed: int, num_workers: int, progress: bool = True,
          done: dict | None = None, running: dict | None = None, on_save=None) -> dict:
    """``{suite: {label: [cell per d]}}`` with ``cell = {"d", "success_rate", "success_ci95",
    "mean_return", "mean_episode_s", "episodes", "wall_s", "policy", "checkpoint", "failed_seeds", "provenance"}`` (the seeds
    that fell, for paired comparisons within a column; the code, packages and host that ran
    the cell, :func:`train.provenance.provenance`: cells merged from several runs keep their
    own); ``policies`` is a list of ``(label, name,
    checkpoint)`` where ``checkpoint`` is None, a path, or ``{suite: path}`` (the label runs on
    those suites only).

    :param done: an earlier (partial) result of the same seeds and episodes: its cells of
        the same suite, label, d, policy and checkpoint are taken over, not run again.
    :param running: the cell an earlier run stopped in, ``{"suite", "label", "policy",
        "checkpoint", "d", "episodes": [episode results], "wall_s"}``: that cell runs only
        the seeds it lacks (each episode depends on its seed alone).
    :param on_save: called as ``on_save(result_so_far, running)`` after every episode
        (``running`` as above, for the cell in progress) and every cell (``running`` None).
    """
    seeds = list(range(seed, seed + episodes))
    out: dict = {}
    for suite in suites:
        out[suite] = {}
        for label, name, checkpoint in policies:
            if isinstance(checkpoint, dict):
                if suite not in checkpoint:
                    continue
                checkpoint = checkpoint[suite]
            earlier = {c["d"]: c for c in (done or {}).get(suite, {}).get(label, [])
                       if c.get("policy") == name and c.get("checkpoint") == checkpoint}
            cells = out[suite][label] = []
            for d in difficulties:
                if float(d) in earlier:
                    cells.append(earlier[float(d)])
                    continue
                key = {"suite": suite, "label": label, "policy": name, "checkpoint": checkpoint, "d": float(d)}
                resumed = {}
                if running is not None and all(running.get(k) == v for k, v in key.items()):
                    resumed = {e["seed"]: e for e in running.get("episodes", []) if e["seed"] in seeds}
                wall0 = float(running.get("wall_s", 0.0)) if resumed else 0.0
                progress_doc = {**key, "episodes": list(resumed.values()), "wall_s": wall0}
                t0 = time.perf_counter()

                def saved(_index, res, progress_doc=progress_doc, wall0=wall0, t0=t0):
                    progress_doc["episodes"].append(res)
                    progress_doc["wall_s"] = wall0 + time.perf_counter() - t0
                    on_save(out, progress_doc)

                spec = {"name": name, "env_kwargs": suite_kwargs(suite, {"terrain_difficulty": float(d)}),
                        "checkpoint": checkpoint, "seed": seed}
                eps = evaluate.run_episodes(spec, seeds, num_workers, progress=progress, desc=f"{label}/{suite}/d={d}",
                                   on_episode=saved if on_save else None, done=resumed)
                agg = evaluate.aggregate(eps, wall0 + time.perf_counter() - t0)
                cells.append({"d": float(d), "success_rate": agg["success_rate"], "success_ci95": agg["success_ci95"],
                              "mean_return": agg["mean_return"], "mean_episode_s": agg["mean_episode_s"],
                              "episodes": agg["episodes"], "wall_s": agg["wall_s"], "policy": name,
                              "checkpoint": checkpoint, "failed_seeds": [e["seed"] for e in eps if not e["success"]],
                              **({"resumed_episodes": len(resumed)} if resumed else {}),
                              "provenance": provenance()})
                if on_save is not None:
                    on_save(out, None)
    return out


def table(result: dict, suite: str) -> str:
    """Markdown table of success [Wilson 95 %] per label and d ("–": a cell not run yet)."""
    rows = {label: {c["d"]: c for c in cells} for label, cells in result[suite].items()}
    ds = sorted({d for row in rows.values() for d in row})
    lines = ["| policy | " + " | ".join(f"d = {d:g}" for d in ds) + " |", "|---|" + "---|" * len(ds)]
    for label, row in rows.items():
        cells = [f"{row[d]['success_rate']:.2f} [{row[d]['success_ci95'][0]:.2f}, {row[d]['success_ci95'][1]:.2f}]"
                 if d in row else "–" for d in ds]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def paired_table(result: dict, suite: str, reference: str, seeds: list[int]) -> str | None:
    """Markdown table of every other label minus ``reference`` per d, paired on ``seeds``
    (:func:`train.stats.paired`: difference, Agresti–Min 95 % interval, exact McNemar p),
    from the cells' ``failed_seeds``; "–" where a cell lacks them. None without
    ``reference`` on ``suite`` or without a cell to pair."""
    cells = result[suite]
    if reference not in cells:
        return None
    ref = {c["d"]: c for c in cells[reference]}
    ds = [c["d"] for c in cells[reference]]
    lines = [f"| policy − {reference} | " + " | ".join(f"d = {d:g}" for d in ds) + " |", "|---|" + "---|" * len(ds)]
    any_pair = False
    for label, row in cells.items():
        if label == reference:
            continue
        by_d = {c["d"]: c for c in row}
        out = []
        for d in ds:
            a, b = by_d.get(d), ref[d]
            if a is None or "failed_seeds" not in a or "failed_seeds" not in b:
                out.append("–")
                continue
            fell_a, fell_b = set(a["failed_seeds"]), set(b["failed_seeds"])
            res = paired({s: s not in fell_a for s in seeds}, {s: s not in fell_b for s in seeds})
            lo, hi = res["diff_ci95"]
            out.append(f"{res['diff']:+.2f} [{lo:+.2f}, {hi:+.2f}] p {res['mcnemar_p']:.2g}")
            any_pair = True
        lines.append(f"| {label} | " + " | ".join(out) + " |")
    return "\n".join(lines) if any_pair else None


def plot(result: dict, path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    suites = list(result)
    fig, axes = plt.subplots(1, len(suites), figsize=(5.5 * len(suites), 4), sharey=True, squeeze=False)
    for ax, suite in zip(axes[0], suites):
        for label, cells in result[suite].items():
            d = np.array([c["d"] for c in cells])
            p = np.array([c["success_rate"] for c in cells])
            lo = np.array([c["success_ci95"][0] for c in cells])
            hi = np.array([c["success_ci95"][1] for c in cells])
            # clipped: at a rate of 0 or 1 the Wilson bound equals it up to rounding
            ax.errorbar(d, p, yerr=np.clip([p - lo, hi - p], 0.0, None), marker="o", capsize=3, label=label)
        n = result[suite][next(iter(result[suite]))][0]["episodes"]
        ax.set(title=f"{suite} ({n} episodes per point)", xlabel="terrain difficulty d", ylim=(-0.03, 1.03))
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("success rate (Wilson 95 %)")
    axes[0][-1].legend(loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__)
    parser.add_argument("--suite", nargs="+", default=list(TERRAIN_SUITES), choices=TERRAIN_SUITES)
    parser.add_argument("--difficulties", nargs="+", type=float, default=[0.1, 0.3, 0.5, 0.7, 0.9])
    parser.add_argument("--policy", nargs="*", default=list(DEFAULT_POLICIES), choices=evaluate.POLICIES)
    parser.add_argument("--learned", nargs="*", default=[], metavar="LABEL=[SUITE:]PATH",
                        help="learned policies: a label and its checkpoint (model.pt or SB3 zip), for every "
                             "suite or, with SUITE:, for that suite only")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0, help="first seed (episode j uses seed + j)")
    parser.add_argument("--num-workers", type=int, default=2)
    parser.add_argument("--plot", default=None, metavar="PATH", help="write the curve plot here (PNG)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.add_argument("--report", action="store_true",
                        help="run nothing: print the tables (and --plot) of the cells in --json so far")
    parser.add_argument("--merge", nargs="+", default=[], metavar="PATH",
                        help="with --report: merge the cells of these curve files (same --seed and --episodes) "
                             "into --json, a later file's cell replacing the same suite, label and d, and "
                             "rewrite --json (a curve run in parts, on several machines or sessions)")
    parser.add_argument("--paired-against", default="mpc", metavar="LABEL",
                        help="also print every policy minus this one per d, paired on the seeds (default mpc)")
    parser.add_argument("--resume", action="store_true",
                        help="with --json: take over the cells and episodes already in that file (it is rewritten "
                             "after every episode), run the others")
    args = parser.parse_args(argv)
    if args.merge and not args.report:
        parser.exit(2, "terrain_curve: error: --merge needs --report\n")
    if args.report:
        try:
            if args.merge:
                if not args.json:
                    _read_curve(None)   # the one-line error for a missing --json
                first = {args.json: _read_curve(args.json)} if Path(args.json).is_file() else {}
                doc = merge({**first, **{path: _read_curve(path) for path in args.merge}})
                write_json(doc, args.json)
            else:
                doc = _read_curve(args.json)
        except ValueError as exc:
            parser.exit(2, f"terrain_curve: error: {exc}\n")
        _report(doc["curve"], doc["seed"], doc["episodes"], args)
        return 0
    try:
        check_number("--episodes", args.episodes, 1)
        check_number("--num-workers", args.num_workers, 1)
        for d in args.difficulties:
            check_number("--difficulties", d, 0.0, 1.0)
        policies = [(p, p, None) for p in args.policy]
        learned: dict = {}   # label -> (kind, path or {suite: path})
        for item in args.learned:
            label, sep, path = item.partition("=")
            suite, colon, rest = path.partition(":")
            suite, path = (suite, rest) if colon and suite in TERRAIN_SUITES else (None, path)
            if not sep or not label or not path:
                raise ValueError(f"--learned takes LABEL=PATH or LABEL=SUITE:PATH, got {item!r}")
            if not Path(path).is_file():
                raise FileNotFoundError(f"--learned {label}: checkpoint not found: {path}")
            kind = evaluate.infer_policy(path)
            evaluate.check_policy(kind, path)
            if label in learned and (suite is None or not isinstance(learned[label][1], dict)
                                     or suite in learned[label][1] or learned[label][0] != kind):
                raise ValueError(f"--learned {label}: given twice (one path per suite, all of the same kind)")
            if suite is None:
                learned[label] = (kind, path)
            else:
                learned.setdefault(label, (kind, {}))[1][suite] = path
        policies += [(label, kind, path) for label, (kind, path) in learned.items()]
        if not policies:
            raise ValueError("--policy and --learned name no policy")
        done, running = _earlier(args) if args.resume else (None, None)
    except (ValueError, FileNotFoundError) as exc:
        parser.exit(2, f"terrain_curve: error: {exc}\n")
    header = {"seed": args.seed, "episodes": args.episodes}
    on_save = (lambda partial, cell: write_json({**header, "curve": partial, **({"running": cell} if cell else {})},
                                                args.json)) if args.json else None
    result = curve(args.suite, args.difficulties, policies, args.episodes, args.seed, args.num_workers,
                   progress=not args.quiet, done=done, running=running, on_save=on_save)
    write_json({**header, "curve": result}, args.json)
    _report(result, args.seed, args.episodes, args)
    return 0


def _report(result: dict, seed: int, episodes: int, args) -> None:
    """The tables of ``result`` (success, then paired against ``--paired-against``) and the plot."""
    seeds = list(range(seed, seed + episodes))
    for suite in [s for s in result if any(result[s].values())]:
        print(f"\n{suite}, seeds {seeds[0]}–{seeds[-1]}:\n")
        print(table(result, suite))
        pairs = paired_table(result, suite, args.paired_against, seeds)
        if pairs is not None:
            print(f"\n{suite}, paired on the same seeds (cells that recorded their falls):\n")
            print(pairs)
    if args.plot:
        plot({s: {k: v for k, v in cells.items() if v} for s, cells in result.items() if any(cells.values())},
             args.plot)
        print(f"\nplot written to {args.plot}")


def merge(docs: dict[str, dict]) -> dict:
    """One curve document from several (``{name: document}``, in order) of the same seeds and
    episodes: for every suite and label the cells by d, a later document's cell replacing an
    earlier one's (suites and labels in order of first appearance, cells sorted by d). A cell
    in progress (``running``) is not carried: it is not finished.

    :raises ValueError: a document's ``seed`` or ``episodes`` differ from the first's (naming it).
    """
    seed, episodes = next(iter(docs.values()))["seed"], next(iter(docs.values()))["episodes"]
    rows: dict = {}
    for name, doc in docs.items():
        if (doc["seed"], doc["episodes"]) != (seed, episodes):
            raise ValueError(f"--merge: {name} has --seed {doc['seed']} --episodes {doc['episodes']}, "
                             f"not {seed} / {episodes}")
        for suite, labels in doc["curve"].items():
            for label, cells in labels.items():
                rows.setdefault(suite, {}).setdefault(label, {}).update({c["d"]: c for c in cells})
    return {"seed": seed, "episodes": episodes,
            "curve": {suite: {label: [row[d] for d in sorted(row)] for label, row in labels.items()}
                      for suite, labels in rows.items()}}


def _read_curve(path: str | None) -> dict:
    """The ``--json`` document (``seed``, ``episodes``, ``curve``, optional ``running``).

    :raises ValueError: no path, a missing or unreadable file (one line naming it).
    """
    if not path:
        raise ValueError("--resume and --report need --json PATH (the curve's file)")
    try:
        doc = json.loads(Path(path).read_text())
        if not isinstance(doc["curve"], dict) or not isinstance(doc["seed"], int) or not isinstance(doc["episodes"], int):
            raise TypeError("'curve' must be an object, 'seed' and 'episodes' integers")
        running = doc.get("running")
        if running is not None and not all(isinstance(e.get("seed"), int) for e in running["episodes"]):
            raise ValueError("an episode of 'running' has no integer seed")
    except FileNotFoundError:
        raise ValueError(f"{path} does not exist") from None
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f"cannot read {path}: {exc}") from None
    return doc


def _earlier(args) -> tuple[dict | None, dict | None]:
    """The finished cells and the cell in progress of ``--json`` for ``--resume`` (None, None
    if the file does not exist yet)."""
    if args.json and not Path(args.json).is_file():
        return None, None
    try:
        doc = _read_curve(args.json)
    except ValueError as exc:
        raise ValueError(f"--resume: {exc}") from None
    curve_doc, seed, episodes, running = doc["curve"], doc["seed"], doc["episodes"], doc.get("running")
    if (seed, episodes) != (args.seed, args.episodes):
        raise ValueError(f"--resume: {args.json} has --seed {seed} --episodes {episodes}, "
                         f"not {args.seed} / {args.episodes}")
    return curve_doc, running


if __name__ == "__main__":
    raise SystemExit(main())
