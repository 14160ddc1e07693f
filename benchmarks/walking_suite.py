"""Acceptance measurements of the walking controllers (not timed tests).

Each subcommand runs seeded closed-loop walks in parallel worker processes and prints a
Markdown table (and writes JSON with ``--json``):

* ``commands``  — the six tracking commands of the foundation issue, 20 s each;
* ``stand``     — standing 10 s (static gait: drift) and trotting in place 20 s;
* ``fastest``   — the fastest forward command meeting the bounds (0.1 m/s steps to 1.2);
* ``pushes``    — lateral pushes while trotting in place at 4 gait phases, 0.25 N·s steps;
* ``push-grid`` — 0.5–4.0 N·s pushes, 8 directions, 4 phases, in place and at 0.3 m/s
  (``--magnitudes``, ``--speeds`` select a slice);
* ``collision`` — the six commands with the lean and the mesh collision model;
* ``replay``    — env scenarios (``--suite``, ``--episodes`` seeds from ``--seed``) replayed in
  ``walk`` (:func:`train.suites.suite_scenario`): success per planner, the same seeds that
  ``solostep evaluate --seed`` runs in the env.

Example: ``python -m benchmarks.walking_suite commands --planner heuristic mpc``.

``--force-cost`` (default ``shared``) is the cost of the heuristic planner's force MPC:
``shared`` is the env's choice, the footstep MPC's cost with the footholds fixed, so that the
two planners differ only in their footholds; ``plain`` is the force MPC's own weights
(``envs.controller.FORCE_PLANNER_W_STATE``), what ``solostep walk --planner heuristic`` runs.
The ``mpc`` planner plans forces and footholds in one problem either way.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import sys
import time

import numpy as np

from envs import walking         # the module, so that its run_walk can be replaced in tests
from envs.controller import ControllerConfig
from train.stats import wilson
from train.suites import suite_scenario

from .common import bench_parser, write_json

SIX_COMMANDS = [(0.3, 0.0, 0.0), (0.6, 0.0, 0.0), (-0.2, 0.0, 0.0), (0.0, 0.3, 0.0),
                (0.0, 0.0, 0.6), (0.4, 0.2, 0.4)]
BOUNDS = {"vx_rmse": 0.02, "vy_rmse": 0.02, "wz_rmse": 0.05}
GAIT_PERIOD = 0.32
PUSH_TIME = 3.0   # s into the run: well after the 1 s command ramp


def _walk(job: dict) -> dict:
    job = dict(job)
    if job.pop("force_cost", "plain") == "shared":
        job["config"] = ControllerConfig(force_params=None)
    t0 = time.perf_counter()
    summary = walking.run_walk(**job).summary
    summary["job_wall_s"] = time.perf_counter() - t0
    return summary


def _run_jobs(jobs: list[dict], args) -> list[dict]:
    """The walks of ``jobs`` on ``args.workers`` processes, with ``args.force_cost``."""
    from tqdm import tqdm

    jobs = [{"force_cost": args.force_cost, **job} for job in jobs]
    ctx = mp.get_context("spawn")
    with ctx.Pool(args.workers) as pool:
        return list(tqdm(pool.imap(_walk, jobs), total=len(jobs), desc="walks", unit="run"))


def meets_bounds(summary: dict) -> bool:
    return (not summary["fell"]) and all(summary[k] is not None and summary[k] <= v for k, v in BOUNDS.items())


def _table(rows: list[dict], columns: list[str]) -> str:
    head = "| " + " | ".join(columns) + " |\n|" + "---|" * len(columns) + "\n"
    fmt = lambda v: f"{v:.4f}" if isinstance(v, float) else str(v)  # noqa: E731
    return head + "\n".join("| " + " | ".join(fmt(r.get(c)) for c in columns) + " |" for r in rows)


def cmd_commands(args) -> list[dict]:
    jobs = [dict(planner=p, command=c, duration=args.duration, seed=args.seed, collision=args.collision)
            for p in args.planner for c in SIX_COMMANDS]
    rows = _run_jobs(jobs, args)
    for r in rows:
        r["meets_bounds"] = meets_bounds(r)
    print(_table(rows, ["planner", "command", "fell", "vx_rmse", "vy_rmse", "wz_rmse", "mean_velocity",
                        "mpc_solve_ms_median", "mpc_failures", "realtime_factor", "meets_bounds"]))
    return rows


def cmd_collision(args) -> list[dict]:
    jobs = [dict(planner=p, command=c, duration=args.duration, seed=args.seed, collision=col)
            for p in args.planner for col in ("lean", "mesh") for c in SIX_COMMANDS]
    rows = _run_jobs(jobs, args)
    for r in rows:
        r["meets_bounds"] = meets_bounds(r)
    print(_table(rows, ["planner", "collision", "command", "fell", "vx_rmse", "vy_rmse", "wz_rmse",
                        "realtime_factor", "meets_bounds"]))
    return rows


def cmd_stand(args) -> list[dict]:
    jobs = []
    for p in args.planner:
        jobs.append(dict(planner=p, command=(0, 0, 0), duration=10.0, seed=args.seed, gait="static"))
        jobs.append(dict(planner=p, command=(0, 0, 0), duration=20.0, seed=args.seed, gait="trot"))
    rows = _run_jobs(jobs, args)
    print(_table(rows, ["planner", "gait", "duration", "fell", "base_drift", "vx_rmse", "vy_rmse", "wz_rmse"]))
    return rows


def cmd_fastest(args) -> list[dict]:
    speeds = np.round(np.arange(0.1, 1.2001, 0.1), 2)
    jobs = [dict(planner=p, command=(float(v), 0.0, 0.0), duration=args.duration, seed=args.seed)
            for p in args.planner for v in speeds]
    rows = _run_jobs(jobs, args)
    out = []
    for p in args.planner:
        mine = [r for r in rows if r["planner"] == p]
        ok = [r["command"][0] for r in mine if meets_bounds(r)]
        # fastest command such that it and every slower one meet the bounds
        fastest = 0.0
        for r in mine:
            if not meets_bounds(r):
                break
            fastest = r["command"][0]
        out.append({"planner": p, "fastest_all_below": fastest, "fastest_any": max(ok) if ok else None,
                    "per_speed": {r["command"][0]: (meets_bounds(r), r["vx_rmse"], r["fell"]) for r in mine}})
    print(_table(rows, ["planner", "command", "fell", "vx_rmse", "vy_rmse", "wz_rmse"]))
    print(_table(out, ["planner", "fastest_all_below", "fastest_any"]))
    return out


def _push_jobs(planner, magnitudes, directions, phases, speeds, seed, duration):
    jobs = []
    for v in speeds:
        for mag in magnitudes:
            for d in directions:
                for ph in phases:
                    t = PUSH_TIME + ph * GAIT_PERIOD
                    jobs.append(dict(planner=planner, command=(v, 0.0, 0.0), duration=duration, seed=seed,
                                     pushes=[(t, mag * math.cos(d), mag * math.sin(d))]))
    return jobs


def cmd_pushes(args) -> list[dict]:
    """Largest lateral impulse recovered at every one of 4 gait phases (trot in place)."""
    mags = np.round(np.arange(0.25, 4.001, 0.25), 2)
    phases = [0.0, 0.25, 0.5, 0.75]
    out = []
    for p in args.planner:
        jobs = _push_jobs(p, mags, [math.pi / 2, -math.pi / 2], phases, [0.0], args.seed, 6.0)
        rows = _run_jobs(jobs, args)
        ok = np.array([not r["fell"] for r in rows]).reshape(len(mags), 2, len(phases))
        all_ok = ok.all(axis=(1, 2))
        largest = 0.0
        for m, good in zip(mags, all_ok):
            if not good:
                break
            largest = float(m)
        per_phase = {f"{ph:.2f}": float(max([m for m, g in zip(mags, ok[:, :, j].all(axis=1)) if g], default=0.0))
                     for j, ph in enumerate(phases)}
        out.append({"planner": p, "largest_recovered_at_every_phase": largest, "per_phase_max": per_phase})
    print(_table(out, ["planner", "largest_recovered_at_every_phase", "per_phase_max"]))
    return out


def cmd_push_grid(args) -> list[dict]:
    """Success rate over 0.5–4.0 N·s, 8 directions, 4 phases, in place and at 0.3 m/s."""
    mags = args.magnitudes
    speeds = args.speeds
    dirs = [k * math.pi / 4 for k in range(8)]
    phases = [0.0, 0.25, 0.5, 0.75]
    out = []
    for p in args.planner:
        jobs = _push_jobs(p, mags, dirs, phases, speeds, args.seed, 6.0)
        rows = _run_jobs(jobs, args)
        ok = np.array([not r["fell"] for r in rows]).reshape(len(speeds), len(mags), len(dirs), len(phases))
        row = {"planner": p, "success_rate": float(ok.mean()), "n": int(ok.size)}
        for j, v in enumerate(speeds):
            row["in_place" if v == 0.0 else f"at_{v:g}"] = float(ok[j].mean())
        for j, m in enumerate(mags):
            row[f"{m:.1f}Ns"] = float(ok[:, j].mean())
        out.append(row)
    cols = ["planner", "success_rate", "n"] + ["in_place" if v == 0.0 else f"at_{v:g}" for v in speeds] \
        + [f"{m:.1f}Ns" for m in mags]
    print(_table(out, cols))
    return out


def cmd_replay(args) -> list[dict]:
    """Success of each planner in ``walk`` on the env scenarios of ``--suite``."""
    seeds = list(range(args.seed, args.seed + args.episodes))
    scenarios = [suite_scenario(f"{args.suite}:{s}") for s in seeds]
    out = []
    for p in args.planner:
        jobs = [dict(planner=p, duration=seconds, **walking.scenario_walk_kwargs(sc)) for sc, seconds in scenarios]
        rows = _run_jobs(jobs, args)
        ok = [not r["fell"] for r in rows]
        k, n = int(sum(ok)), len(ok)
        out.append({"planner": p, "suite": args.suite, "success_rate": k / n, "ci95": wilson(k, n), "n": n,
                    "seeds": [seeds[0], seeds[-1]], "fell_seeds": [s for s, good in zip(seeds, ok) if not good]})
    print(_table(out, ["planner", "suite", "success_rate", "ci95", "n", "seeds", "fell_seeds"]))
    return out


COMMANDS = {"commands": cmd_commands, "stand": cmd_stand, "fastest": cmd_fastest, "pushes": cmd_pushes,
            "push-grid": cmd_push_grid, "collision": cmd_collision, "replay": cmd_replay}


def build_parser():
    parser = bench_parser(__doc__)
    parser.add_argument("what", choices=sorted(COMMANDS))
    parser.add_argument("--planner", nargs="+", default=["heuristic", "mpc"], choices=["heuristic", "mpc"])
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--collision", default="lean", choices=["lean", "mesh"])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--force-cost", default="shared", choices=["shared", "plain"],
                        help="the heuristic planner's force-MPC cost (default shared: the env's, see above)")
    parser.add_argument("--magnitudes", type=float, nargs="+", default=[0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0],
                        help="push-grid: impulses (N·s; default 0.5 to 4.0 in 0.5 steps)")
    parser.add_argument("--speeds", type=float, nargs="+", default=[0.0, 0.3],
                        help="push-grid: forward speeds (m/s) of the walks pushed")
    parser.add_argument("--suite", default="flat", help="replay: the env suite of the scenarios")
    parser.add_argument("--episodes", type=int, default=100, help="replay: scenarios (seeds from --seed)")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    write_json(COMMANDS[args.what](args), args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
