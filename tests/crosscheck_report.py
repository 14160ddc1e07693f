"""Agreement of the SQP/OSQP footstep MPC with the crocoddyl oracle (docs/formulation.md §9):
``python -m tests.crosscheck_report`` prints the worst case over the problems of
``tests/test_mpc_crosscheck.py`` as a Markdown table (needs the ``test`` extra: crocoddyl)."""

import numpy as np

from tests.test_mpc_crosscheck import N_TROT, PARAMS_TIGHT, compare, random_problem


def main() -> None:
    groups = {
        f"{N_TROT} random trot": [compare(random_problem(s, "trot")) for s in range(N_TROT)],
        "2 trot with double support": [compare(random_problem(s, "trot", double_support=True)) for s in (0, 1)],
        "2 walk": [compare(random_problem(s, "walk", freeze=True), 100, PARAMS_TIGHT) for s in (0, 4)],
        "2 bound": [compare(random_problem(s, "bound", freeze=f), 500, PARAMS_TIGHT) for s, f in ((3, True), (0, False))],
        "1 pace": [compare(random_problem(1, "pace", freeze=True), 200, PARAMS_TIGHT)],
    }
    print("| problems | total cost (rel.) | footholds (mm) | first forces (N) | SQP iterations |")
    print("|---|---|---|---|---|")
    for name, rows in groups.items():
        it = [r["sqp_iterations"] for r in rows]
        print(f"| {name} | {max(r['rel_cost'] for r in rows):.1e} | {max(r['foothold_mm'] for r in rows):.1e} | "
              f"{max(r['force0_N'] for r in rows):.1e} | {min(it)}–{max(it)} (median {int(np.median(it))}) |")


if __name__ == "__main__":
    main()
