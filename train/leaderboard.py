"""The leaderboard: every committed evaluation, one table per suite, in ``docs/results.md``.

Examples::

    python -m train.leaderboard              # rewrites the section of docs/results.md and docs/leaderboard.png
    python -m train.leaderboard --check      # exit 1 when docs/results.md is not what the files give (CI)
    solostep leaderboard --root . --doc docs/results.md --plot docs/leaderboard.png

It reads the ``results.json`` files that ``solostep evaluate`` writes, under ``results/``
(``results/<suite>/results.json``, any depth) and in the shipped baselines
(``baselines/NAME/results.json``, where the learned policy is named ``NAME`` and its training
budget is read from ``baselines/NAME/config.json``). Every figure is recomputed from the
per-episode records, for each policy and suite:

- success with its 95 % Wilson interval;
- the paired difference against ``mpc`` (the first ``mpc`` of that suite) on the seeds both
  ran: the success difference, the episodes only this policy / only mpc walked, and the
  exact McNemar p-value (:func:`train.stats.paired`);
- mean return, velocity RMSE (m/s), cost of transport (Σ joint energy / Σ m·g·distance) and
  foot slip (m/s), defined as in :mod:`train.evaluate`;
- for a baseline, its budget and core-hours: env steps of a PPO run; expert labels and the
  episodes they come from of a BC / DAgger student (the budget column says which);
- the source file, listed under the table with its seeds, host and commit.

The table goes between ``<!-- leaderboard:begin -->`` and ``<!-- leaderboard:end -->`` in the
document (nothing else in it changes), the plot (success and its interval per suite and
policy) to ``--plot``. Both are written aside and renamed into place, and depend on the files
alone: a second run writes the same bytes.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

from .checkpoints import read_json_object
from .cli import run_module
from .stats import paired, wilson
from .suites import SUITES

__all__ = ["BEGIN", "END", "Entry", "collect_entries", "generate", "render_section", "replace_section"]

BEGIN = "<!-- leaderboard:begin -->"
END = "<!-- leaderboard:end -->"
#: policies that are learned (a baseline's are named after its folder)
LEARNERS = ("ppo", "residual", "bc", "dagger")
#: the policy every other is paired against
REFERENCE = "mpc"


@dataclass
class Entry:
    """One policy on one suite, from one results file.

    :param label: the row's name (the policy, or a baseline's folder name).
    :param suite: the suite.
    :param source: index of its file in the source list (1-based).
    :param episodes: the per-episode records (seed, success, return, vel_mse, energy, mgd, foot_slip).
    :param budget: ``{"env_steps", "expert_labels", "expert_episodes", "core_hours"}`` of a
        baseline (a student's ``env_steps`` is None), else None.
    """

    label: str
    suite: str
    source: int
    episodes: list
    budget: dict | None = None
    successes: dict = field(init=False)

    def __post_init__(self):
        self.successes = {int(e["seed"]): bool(e["success"]) for e in self.episodes}

    @property
    def n(self) -> int:
        return len(self.episodes)

    @property
    def k(self) -> int:
        return sum(bool(e["success"]) for e in self.episodes)

    def metric(self, name: str) -> float:
        """``mean_return``, ``vel_rmse``, ``cost_of_transport`` or ``foot_slip`` over the episodes."""
        eps = self.episodes
        if name == "mean_return":
            return sum(float(e["return"]) for e in eps) / len(eps)
        if name == "vel_rmse":
            return math.sqrt(sum(float(e["vel_mse"]) for e in eps) / len(eps))
        if name == "cost_of_transport":
            mgd = sum(float(e["mgd"]) for e in eps)
            return sum(float(e["energy"]) for e in eps) / mgd if mgd > 0 else float("nan")
        if name == "foot_slip":
            return sum(float(e["foot_slip"]) for e in eps) / len(eps)
        raise ValueError(f"unknown metric {name!r}")


@dataclass
class Source:
    """A results file: its path (relative to the root, POSIX), seeds, host and commit."""

    path: str
    seeds: str
    host: str
    commit: str


#: per-episode fields every figure needs
_EPISODE_FIELDS = ("seed", "success", "return", "vel_mse", "energy", "mgd", "foot_slip")


def _seed_text(seeds) -> str:
    seeds = sorted(int(s) for s in seeds or [])
    if not seeds:
        return "seeds not recorded"
    if seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"seeds {seeds[0]}–{seeds[-1]}" if len(seeds) > 1 else f"seed {seeds[0]}"
    return f"{len(seeds)} seeds in {seeds[0]}–{seeds[-1]}"


def _host_text(prov: dict) -> str:
    host = prov.get("host") if isinstance(prov.get("host"), dict) else {}
    if not host:
        return "host not recorded"
    bits = [f"{host['cpu_count']} cores"] if host.get("cpu_count") else []
    if host.get("torch_cpu_capability"):
        bits.append(str(host["torch_cpu_capability"]))
    return f"{host.get('cpu') or 'CPU not recorded'}" + (f" ({', '.join(bits)})" if bits else "")


def _commit_text(prov: dict) -> str:
    code = str(prov.get("code") or "")
    m = re.search(r"(?:git |/tree/)([0-9a-f]{7,40})", code)
    if not m:
        return "commit not recorded"
    return m.group(1)[:7] + (" + uncommitted changes" if "uncommitted" in code else "")


def _results_files(root: Path, results_dir: str, baselines_dir: str) -> list[tuple[Path, Path | None]]:
    """``(results.json, baseline folder or None)``: ``results/`` files first, then baselines, sorted."""
    files = [(p, None) for p in sorted((root / results_dir).rglob("results.json"))] if (root / results_dir).is_dir() else []
    if (root / baselines_dir).is_dir():
        files += [(p, p.parent) for p in sorted((root / baselines_dir).glob("*/results.json"))]
    return files


def _budget(folder: Path) -> dict | None:
    cfg_path = folder / "config.json"
    if not cfg_path.is_file():
        return None
    record = read_json_object(cfg_path).get("baseline")
    if not isinstance(record, dict):
        return None
    return {k: record.get(k) for k in ("env_steps", "expert_labels", "expert_episodes", "core_hours")}


def collect_entries(root, results_dir: str = "results", baselines_dir: str = "baselines") -> tuple[list, list]:
    """``(entries, sources)`` of every results file under ``root``.

    :raises ValueError: a file that is not an evaluate ``results.json`` with per-episode
        records (one line naming it and the missing field).
    """
    root = Path(root)
    entries, sources, labels = [], [], set()
    for path, baseline in _results_files(root, results_dir, baselines_dir):
        doc = read_json_object(path)
        episodes = doc.get("episodes")
        if not isinstance(episodes, dict) or not episodes:
            raise ValueError(f"{path}: no 'episodes' object (not a solostep evaluate results.json)")
        prov = doc.get("provenance") if isinstance(doc.get("provenance"), dict) else {}
        sources.append(Source(path.relative_to(root).as_posix(), _seed_text(doc.get("seeds")),
                              _host_text(prov), _commit_text(prov)))
        index = len(sources)
        budget = _budget(baseline) if baseline is not None else None
        for policy in sorted(episodes):
            by_suite = episodes[policy]
            if not isinstance(by_suite, dict):
                raise ValueError(f"{path}: episodes[{policy!r}] must be an object of suites")
            learned = baseline is not None and policy in LEARNERS
            for suite in sorted(by_suite):
                eps = by_suite[suite]
                if not isinstance(eps, list) or not eps:
                    raise ValueError(f"{path}: episodes[{policy!r}][{suite!r}] must be a non-empty list")
                for e in eps:
                    missing = [k for k in _EPISODE_FIELDS if not isinstance(e, dict) or k not in e]
                    if missing:
                        raise ValueError(f"{path}: an episode of {policy}/{suite} lacks {', '.join(missing)}")
                label = baseline.name if learned else policy
                if (label, suite) in labels:   # the same policy in two files: name the second by its file
                    label = f"{label} ({path.parent.relative_to(root).as_posix()})"
                labels.add((label, suite))
                entries.append(Entry(label, suite, index, eps, budget if learned else None))
    return entries, sources


def _suite_order(suites) -> list[str]:
    known = [s for s in SUITES if s in suites]
    return known + sorted(s for s in suites if s not in SUITES)


def _rows(entries: list, suite: str) -> list:
    rows = [e for e in entries if e.suite == suite]
    return sorted(rows, key=lambda e: (e.label != REFERENCE, -e.k / e.n, e.label))


def _p_text(p: float) -> str:
    return f"{p:.2g}" if p >= 1e-3 else f"{p:.0e}"


def _signed(x: float) -> str:
    return f"{x:+.3f}".replace("-", "−")


def _paired_text(entry: Entry, reference: Entry | None) -> str:
    if reference is None or entry is reference:
        return "—"
    shared = set(entry.successes) & set(reference.successes)
    if not shared:
        return "no shared seeds"
    r = paired(entry.successes, reference.successes)
    n = "" if r["episodes"] == entry.n == reference.n else f", {r['episodes']} shared"
    return f"{_signed(r['diff'])} ({r['a_only']} / {r['b_only']}, p = {_p_text(r['mcnemar_p'])}{n})"


def _count(n: int) -> str:
    return f"{int(n):,}".replace(",", " ")


def _budget_text(budget: dict | None) -> tuple[str, str]:
    """``(budget, core-hours)`` cells: env steps (PPO), else ``N labels / E episodes`` (a student)."""
    if budget is None:
        return "—", "—"
    steps, labels, eps, hours = (budget.get(k) for k in ("env_steps", "expert_labels", "expert_episodes", "core_hours"))
    if isinstance(steps, int):
        text = _count(steps)
    elif isinstance(labels, int):
        text = f"{_count(labels)} labels / " + (f"{_count(eps)} episodes" if isinstance(eps, int) else "episodes not recorded")
    else:
        text = "not recorded"
    if not isinstance(hours, (int, float)):
        return text, "not recorded"
    return text, f"{hours:.2f}" if hours >= 0.01 or hours == 0 else f"{hours:.1g}"   # a short fit: 0.004


def render_section(entries: list, sources: list, plot_link: str | None) -> str:
    """The markdown between the markers (markers excluded): a table per suite and the sources."""
    lines = ["", "*Generated by `python -m train.leaderboard` from the files listed under each table; "
             "edits here are overwritten.*", ""]
    if not entries:
        return "\n".join(lines + ["No results files yet.", ""])
    cols = ["policy", "episodes", "success [95 % CI]", f"− {REFERENCE}, paired (only this / only {REFERENCE}, McNemar p)",
            "mean return", "vel RMSE (m/s)", "CoT", "foot slip (m/s)", "budget: env steps, or expert labels / episodes",
            "core-hours", "source"]
    if any(e.budget is not None for e in entries):
        lines += ["Budget of a shipped baseline: env steps of a PPO run; of a BC / DAgger student the expert "
                  "labels (expert-labelled decisions) it was fitted on and the episodes they come from. Core-hours: "
                  "wall-clock hours of training times the host's cores (a student's exclude collecting its "
                  "dataset).", ""]
    for suite in _suite_order({e.suite for e in entries}):
        rows = _rows(entries, suite)
        reference = next((e for e in rows if e.label == REFERENCE), None)
        lines += [f"### {suite}", "", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        for e in rows:
            lo, hi = wilson(e.k, e.n)
            steps, hours = _budget_text(e.budget)
            lines.append(f"| {e.label} | {e.n} | {e.k / e.n:.3f} [{lo:.2f}, {hi:.2f}] | {_paired_text(e, reference)} | "
                         f"{e.metric('mean_return'):.1f} | {e.metric('vel_rmse'):.3f} | "
                         f"{e.metric('cost_of_transport'):.2f} | {e.metric('foot_slip'):.3f} | {steps} | {hours} | "
                         f"[{e.source}] |")
        lines.append("")
    lines.append("Sources:")
    lines.append("")
    for i, s in enumerate(sources, 1):
        lines.append(f"{i}. `{s.path}`: {s.seeds}; host {s.host}; commit {s.commit}")
    lines.append("")
    if plot_link:
        lines += [f"![success per suite and policy, 95 % Wilson intervals]({plot_link})", ""]
    return "\n".join(lines)


def replace_section(text: str, section: str, where: str = "document") -> str:
    """``text`` with what lies between :data:`BEGIN` and :data:`END` replaced by ``section``.

    :raises ValueError: the markers are missing, repeated or out of order (naming ``where``).
    """
    if text.count(BEGIN) != 1 or text.count(END) != 1 or text.index(BEGIN) > text.index(END):
        raise ValueError(f"{where} must hold {BEGIN} and then {END}, once each")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{section.strip(chr(10))}\n{END}{tail}"


def plot(entries: list, path: Path) -> None:
    """Success and its Wilson interval per suite (one panel each) and policy, as a PNG of
    stable bytes (no time stamp or software version in its metadata), written aside and renamed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    suites = _suite_order({e.suite for e in entries})
    heights = [max(len(_rows(entries, s)), 1) * 0.35 + 0.9 for s in suites]
    fig, axes = plt.subplots(len(suites), 1, figsize=(7.0, sum(heights)), squeeze=False,
                             gridspec_kw={"height_ratios": heights})
    for ax, suite in zip(axes[:, 0], suites):
        rows = _rows(entries, suite)[::-1]   # the reference on top
        rates = [e.k / e.n for e in rows]
        cis = [wilson(e.k, e.n) for e in rows]
        err = [[r - lo for r, (lo, _) in zip(rates, cis)], [hi - r for r, (_, hi) in zip(rates, cis)]]
        colours = ["tab:orange" if e.budget is not None else "tab:blue" for e in rows]
        ax.errorbar(rates, range(len(rows)), xerr=err, fmt="none", ecolor="0.4", capsize=3)
        ax.scatter(rates, range(len(rows)), c=colours, zorder=3)
        ax.set_yticks(range(len(rows)), [f"{e.label} (n={e.n})" for e in rows])
        ax.set_xlim(-0.02, 1.02)
        ax.set_title(suite, fontsize=10)
        ax.grid(axis="x", alpha=0.3)
    axes[-1, 0].set_xlabel("success rate (95 % Wilson interval)\norange: shipped baselines")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".writing.png")
    fig.savefig(tmp, dpi=100, metadata={"Software": None})
    plt.close(fig)
    os.replace(tmp, path)


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _relative_link(doc: Path, target: Path) -> str:
    return Path(os.path.relpath(target.resolve(), doc.resolve().parent)).as_posix()


def generate(root, doc, plot_path=None, results_dir: str = "results", baselines_dir: str = "baselines") -> tuple[str, list]:
    """``(the document's new text, entries)`` from the files under ``root`` (nothing written).

    :raises ValueError: a malformed results file, or a document without the markers.
    """
    doc = Path(doc)
    entries, sources = collect_entries(root, results_dir, baselines_dir)
    link = _relative_link(doc, Path(plot_path)) if plot_path is not None and entries else None
    text = doc.read_text(encoding="utf-8") if doc.is_file() else None
    if text is None:
        raise FileNotFoundError(f"--doc {doc} not found")
    return replace_section(text, render_section(entries, sources, link), str(doc)), entries


# ============================================================================ command line
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--root", default=".", help="repository root the folders are under (default .)")
    parser.add_argument("--results-dir", default="results", help="evaluations under ROOT (default results)")
    parser.add_argument("--baselines-dir", default="baselines", help="baselines under ROOT (default baselines)")
    parser.add_argument("--doc", default=None, help="the document with the markers (default ROOT/docs/results.md)")
    parser.add_argument("--plot", default=None, help="the plot (default ROOT/docs/leaderboard.png)")
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 when the document's "
                        "section differs from what the files generate")


def run(args: argparse.Namespace) -> int:
    root = Path(args.root)
    if not root.is_dir():
        raise FileNotFoundError(f"--root {root} is not a folder")
    doc = Path(args.doc) if args.doc else root / "docs" / "results.md"
    plot_path = Path(args.plot) if args.plot else root / "docs" / "leaderboard.png"
    text, entries = generate(root, doc, plot_path, args.results_dir, args.baselines_dir)
    if args.check:
        if doc.read_text(encoding="utf-8") != text:
            print(f"{doc}: the leaderboard section is not what {args.results_dir}/ and {args.baselines_dir}/ "
                  f"generate; run python -m train.leaderboard", file=sys.stderr)
            return 1
        print(f"{doc}: leaderboard up to date ({len(entries)} rows)")
        return 0
    _write_text(doc, text)
    if entries:
        plot(entries, plot_path)
    print(f"{doc}: leaderboard of {len(entries)} rows" + (f"; plot {plot_path}" if entries else ""))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_module("train.leaderboard", argv)


if __name__ == "__main__":
    sys.exit(main())
