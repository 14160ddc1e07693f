"""benchmarks.profile_env: exclusive component times of env.step add up and leave no wrapper behind."""

from __future__ import annotations

import sys
from pathlib import Path

import pybullet
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks import profile_env  # noqa: E402
from envs.controller import LocomotionController  # noqa: E402


def test_shares_add_up_and_originals_are_restored():
    step_sim, ctrl_step = pybullet.stepSimulation, LocomotionController.step
    res = profile_env.run(decisions=2, repeats=1)
    rows = {row for row, _, _ in profile_env.COMPONENTS}
    assert set(res["share"]) == rows
    assert sum(res["share"].values()) == pytest.approx(1.0, abs=1e-9)
    assert all(v >= 0.0 for v in res["us_per_tick"].values())
    # every component runs in a step: physics, the solve, the control law, the loop
    for row in ("physics", "osqp", "kinematics", "control law", "env loop", "state read"):
        assert res["share"][row] > 0.0, row
    # the wrapped time is the step's time (the rows split env.step, nothing outside it)
    rd = res["rounds"][0]
    assert sum(rd["us_per_tick"].values()) * rd["ticks"] * 1e-6 == pytest.approx(rd["wall_s"], rel=0.05)
    assert res["physics_ceiling"] == pytest.approx(1.0 / res["share"]["physics"])
    assert pybullet.stepSimulation is step_sim and LocomotionController.step is ctrl_step


def test_bad_arguments_exit_2(capsys):
    with pytest.raises(SystemExit) as exc:
        profile_env.main(["--decisions", "0"])
    assert exc.value.code == 2
    assert "--decisions" in capsys.readouterr().err
