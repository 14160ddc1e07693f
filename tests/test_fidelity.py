"""benchmarks.fidelity: the guard's paired cells, its verdict, its end-to-end run and its argument errors;
the controller config as env kwargs (the switch the guard compares, e.g. the physics step)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from benchmarks import fidelity
from envs.controller import ControllerConfig
from train.suites import make_env, parse_env_kwargs

ROOT = Path(__file__).resolve().parents[1]


def _results(policy: str, suite: str, outcomes: list[tuple[bool, float]], seed0: int = 100) -> dict:
    return {"episodes": {policy: {suite: [{"seed": seed0 + i, "success": ok, "return": ret}
                                           for i, (ok, ret) in enumerate(outcomes)]}}}


def test_identical_evaluations_pass_and_a_changed_success_fails():
    same = [(i % 3 != 1, 80.0 + i % 7) for i in range(60)]              # 40 of 60 walk
    cells = fidelity.compare_results(_results("mpc", "flat", same), _results("mpc", "flat", same))
    assert len(cells) == 1 and cells[0]["passes"]
    assert cells[0]["success"]["diff"] == 0.0 and cells[0]["return"]["diff"] == 0.0
    assert cells[0]["success_old"] == pytest.approx(40 / 60)
    # two seeds that fell now walk (+2/60 = 0.033 > 0.01): fails, counted as new-only successes
    changed = list(same)
    changed[1], changed[4] = (True, 80.0), (True, 80.0)
    cell = fidelity.compare_results(_results("mpc", "flat", same), _results("mpc", "flat", changed))[0]
    assert not cell["passes"] and cell["success"]["a_only"] == 2 and cell["success"]["b_only"] == 0
    assert cell["success"]["diff"] == pytest.approx(2 / 60)
    # the same success but every return 1.0 higher: the interval excludes 0 and the cell fails
    higher = [(ok, ret + 1.0) for ok, ret in same]
    cell = fidelity.compare_results(_results("mpc", "flat", same), _results("mpc", "flat", higher))[0]
    assert cell["return"]["diff"] == pytest.approx(1.0) and not cell["passes"]
    assert "**no**" in fidelity.markdown([cell]) and "| flat | mpc | 60 |" in fidelity.markdown([cell])


def test_no_shared_cell_is_an_error():
    with pytest.raises(ValueError, match="share no suite and policy"):
        fidelity.compare_results(_results("mpc", "flat", [(True, 1.0)] * 3), _results("zero", "flat", [(True, 1.0)] * 3))


@pytest.mark.parametrize("argv, needle", [
    (["--old", "/nonexistent"], "--old: /nonexistent is not a solostep source tree"),
    (["--suites", "moon"], "--suites: unknown suite 'moon'"),
    (["--episodes", "0"], "--episodes must be >= 1"),
    (["--success-tol", "2"], "--success-tol must be in [0, 1]"),
    (["--new-env-kwargs", "{bad"], "--env-kwargs is not valid JSON"),
])
def test_bad_arguments_exit_2_naming_the_option(argv, needle, capsys):
    with pytest.raises(SystemExit) as exc:
        fidelity.main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2 and needle in err and len(err.splitlines()) == 1, err


@pytest.mark.slow
def test_this_tree_against_itself_passes(tmp_path):
    """Both sides the same code and kwargs: the same episodes, every cell passes (exit 0)."""
    out = tmp_path / "guard"
    rc = fidelity.main(["--old", str(ROOT), "--new", str(ROOT), "--suites", "flat", "--policies", "zero",
                        "--episodes", "2", "--seed", "7", "--num-workers", "1", "--out", str(out),
                        "--json", str(tmp_path / "guard.json")])
    report = json.loads((tmp_path / "guard.json").read_text())
    assert rc == 0 and [c["passes"] for c in report["cells"]] == [True]
    assert report["cells"][0]["episodes"] == 2 and report["cells"][0]["success"]["a_only"] == 0


def test_controller_config_fields_from_env_kwargs():
    """A JSON object of ControllerConfig fields replaces those of the env's default config
    (the force MPC still plans with the footstep MPC's cost); nested MPCParams fields too."""
    kwargs = parse_env_kwargs('{"controller_config": {"dt": 0.002, "t_lock": 0.03, '
                              '"mpc_params": {"reach": [0.2, 0.16, 0.08]}}}')
    env = make_env(kwargs)
    cfg = env.unwrapped.controller_config
    default = ControllerConfig(force_params=None)
    assert (cfg.dt, cfg.t_lock, cfg.force_params) == (0.002, 0.03, None)
    assert cfg.mpc_params.reach == (0.2, 0.16, 0.08) and cfg.mpc_params.w_step == default.mpc_params.w_step
    env.reset(seed=3)
    _, _, _, _, info = env.step(np.zeros(8, dtype=np.float32))
    assert info["t"] == pytest.approx(0.16)                  # one trot step of 2 ms ticks
    env.close()


@pytest.mark.parametrize("text, needle", [
    ('{"controller_config": {"dtt": 1}}', "controller_config has no field 'dtt'; fields: planner"),
    ('{"controller_config": {"mpc_params": {"rech": 1}}}', "controller_config.mpc_params has no field 'rech'"),
    ('{"controller_config": {"dt": 0.003}}', "must be a positive multiple of dt (0.003)"),
    ('{"controller_config": {"planner": "mpc"}}', "controller_config.planner must be 'heuristic'"),
])
def test_bad_controller_config_fields_name_the_field(text, needle):
    with pytest.raises(ValueError, match="--env-kwargs") as exc:
        make_env(parse_env_kwargs(text))
    assert needle in str(exc.value)


def test_controller_config_must_be_an_object():
    with pytest.raises(ValueError, match="controller_config must be a JSON object"):
        parse_env_kwargs('{"controller_config": 3}')
    with pytest.raises(ValueError, match="may not set render_mode"):
        parse_env_kwargs('{"render_mode": "human"}')


def test_with_fields_replaces_nested_parameters_and_keeps_the_rest():
    base = ControllerConfig(force_params=None)
    cfg = base.with_fields({"t_lock": 0.05, "force_params": {"fz_max": 20.0}, "mpc_params": {"w_step": 0.32}})
    assert cfg.t_lock == 0.05 and cfg.mpc_params.w_step == 0.32 and cfg.mpc_params.reach == base.mpc_params.reach
    # force_params None: the mapping replaces fields of the default plain force MPC's parameters
    assert cfg.force_params.fz_max == 20.0 and not cfg.force_params.optimize_footsteps
    assert cfg.force_params.w_state == ControllerConfig().force_params.w_state
    assert base.with_fields({}) == base
    with pytest.raises(ValueError, match="controller_config must be a mapping"):
        base.with_fields([("dt", 0.002)])
