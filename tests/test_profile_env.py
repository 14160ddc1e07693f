"""benchmarks.profile_env: exclusive component times of env.step add up and leave no wrapper behind."""

from __future__ import annotations

import pybullet
import pytest

from benchmarks import profile_env
from envs.controller import LocomotionController


def test_exclusive_time_leaves_out_the_wrapped_callees(monkeypatch):
    """On a fake clock: an outer call of 10 s that spends 4 s in a wrapped inner call is
    3 + 3 s exclusive around it; the inner one 4 s; calls counted per row."""
    clock = iter([0.0, 3.0, 7.0, 10.0])       # outer starts, inner starts, inner ends, outer ends
    monkeypatch.setattr(profile_env.time, "perf_counter", lambda: next(clock))
    timer = profile_env._ExclusiveTimer()
    inner = timer.wrap("inner", lambda: None)
    outer = timer.wrap("outer", lambda: inner())
    outer()
    assert timer.totals == {"outer": 6.0, "inner": 4.0}
    assert timer.calls == {"outer": 1, "inner": 1}


def test_rows_time_the_step_and_originals_are_restored():
    step_sim, ctrl_step = pybullet.stepSimulation, LocomotionController.step
    res = profile_env.run(decisions=2, repeats=1)
    rows = {row for row, _, _ in profile_env.COMPONENTS}
    assert set(res["share"]) == rows
    rd = res["rounds"][0]
    # one physics step and one control tick a 1 ms tick; one MPC solve a 20 ms cycle
    assert rd["calls"]["physics"] == rd["ticks"] and rd["calls"]["control law"] == rd["ticks"]
    assert rd["calls"]["mpc (python)"] == pytest.approx(rd["ticks"] / 20, abs=2)
    assert all(v >= 0.0 for v in res["us_per_tick"].values())
    # every component runs in a step: physics, the solve, the control law, the loop
    for row in ("physics", "osqp", "kinematics", "control law", "env loop", "state read"):
        assert res["share"][row] > 0.0, row
    # the wrapped time is the step's time (the rows split env.step, nothing outside it)
    assert sum(rd["us_per_tick"].values()) * rd["ticks"] * 1e-6 == pytest.approx(rd["wall_s"], rel=0.05)
    assert res["physics_ceiling"] == pytest.approx(1.0 / res["share"]["physics"])
    assert pybullet.stepSimulation is step_sim and LocomotionController.step is ctrl_step


def test_bad_arguments_exit_2(capsys):
    with pytest.raises(SystemExit) as exc:
        profile_env.main(["--decisions", "0"])
    assert exc.value.code == 2
    assert "--decisions" in capsys.readouterr().err


def test_a_suite_profiles_its_env(capsys):
    """On stones the terrain's env is timed (its contacts and scan), and a bad suite exits 2."""
    res = profile_env.run(decisions=1, repeats=1, env_kwargs={"terrain": "stones"})
    assert res["rounds"][0]["calls"]["physics"] == res["rounds"][0]["ticks"] > 0
    with pytest.raises(SystemExit) as exc:
        profile_env.main(["--suite", "moon"])
    assert exc.value.code == 2 and "unknown suite 'moon'" in capsys.readouterr().err
