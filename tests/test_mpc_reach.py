"""The leg-reach bound of the footstep MPC (``MPCParams.reach``, ``docs/formulation.md``
"Leg reach"): landed feet stay in a box around their hip at every node of their planned
stance."""

from __future__ import annotations

import numpy as np
import pytest

from mpc.footstep_mpc import FootstepMPC
from mpc.gait import make_gait, roll_gait
from mpc.params import MPCParams
from mpc.references import build_reference

TROT = make_gait("trot")
P0 = np.array([0.0, 0.0, 0.216])
#: The standing feet relative to the CoM (yaw frame), as the controller sets them.
CENTER = ((0.1946, 0.147), (0.1946, -0.147), (-0.1946, 0.147), (-0.1946, -0.147))
TIGHT = dict(eps_abs=1e-8, eps_rel=1e-8, polishing=True, max_osqp_iter=100_000, friction="constraint")


def pushed_problem(v=(1.2, 0.8, 0.0), yaw=0.4, gait=TROT):
    """Standing reference, the robot moving at ``v`` (1.44 m/s: a 3.6 N·s push on 2.5 kg)."""
    x_ref, shoulders = build_reference(P0, yaw, (0.0, 0.0, 0.0))
    x0 = x_ref[0].copy()
    x0[6:9] = v
    return dict(x0=x0, feet=shoulders[0].copy(), gait=np.asarray(gait), x_ref=x_ref, shoulders=shoulders)


def solve(params, prob, iterations=10, mpc=None):
    mpc = mpc or FootstepMPC(params)
    return mpc.solve(prob["x0"], prob["feet"], prob["gait"], prob["x_ref"], prob["shoulders"],
                     max_iterations=iterations)


def box_excess(plan, prob, reach):
    """Largest distance (m) by which a landed foot leaves its box over its stance nodes
    (``reach = (rx, r_out, r_in)`` about the standing foot, in the reference's yaw frame)."""
    rx, r_out, r_in = reach
    yaw = prob["x_ref"][:, 5]
    last = -np.ones((plan.contacts.shape[0], 4), dtype=int)
    for s, k in enumerate(plan.step_nodes):
        last[k:, plan.landing[s]] = s
    worst = -np.inf
    for k in range(plan.contacts.shape[0]):
        for i in range(4):
            if plan.contacts[k, i] and last[k, i] >= 0:
                d = plan.feet_per_node[k, i] - plan.states[k, :2]
                c, s_ = np.cos(yaw[k]), np.sin(yaw[k])
                e = np.array([c * d[0] + s_ * d[1], -s_ * d[0] + c * d[1]]) - CENTER[i]
                outward = e[1] * np.sign(CENTER[i][1])
                worst = max(worst, abs(e[0]) - rx, outward - r_out, -outward - r_in)
    return worst


@pytest.mark.parametrize("phase", range(0, 16, 3))
def test_pushed_plan_keeps_landed_feet_within_reach(phase):
    gait = TROT
    for _ in range(phase):
        gait = roll_gait(gait)
    prob = pushed_problem(gait=gait)
    free = solve(MPCParams(**TIGHT), prob)
    reach = (0.12, 0.10, 0.04)
    bounded = solve(MPCParams(**TIGHT, reach=reach, reach_center=CENTER), prob)
    assert not free.fallback and not bounded.fallback
    assert box_excess(free, prob, reach) > 0.02          # unbounded, the push asks for more
    assert box_excess(bounded, prob, reach) < 1e-6
    assert bounded.reach_violation < 1e-6


def test_wide_reach_is_the_unbounded_problem():
    prob = pushed_problem(v=(0.3, -0.2, 0.0))
    free = solve(MPCParams(**TIGHT), prob)
    wide = solve(MPCParams(**TIGHT, reach=(5.0, 5.0, 5.0), reach_center=CENTER), prob)
    np.testing.assert_allclose(wide.footholds, free.footholds, atol=1e-6)
    np.testing.assert_allclose(wide.states, free.states, atol=1e-6)
    assert wide.cost == pytest.approx(free.cost, rel=1e-7)


def test_reach_needs_its_centre_and_positive_widths():
    with pytest.raises(ValueError, match="reach_center"):
        FootstepMPC(MPCParams(reach=(0.1, 0.1, 0.1)))
    with pytest.raises(ValueError, match="reach"):
        MPCParams(reach=(0.1, -0.1, 0.1), reach_center=CENTER)
    with pytest.raises(ValueError, match="reach_center"):
        MPCParams(reach=(0.1, 0.1, 0.1), reach_center=((0.0, 0.0),) * 3)
