"""MPC speed: ``python -m benchmarks.bench_mpc [--json PATH]``.

All figures are measured in one run on problems recorded from closed-loop walks and
replayed through a fresh planner (so changes are compared on the same problems):

* the plain force MPC (heuristic planner) and one real-time iteration of the
  footstep-optimising MPC, walking at 0.3 m/s and trotting in place: median wall time of
  the whole ``solve`` call, median OSQP time (``solve_time + update_time``; the update
  holds the re-factorisation after an ``Ax`` update) and the median of their ratio;
* the footstep MPC's RTI on the same problems without its leg-reach rows
  (``MPCParams.reach=None``, formulation §12): what the bound costs;
* the converged SQP of the footstep MPC (``max_iterations=50``, warm-started as in the
  loop), at the loop's OSQP tolerances and at the cross-check's tight ones: median
  iterations, time and the fraction that converged;
* the footstep MPC's RTI with foothold regions (``docs/formulation.md`` §11) on the same
  walking problems: a world-fixed grid of 0.12 m square stones with 0.06 m gaps, the 7×7
  stones nearest the robot passed every cycle (the recorded walk was on flat ground, so its
  feet are not on the stones: the region rows and slacks are active, a demanding case).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from benchmarks.common import bench_parser, write_json
from benchmarks.mpc_replay import record_problems, replay
from mpc.footstep_mpc import FootstepMPC
from mpc.regions import polygon_halfspaces

STONE_SIZE, STONE_GAP = 0.12, 0.06


def stone_regions(center, n: int = 3, size: float = STONE_SIZE, gap: float = STONE_GAP) -> list:
    """(A, b) of the (2n+1)² stones of a world-fixed square grid nearest ``center`` (xy)."""
    pitch = size + gap
    c0 = np.round(np.asarray(center, dtype=float)[:2] / pitch) * pitch
    i, j = np.meshgrid(np.arange(-n, n + 1), np.arange(-n, n + 1), indexing="ij")
    corners = 0.5 * size * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]])
    return [polygon_halfspaces(c0 + pitch * np.array([a, b]) + corners) for a, b in zip(i.ravel(), j.ravel())]


def converged_sqp(params, calls, sample: int = 40, max_iterations: int = 50) -> dict:
    """SQP to convergence on the last ``sample`` recorded problems (the earlier ones are
    solved by RTI to warm the planner up as in the loop)."""
    mpc = FootstepMPC(replace(params, sqp_fallback=False))   # time the iterate, not the fallback
    iters, wall, conv = [], [], []
    for j, kwargs in enumerate(calls):
        record = j >= len(calls) - sample
        plan = mpc.solve(**{**kwargs, "max_iterations": max_iterations if record else 1})
        if record:
            iters.append(plan.iterations)
            wall.append(plan.wall_time)
            conv.append(plan.converged)
    return {"sqp_iterations_median": float(np.median(iters)), "sqp_wall_ms_median": float(np.median(wall) * 1e3),
            "sqp_converged_fraction": float(np.mean(conv))}


def run(duration: float = 3.0) -> dict:
    results = {}
    for planner, label in (("heuristic", "force MPC"), ("mpc", "footstep MPC (RTI)")):
        for command, where in (((0.3, 0.0, 0.0), "walking 0.3 m/s"), ((0.0, 0.0, 0.0), "in place")):
            params, calls = record_problems(planner, command, duration)
            results[f"{label}, {where}"] = replay(params, calls)
            if planner == "mpc":
                # the same problems without the leg-reach rows (formulation §12): their cost
                results[f"{label} without reach, {where}"] = replay(params, calls, reach=None)
            if planner == "mpc" and where.startswith("walking"):
                stones = [dict(kw, regions=stone_regions(kw["x0"])) for kw in calls]
                results[f"footstep MPC RTI with regions ({STONE_SIZE:g} m stones, {STONE_GAP:g} m gaps), {where}"] = \
                    replay(params, stones)
                # loop tolerances: OSQP's eps_rel leaves noise of its size in the iterate
                results[f"footstep MPC converged SQP (loop eps_rel {params.eps_rel:g}, sqp_tol 1e-4), "
                        "walking 0.3 m/s"] = converged_sqp(replace(params, sqp_tol=1e-4), calls)
                # the cross-check's tolerances
                results["footstep MPC converged SQP (eps 1e-8, polished, sqp_tol 1e-6), walking 0.3 m/s"] = \
                    converged_sqp(replace(params, eps_abs=1e-8, eps_rel=1e-8, polishing=True, sqp_tol=1e-6,
                                                 max_osqp_iter=20000), calls)
    return results


def main(argv=None) -> dict:
    parser = bench_parser(__doc__)
    parser.add_argument("--duration", type=float, default=3.0, help="simulated seconds recorded per walk")
    args = parser.parse_args(argv)
    res = run(args.duration)
    print("| problem | whole call (ms, median) | OSQP (ms, median) | whole / OSQP (median) | ADMM iters | failures |")
    print("|---|---|---|---|---|---|")
    for name, r in res.items():
        if "wall_ms" in r:
            print(f"| {name} | {r['wall_ms']:.3f} | {r['osqp_ms']:.3f} | {r['ratio']:.2f} | "
                  f"{r['osqp_iterations']:.0f} | {r['failures']} |")
    for name, r in res.items():
        if "region_flagged_fraction" in r:
            print(f"\n{name}: {100 * r['region_flagged_fraction']:.0f}% of the plans flagged (region slack > 1 mm)")
    for name, r in res.items():
        if "sqp_iterations_median" in r:
            print(f"\n{name}: median {r['sqp_iterations_median']:.0f} SQP iterations, "
                  f"{r['sqp_wall_ms_median']:.2f} ms, converged {100 * r['sqp_converged_fraction']:.0f}%")
    return write_json(res, args.json)


if __name__ == "__main__":
    main()
