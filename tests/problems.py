"""Random footstep-MPC problems shared by the MPC test modules (no simulation)."""

from __future__ import annotations

import numpy as np

from mpc.gait import make_gait, roll_gait
from mpc.references import build_reference


def random_problem(rng_seed: int, rolls: int, freeze: bool, gait_name: str = "trot",
                   double_support: bool = False) -> dict:
    """A random problem around a random command.

    Command ``vx ∈ ±0.6, vy ∈ ±0.3, wz ∈ ±0.6``; random start pose and yaw; ``x0`` = the
    reference start perturbed (position 3 mm, rpy 0.02 rad, velocity 0.1 m/s, ω 0.2 rad/s,
    all σ); feet = shoulders ± 2 cm (uniform); ``feet_last`` = feet ± 2 cm when ``freeze``.

    :param rng_seed: seed of the numpy generator that draws everything.
    :param rolls: how many nodes the 16-node gait is rolled (its phase).
    :param freeze: give ``feet_last`` (the freeze of the last landings is active).
    :param gait_name: :func:`mpc.gait.make_gait` name (default trot).
    :param double_support: :func:`mpc.gait.make_gait`'s option.
    :returns: the keyword arguments of :meth:`mpc.FootstepMPC.solve` but ``footholds``.
    """
    rng = np.random.default_rng(rng_seed)
    command = (rng.uniform(-0.6, 0.6), rng.uniform(-0.3, 0.3), rng.uniform(-0.6, 0.6))
    gait = make_gait(gait_name, n_nodes=16, double_support=double_support)
    for _ in range(int(rolls)):
        gait = roll_gait(gait)
    p0 = np.array([rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0), 0.216])
    x_ref, shoulders = build_reference(p0, rng.uniform(-np.pi, np.pi), command)
    x0 = x_ref[0].copy()
    x0[0:3] += rng.normal(0.0, 0.003, 3)
    x0[3:6] += rng.normal(0.0, 0.02, 3)
    x0[6:9] += rng.normal(0.0, 0.1, 3)
    x0[9:12] += rng.normal(0.0, 0.2, 3)
    feet = shoulders[0] + rng.uniform(-0.02, 0.02, (4, 2))
    feet_last = feet + rng.uniform(-0.02, 0.02, (4, 2)) if freeze else None
    return dict(x0=x0, feet=feet, gait=gait, x_ref=x_ref, shoulders=shoulders, feet_last=feet_last)
