"""Training curves of PPO runs: evaluation reward and success rate vs env steps.

``python -m train.curves out/residual_ppo out/ppo --out docs/ppo_curves.png`` reads each
run's ``eval/evaluations.npz`` (SB3 ``EvalCallback``: rewards and lengths of the fixed
seeded evaluation episodes) and ``config.json``; an episode counts as a success when it
lasts the env's full number of decisions (no fall).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def load_run(run: Path) -> dict:
    """Evaluation curves of one run folder."""
    npz = run / "eval" / "evaluations.npz"
    if not npz.exists():
        raise FileNotFoundError(f"no evaluations in {run} (expected {npz})")
    data = np.load(npz)
    lengths = data["ep_lengths"]
    full = lengths.max() if lengths.size else 0
    config = run / "config.json"
    if config.exists():
        cfg = json.loads(config.read_text())
        full = int(cfg.get("max_decisions", full)) or full
    return {"name": run.name, "steps": data["timesteps"], "reward": data["results"].mean(axis=1),
            "reward_std": data["results"].std(axis=1), "success": (lengths >= full).mean(axis=1)}


def plot(runs: list[dict], path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_r, ax_s) = plt.subplots(1, 2, figsize=(11, 4))
    for r in runs:
        ax_r.plot(r["steps"], r["reward"], marker="o", label=r["name"])
        ax_r.fill_between(r["steps"], r["reward"] - r["reward_std"], r["reward"] + r["reward_std"], alpha=0.2)
        ax_s.plot(r["steps"], r["success"], marker="o", label=r["name"])
    ax_r.set_xlabel("env steps"); ax_r.set_ylabel("evaluation return (mean ± std)")
    ax_s.set_xlabel("env steps"); ax_s.set_ylabel("evaluation success rate"); ax_s.set_ylim(-0.05, 1.05)
    for ax in (ax_r, ax_s):
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="run folders written by solostep train ppo|residual-ppo")
    parser.add_argument("--out", required=True, help="PNG path")
    args = parser.parse_args(argv)
    try:
        runs = [load_run(Path(r)) for r in args.runs]
    except FileNotFoundError as exc:
        print(f"python -m train.curves: error: {exc}", file=sys.stderr)
        return 2
    plot(runs, args.out)
    for r in runs:
        print(f"{r['name']}: steps {r['steps'].tolist()} success {np.round(r['success'], 2).tolist()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
