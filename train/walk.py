"""Simulate the Solo-12 walking controller headless (or in the GUI) and report its metrics.

Example::

    solostep walk --planner mpc --command 0.3,0,0 --duration 20 --plot walk.png --json walk.json
    solostep walk --terrain stones --terrain-difficulty 0.2 --terrain-seed 3 --plot stones.png
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys

from envs.controller import PLANNERS
from envs.terrain import KINDS, make_terrain
from envs.walking import run_walk, scenario_walk_kwargs

from .checks import check_choice, check_number, check_seeds
from .cli import run_module
from .plots import plot_walk
from .suites import suite_scenario

logger = logging.getLogger(__name__)


def _triple(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers, got {text!r}")
    try:
        return tuple(float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers, got {text!r}") from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--planner", choices=PLANNERS, default="heuristic",
                        help="footstep planner: heuristic (Raibert + force MPC) or mpc (footstep-optimising MPC)")
    parser.add_argument("--command", type=_triple, default=(0.3, 0.0, 0.0), metavar="VX,VY,WZ",
                        help="velocity command in the yaw frame (m/s, m/s, rad/s); default 0.3,0,0")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="simulated seconds (default 10, or the scenario's episode length)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the initial perturbation (default 0)")
    parser.add_argument("--friction", type=float, default=0.8, metavar="MU", help="ground friction (default 0.8)")
    parser.add_argument("--push", type=_triple, action="append", default=[], metavar="T,IX,IY",
                        help="impulse (N·s) on the base at time T; repeatable")
    parser.add_argument("--gait", default="trot", help="gait: trot, pace, bound, walk, static (default trot)")
    parser.add_argument("--collision", choices=("lean", "mesh"), default="lean",
                        help="collision model: lean primitives (default) or the stock meshes")
    parser.add_argument("--gui", action="store_true", help="show the PyBullet GUI")
    parser.add_argument("--plot", metavar="PNG", help="write velocities and a top view of footholds")
    parser.add_argument("--json", metavar="PATH", help="write the summary as JSON")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--scenario", metavar="SUITE:SEED", default=None,
                        help="replay the env scenario of that evaluation episode (command, command changes, "
                             "friction, added mass, pushes, joint noise, terrain; duration = the episode's unless "
                             "--duration is given); overrides --command/--friction/--push")
    parser.add_argument("--terrain", default="flat", metavar="KIND",
                        help="ground: flat (default), stones or gaps (envs/terrain.py); the robot starts on its "
                             "platform, a foot in a pit is a fall")
    parser.add_argument("--terrain-difficulty", type=float, default=0.5, metavar="D",
                        help="terrain difficulty in [0, 1] (default 0.5; ignored on flat)")
    parser.add_argument("--terrain-seed", type=int, default=None, metavar="S",
                        help="seed of the terrain layout (default --seed)")


def check_output_path(option: str, path: str) -> None:
    """Refuse before a run an output path it could not write at the end."""
    folder = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise ValueError(f"{option} {path!r} is a folder, expected a file path")
    if not os.path.isdir(folder):
        raise ValueError(f"{option} {path!r}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK) or (os.path.exists(path) and not os.access(path, os.W_OK)):
        raise ValueError(f"{option} {path!r}: not writable")


def check_display() -> None:
    """``--gui`` on Linux needs an X display (PyBullet's GUI is an X window)."""
    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        raise ValueError("--gui needs a display: DISPLAY is not set (run headless without --gui)")


def make_walk_terrain(kind: str, difficulty: float, seed: int):
    """The terrain of ``--terrain``/``--terrain-difficulty``/``--terrain-seed`` (``None`` for
    flat); bad values → ``ValueError`` naming the option."""
    check_choice("--terrain", kind, KINDS)
    if kind == "flat":
        return None
    check_number("--terrain-difficulty", difficulty, 0.0, 1.0)
    check_number("--terrain-seed", seed, 0)
    return make_terrain(kind, difficulty, seed)


def run(args: argparse.Namespace) -> int:
    check_seeds("--seed", args.seed)
    for option, path in (("--json", args.json), ("--plot", args.plot)):
        if path:
            check_output_path(option, path)
    if args.gui:
        check_display()
    terrain = make_walk_terrain(args.terrain, args.terrain_difficulty,
                                args.seed if args.terrain_seed is None else args.terrain_seed)
    kwargs = {"command": args.command, "friction": args.friction, "pushes": args.push, "terrain": terrain}
    duration = args.duration
    if args.scenario:
        if args.terrain != "flat":
            raise ValueError("--terrain: a --scenario brings its own terrain (the suite's), leave --terrain out")
        scenario, seconds = suite_scenario(args.scenario)
        kwargs = scenario_walk_kwargs(scenario)
        duration = seconds if duration is None else duration
        # A shorter --duration replays the scenario's beginning: drop its later events.
        kwargs["pushes"] = tuple(p for p in kwargs["pushes"] if p[0] < duration)
        kwargs["command_changes"] = tuple(c for c in kwargs["command_changes"] if c[0] < duration)
        logger.info(f"scenario {args.scenario}: command {tuple(round(c, 3) for c in scenario['command'])}, "
              f"{len(scenario['command_changes'])} command changes, {len(scenario['pushes'])} pushes, "
              f"friction {scenario['friction']:.3f}, added mass {scenario['added_mass']:.3f} kg"
              + (f", terrain {scenario['terrain']} (difficulty {scenario['terrain_difficulty']:.3f}, "
                 f"seed {scenario['terrain_seed']})" if scenario.get("terrain") else ""))
    # run_walk checks the command, duration, friction and pushes before it simulates
    result = run_walk(planner=args.planner, duration=10.0 if duration is None else duration,
                      seed=args.seed, gui=args.gui, collision=args.collision, gait=args.gait,
                      progress=not args.quiet, **kwargs)
    summary = result.summary
    _print_summary(summary)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(summary, fh, indent=2)
    if args.plot:
        plot_walk(result, args.plot)
        print(f"plot written to {args.plot}")
    return 0


def _print_summary(s: dict) -> None:
    fmt = lambda v: "-" if v is None else (f"{v:.4f}" if isinstance(v, float) else str(v))  # noqa: E731
    status = f"FELL at {s['fall_time']:.2f} s ({s['fall_cause']})" if s["fell"] else "no fall"
    print(f"{s['planner']} planner, command {tuple(s['command'])}, {s['duration']:.1f} s: {status}")
    if s.get("terrain"):
        t = s["terrain"]
        print(f"  terrain {t['kind']}, difficulty {t['difficulty']:g}, seed {t['seed']}")
    print(f"  rmse (period-averaged, last half): vx {fmt(s['vx_rmse'])} m/s, vy {fmt(s['vy_rmse'])} m/s, "
          f"wz {fmt(s['wz_rmse'])} rad/s")
    if s["mean_velocity"] is not None:
        print("  mean velocity: " + ", ".join(f"{v:+.3f}" for v in s["mean_velocity"]))
    print(f"  MPC: median {fmt(s['mpc_solve_ms_median'])} ms per cycle ({fmt(s['mpc_osqp_ms_median'])} ms in OSQP), "
          f"{s['mpc_failures']} failures / {s['mpc_solves']} solves")
    print(f"  real-time factor {s['realtime_factor']:.2f} ({s['wall_s']:.1f} s wall)")


def main(argv: list[str] | None = None) -> int:
    return run_module("train.walk", argv)


if __name__ == "__main__":
    sys.exit(main())
