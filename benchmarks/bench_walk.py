"""Walking throughput: ``python -m benchmarks.bench_walk [--json PATH]``.

Simulated seconds per wall second of the whole controller (simulator + pinocchio + MPC +
swing + low-level control, lean collision model by default) against bare
``stepSimulation`` of the standing stock URDF (mesh collisions, held by PyBullet's own
position motors), measured alternately in the same run; medians and their ratios.

Two baselines: the stock URDF on pybullet_data's ``plane.urdf`` (the reference of the
issues, ≈ 5–6× real time here) and the same URDF on this package's infinite plane (≈ 8×,
a harsher bar: the controller walks on that plane).
"""

from __future__ import annotations

import statistics

from benchmarks.bench_sim import BASELINES, bare_baselines
from benchmarks.common import bench_parser, write_json
from envs.walking import run_walk


def run(repeats: int = 3, seconds: float = 10.0, collision: str = "lean") -> dict:
    res = {}
    base = {g: [] for g in BASELINES}
    walks = {("heuristic", 0.3): [], ("heuristic", 0.0): [], ("mpc", 0.3): [], ("mpc", 0.0): []}
    for _ in range(repeats):
        for ground, rtf in bare_baselines().items():
            base[ground].append(rtf)
        for (planner, vx), out in walks.items():
            out.append(run_walk(planner=planner, command=(vx, 0.0, 0.0), duration=seconds,
                                collision=collision).summary["realtime_factor"])
    for ground, out in base.items():
        res[f"bare_stepping_{ground}_rtf"] = statistics.median(out)
    for (planner, vx), out in walks.items():
        rtf = statistics.median(out)
        res[f"{planner} vx={vx}"] = {"rtf": rtf, **{
            f"ratio_vs_{g}": rtf / res[f"bare_stepping_{g}_rtf"] for g in BASELINES}}
    return res


def main(argv=None) -> dict:
    parser = bench_parser(__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=10.0,
                        help="simulated seconds per walk (long enough to amortise the 16 OSQP setups)")
    parser.add_argument("--collision", default="lean", choices=["lean", "mesh"])
    args = parser.parse_args(argv)
    res = run(args.repeats, args.seconds, args.collision)
    for g, label in BASELINES.items():
        print(f"bare stepSimulation, {label}, standing: {res[f'bare_stepping_{g}_rtf']:.2f}x real time (median)")
    print("| controller | real-time factor (median) | ratio vs stock | ratio vs infinite plane |\n|---|---|---|---|")
    for name, r in res.items():
        if isinstance(r, dict):
            print(f"| {name} ({args.collision}) | {r['rtf']:.2f} | {r['ratio_vs_stock']:.2f} | {r['ratio_vs_plane']:.2f} |")
    return write_json(res, args.json)


if __name__ == "__main__":
    main()
