"""Training curves of PPO runs: evaluation reward and success rate vs env steps.

``python -m train.curves out/residual_ppo out/ppo --out curves.png`` reads each
run's ``eval/evaluations.npz`` (SB3 ``EvalCallback``: rewards and lengths of the fixed
seeded evaluation episodes) and ``config.json``; an episode counts as a success when it
lasts the env's full number of decisions (no fall). The success panel shows the 95 %
Wilson interval of each evaluation (a handful of episodes gives a wide one), the return
panel the 95 % interval of the mean return. When the run
has TensorBoard logs, a third panel shows the return of the training episodes
(``rollout/ep_rew_mean``: mean of the last 100, stochastic policy, raw reward). When the
run has ``eval/tracking.npz`` (written by the evaluation callback), a panel shows the
velocity-tracking term of the same evaluations (mean raw ``lin_vel`` term, 1 = perfect
tracking): it moves with tracking alone, where the return also jumps with every fall. A run
with ``critic_warmup`` shades the steps in which its actor was frozen (the base policy's level).

``--group LABEL RUN RUN ...`` (repeatable) draws one learner over its training seeds instead:
the mean of its runs and the band from the lowest to the highest on the steps all of them
cover (each run also as a thin line), success and return against env steps and against
core-hours. A run's core-hours at each evaluation are interpolated
linearly in env steps between the points its ``config.json`` records (the start, the
baseline it was resumed from, the end: wall-clock × the host's cores); a run without them
is left out of the core-hours panels (a warning says so).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from .baselines import core_hours, resumed_baseline, training_cores
from .stats import wilson


def load_run(run: Path) -> dict:
    """Evaluation curves of one run folder."""
    npz = run / "eval" / "evaluations.npz"
    if not npz.exists():
        raise FileNotFoundError(f"no evaluations in {run} (expected {npz})")
    data = np.load(npz)
    lengths = data["ep_lengths"]
    full = lengths.max() if lengths.size else 0
    config = run / "config.json"
    warmup = 0
    if config.exists():
        cfg = json.loads(config.read_text())
        full = int(cfg.get("max_decisions") or full)
        warmup = int(cfg.get("ppo", {}).get("critic_warmup", 0))
    n_eval = lengths.shape[1] if lengths.ndim == 2 else 0
    wins = (lengths >= full).sum(axis=1)
    return {"name": run.name, "steps": data["timesteps"], "reward": data["results"].mean(axis=1),
            # 95 % interval of the mean (a few falls make the per-episode spread ±15)
            "reward_ci": 1.96 * data["results"].std(axis=1, ddof=1) / np.sqrt(max(n_eval, 1))
            if n_eval > 1 else np.zeros(len(data["timesteps"])), "success": wins / max(n_eval, 1),
            "success_ci": np.array([wilson(int(k), n_eval) for k in wins]).reshape(-1, 2),
            "train": training_returns(run), "tracking": tracking_terms(run), "critic_warmup": warmup,
            "core_hours": core_hours_at(run, data["timesteps"])}


def core_hours_anchors(run: Path) -> list[tuple[float, float]] | None:
    """``[(env steps, core-hours), ...]`` the run's ``config.json`` records: a shipped baseline's
    ``baseline`` record (with the baseline it grew from), or a training run's ``wall_s`` and
    host cores (a resumed run: also the baseline it resumed); None when unknown."""
    path = run / "config.json"
    if not path.is_file():
        return None
    cfg = json.loads(path.read_text())
    record = cfg.get("baseline")
    if isinstance(record, dict):
        end = (record.get("env_steps"), record.get("core_hours"))
        lineage = record.get("resumed_from") or None
    else:
        lineage = resumed_baseline(cfg)
        end = (cfg.get("num_timesteps"), core_hours(cfg.get("wall_s"), training_cores(cfg), lineage))
        if lineage is None and cfg.get("start_timesteps"):   # resumed from a folder without a config.json
            return None
    points = [(0.0, 0.0)]
    if lineage is not None:
        points.append((lineage.get("env_steps"), lineage.get("core_hours")))
    points.append(end)
    if any(not isinstance(v, (int, float)) for point in points for v in point):
        return None
    return [(float(x), float(y)) for x, y in points]


def core_hours_at(run: Path, steps) -> np.ndarray | None:
    """Core-hours of the training behind each of ``steps`` (:func:`core_hours_anchors`,
    linear in env steps between them), or None."""
    anchors = core_hours_anchors(run)
    if anchors is None:
        return None
    xs, ys = np.array(anchors).T
    return np.interp(np.asarray(steps, dtype=float), xs, ys)


def tracking_terms(run: Path):
    """``(steps, mean raw lin_vel term)`` of the run's evaluations (``eval/tracking.npz``), or ``None``."""
    path = run / "eval" / "tracking.npz"
    if not path.is_file():
        return None
    data = np.load(path)
    return data["timesteps"], data["lin_vel"]


def training_returns(run: Path):
    """``(steps, mean return of the last 100 training episodes)`` from the run's TensorBoard
    events (all event files: a resumed run continues the step count), or ``None``."""
    files = sorted((run / "tb").rglob("events.out.tfevents.*")) if (run / "tb").is_dir() else []
    if not files:
        return None
    points = {}
    for f in files:
        acc = EventAccumulator(str(f), size_guidance={"scalars": 0})
        acc.Reload()
        if "rollout/ep_rew_mean" in acc.Tags().get("scalars", []):
            points.update({s.step: s.value for s in acc.Scalars("rollout/ep_rew_mean")})
    if not points:
        return None
    steps = np.array(sorted(points))
    return steps, np.array([points[s] for s in steps])


def load_reference(folder: Path, suite: str | None = None) -> list[tuple[str, float, float, float | None]]:
    """``(policy, mean return, success rate, lin_vel term or None)`` of every policy/suite in an
    ``evaluate`` output folder: drawn as horizontal lines (e.g. the expert on the runs'
    evaluation seeds; the tracking line only where the folder has the metric). ``suite``
    keeps that suite's lines only (unknown → ``ValueError`` naming the suites there)."""
    path = folder / "results.json"
    if not path.is_file():
        raise FileNotFoundError(f"no results.json in {folder}")
    res = json.loads(path.read_text())["results"]
    if suite is not None:
        present = sorted({s for by_suite in res.values() for s in by_suite})
        if suite not in present:
            raise ValueError(f"--reference-suite {suite!r} is not in {path} (suites there: {', '.join(present)})")
        res = {pol: {suite: by_suite[suite]} for pol, by_suite in res.items() if suite in by_suite}
    return [(f"{pol} ({suite})", m["mean_return"], m["success_rate"], m.get("lin_vel_term"))
            for pol, by_suite in res.items() for suite, m in by_suite.items()]


def plot(runs: list[dict], path: str, references: list | None = None) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with_tracking = any(r["tracking"] is not None for r in runs)
    with_train = any(r["train"] is not None for r in runs)
    n_panels = 2 + with_tracking + with_train
    fig, axes = plt.subplots(1, n_panels, figsize=(5.4 * n_panels, 4))
    ax_r, ax_s = axes[0], axes[1]
    ax_v = axes[2] if with_tracking else None
    ax_t = axes[-1] if with_train else None
    for r in runs:
        line, = ax_r.plot(r["steps"], r["reward"], marker="o", label=r["name"])
        ax_r.fill_between(r["steps"], r["reward"] - r["reward_ci"], r["reward"] + r["reward_ci"], alpha=0.2)
        ax_s.plot(r["steps"], r["success"], marker="o", label=r["name"], color=line.get_color())
        ax_s.fill_between(r["steps"], r["success_ci"][:, 0], r["success_ci"][:, 1], alpha=0.15,
                          color=line.get_color())
        if r["tracking"] is not None:
            ax_v.plot(*r["tracking"], marker="o", label=r["name"], color=line.get_color())
        if r["train"] is not None:
            ax_t.plot(*r["train"], label=r["name"], color=line.get_color())
        if r["critic_warmup"] > 0:
            for ax in axes:
                ax.axvspan(0, r["critic_warmup"], color=line.get_color(), alpha=0.08,
                           label=f"{r['name']}: critic warm-up (actor frozen)" if ax is ax_r else None)
    for k, (name, ret, success, lin_vel_term) in enumerate(references or []):
        style = dict(color="k", linestyle=("--", ":", "-.")[k % 3], linewidth=1.2)
        ax_r.axhline(ret, label=name, **style)
        ax_s.axhline(success, label=name, **style)
        if ax_v is not None and lin_vel_term is not None and np.isfinite(lin_vel_term):
            ax_v.axhline(lin_vel_term, label=name, **style)
    ax_r.set_xlabel("env steps"); ax_r.set_ylabel("evaluation return (mean, 95 % CI)")
    ax_s.set_xlabel("env steps"); ax_s.set_ylabel("evaluation success rate (95 % CI)"); ax_s.set_ylim(-0.05, 1.05)
    if with_tracking:
        ax_v.set_xlabel("env steps"); ax_v.set_ylabel("evaluation velocity tracking (mean lin_vel term)")
    if with_train:
        ax_t.set_xlabel("env steps"); ax_t.set_ylabel("training return (last 100 episodes)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def band(xs: list[np.ndarray], ys: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(x, mean, low, high)`` of several runs' curves on the x values they share (every x of
    any run within the range all of them cover; linear interpolation between evaluations)."""
    lo, hi = max(x[0] for x in xs), min(x[-1] for x in xs)
    grid = np.unique(np.concatenate(xs))
    grid = grid[(grid >= lo) & (grid <= hi)]
    values = np.stack([np.interp(grid, x, y) for x, y in zip(xs, ys)])
    return grid, values.mean(axis=0), values.min(axis=0), values.max(axis=0)


def group_summary(label: str, runs: list[dict]) -> dict:
    """One learner over its seeds: the mean and low–high band of success and return against
    env steps (and core-hours where every run records them), and each run's last evaluation."""
    summary = {"label": label, "runs": [r["name"] for r in runs],
               "final_steps": [int(r["steps"][-1]) for r in runs],
               "final_success": [float(r["success"][-1]) for r in runs],
               "final_return": [float(r["reward"][-1]) for r in runs]}
    for key in ("success", "reward"):
        summary[f"{key}_by_steps"] = band([r["steps"].astype(float) for r in runs], [r[key] for r in runs])
        timed = [r for r in runs if r["core_hours"] is not None]
        summary[f"{key}_by_core_hours"] = (band([r["core_hours"] for r in timed], [r[key] for r in timed])
                                           if timed else None)
    summary["timed_runs"] = [r["name"] for r in runs if r["core_hours"] is not None]
    summary["untimed_runs"] = sorted(r["name"] for r in runs if r["core_hours"] is None)
    summary["each"] = [{"steps": r["steps"], "core_hours": r["core_hours"], "success": r["success"],
                        "reward": r["reward"]} for r in runs]
    return summary


def plot_groups(groups: list[dict], path: str, references: list | None = None) -> None:
    """Success and return against env steps and core-hours: each group's mean, its band."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    for g in groups:
        color = None
        for row, key in enumerate(("success", "reward")):
            for col, x_name in enumerate(("steps", "core_hours")):
                curve = g[f"{key}_by_{x_name}"]
                if curve is None:
                    continue
                ax = axes[row, col]
                n = len(g["runs"]) if x_name == "steps" else len(g["timed_runs"])
                line, = ax.plot(curve[0], curve[1], color=color, label=f"{g['label']} (mean of {n})")
                color = line.get_color()
                ax.fill_between(curve[0], curve[2], curve[3], color=color, alpha=0.2)
                for run in g["each"]:   # each seed thin, also beyond the range all of them cover
                    if run[x_name] is not None and n > 1:
                        ax.plot(run[x_name], run[key], color=color, linewidth=0.6, alpha=0.5)
    for k, (name, ret, success, _) in enumerate(references or []):
        style = dict(color="k", linestyle=("--", ":", "-.")[k % 3], linewidth=1.2)
        for col in range(2):
            axes[0, col].axhline(success, label=name, **style)
            axes[1, col].axhline(ret, label=name, **style)
    untimed = [f"{g['label']}: {', '.join(g['untimed_runs'])}" for g in groups if g["untimed_runs"]]
    if untimed:   # say why a line is missing rather than leave the panel silently short
        for ax in axes[:, 1]:
            ax.text(0.5, 0.5, "no core-hours recorded for\n" + "\n".join(untimed), transform=ax.transAxes,
                    ha="center", va="center", fontsize=8, color="0.35", wrap=True)
    for col, x_label in enumerate(("env steps", "core-hours (interpolated between recorded points)")):
        axes[0, col].set_ylabel("evaluation success rate (band: lowest–highest seed)")
        axes[0, col].set_ylim(-0.05, 1.05)
        axes[1, col].set_ylabel("evaluation return (band: lowest–highest seed)")
        axes[1, col].set_xlabel(x_label)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="*", help="run folders written by solostep train ppo|residual-ppo "
                                                "(or shipped baselines of them)")
    parser.add_argument("--group", nargs="+", action="append", default=[], metavar=("LABEL", "RUN"),
                        help="one learner over its training seeds: a label, then its run folders (repeatable); "
                             "draws the mean and the lowest–highest band instead of each run")
    parser.add_argument("--out", required=True, help="PNG path")
    parser.add_argument("--reference", action="append", default=[], metavar="DIR",
                        help="an evaluate --out folder drawn as horizontal lines (repeatable), e.g. "
                             "the expert on the runs' evaluation seeds")
    parser.add_argument("--reference-suite", default=None, metavar="SUITE",
                        help="draw only this suite's reference lines (default: every suite in the folders)")
    args = parser.parse_args(argv)
    if bool(args.runs) == bool(args.group):
        parser.error("give run folders or --group LABEL RUN ..., not both" if args.runs
                     else "give run folders or --group LABEL RUN ...")
    if any(len(g) < 2 for g in args.group):
        parser.error("--group needs a label and at least one run folder")
    try:
        runs = [load_run(Path(r)) for r in args.runs]
        groups = [group_summary(g[0], [load_run(Path(r)) for r in g[1:]]) for g in args.group]
        refs = [ref for d in args.reference for ref in load_reference(Path(d), args.reference_suite)]
    except (FileNotFoundError, ValueError) as exc:
        print(f"python -m train.curves: error: {exc}", file=sys.stderr)
        return 2
    if groups:
        for g in groups:
            if g["untimed_runs"]:
                print(f"warning: {', '.join(g['untimed_runs'])}: no core-hours recorded, left out of the core-hours panels",
                      file=sys.stderr)
        plot_groups(groups, args.out, refs)
        for g in groups:
            final = np.array(g["final_success"])
            print(f"{g['label']}: {len(final)} runs, last evaluation at {g['final_steps']} env steps: success "
                  f"mean {final.mean():.2f} (lowest {final.min():.2f}, highest {final.max():.2f}), return mean "
                  f"{np.mean(g['final_return']):.1f}")
        return 0
    plot(runs, args.out, refs)
    for r in runs:
        print(f"{r['name']}: steps {r['steps'].tolist()} success {np.round(r['success'], 2).tolist()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
