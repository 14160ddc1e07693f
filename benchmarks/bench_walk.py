"""Walking throughput: ``python -m benchmarks.bench_walk [--json PATH]``.

Simulated seconds per wall second of the whole controller (simulator + pinocchio + MPC +
swing + low-level control, lean collision model by default) against bare
``stepSimulation`` of the standing stock URDF (mesh collisions, held by PyBullet's own
position motors), measured alternately in the same run; medians and their ratio.
"""

from __future__ import annotations

import argparse
import json
import statistics

from benchmarks.bench_sim import bare_stepping_rtf
from envs.walking import run_walk


def run(repeats: int = 3, seconds: float = 10.0, collision: str = "lean") -> dict:
    res = {}
    base = []
    walks = {("heuristic", 0.3): [], ("heuristic", 0.0): [], ("mpc", 0.3): [], ("mpc", 0.0): []}
    for _ in range(repeats):
        base.append(bare_stepping_rtf("mesh", seconds=2.0, repeats=1))
        for (planner, vx), out in walks.items():
            out.append(run_walk(planner=planner, command=(vx, 0.0, 0.0), duration=seconds,
                                collision=collision).summary["realtime_factor"])
    res["bare_stepping_mesh_rtf"] = statistics.median(base)
    for (planner, vx), out in walks.items():
        rtf = statistics.median(out)
        res[f"{planner} vx={vx}"] = {"rtf": rtf, "ratio_vs_bare": rtf / res["bare_stepping_mesh_rtf"]}
    return res


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=10.0,
                        help="simulated seconds per walk (long enough to amortise the 16 OSQP setups)")
    parser.add_argument("--collision", default="lean", choices=["lean", "mesh"])
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    res = run(args.repeats, args.seconds, args.collision)
    print(f"bare stepSimulation, stock mesh URDF, standing: {res['bare_stepping_mesh_rtf']:.2f}x real time (median)")
    print("| controller | real-time factor (median) | ratio vs bare stepping |\n|---|---|---|")
    for name, r in res.items():
        if isinstance(r, dict):
            print(f"| {name} ({args.collision}) | {r['rtf']:.2f} | {r['ratio_vs_bare']:.2f} |")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=2)
    return res


if __name__ == "__main__":
    main()
